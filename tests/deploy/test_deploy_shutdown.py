"""Teardown on a deadline: a step or thread that never finishes is named and left
behind, and a node process still exits."""
import logging
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

from deploy.shutdown import BoundedShutdown

REPO = Path(__file__).resolve().parents[2]


def test_a_wedged_step_is_abandoned_by_name_and_the_others_still_run(caplog):
    never = threading.Event()
    done = []
    sd = BoundedShutdown(0.05)

    def fail():
        raise OSError("port gone")
    with caplog.at_level(logging.INFO, logger="kbarena.shutdown"):
        sd.start("wedged close", never.wait)
        sd.start("failing close", fail)
        sd.start("quick close", lambda: done.append(True))
        left = sd.wait()
    never.set()
    assert left == ["wedged close"] and sd.abandoned == ["wedged close"]
    assert sd.failed == ["failing close"] and done == [True]
    assert "abandoned after 0.05 s: wedged close" in caplog.text and "port gone" in caplog.text
    assert sd.remaining() == 0.0


def test_a_step_that_finishes_is_not_abandoned():
    sd = BoundedShutdown(30.0)
    assert sd.run("close", lambda: None) and sd.abandoned == [] and sd.remaining() > 0.0


def test_a_process_with_a_thread_that_never_ends_still_exits_and_names_it():
    # The interpreter joins non-daemon threads (each zenoh callback owns one) without a
    # timeout on its way out: without the deadline this process would never end.
    code = textwrap.dedent("""
        import logging, sys, threading
        from deploy.shutdown import BoundedShutdown
        logging.basicConfig(level=logging.INFO)
        threading.Thread(target=threading.Event().wait, name="wedged-callback", daemon=False).start()
        sd = BoundedShutdown(0.2)
        sd.begin()
        sys.exit(sd.exit(3))
    """)
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 3
    assert "left behind: wedged-callback" in r.stderr and "exiting without waiting" in r.stderr


def test_a_process_with_nothing_left_exits_normally():
    code = textwrap.dedent("""
        import atexit, sys, threading
        from deploy.shutdown import BoundedShutdown
        atexit.register(lambda: print("atexit ran"))
        t = threading.Thread(target=lambda: None, daemon=False)
        t.start()
        sd = BoundedShutdown(30.0)
        sys.exit(sd.exit(0))
    """)
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "atexit ran" and "left behind" not in r.stderr


def test_a_node_that_fails_still_exits_within_the_budget_with_its_error():
    # A node whose body raises still holds zenoh's callback threads: its exit is bounded too.
    code = textwrap.dedent("""
        import sys, threading
        from arena.errors import ArenaError
        from deploy.shutdown import BoundedShutdown
        threading.Thread(target=threading.Event().wait, name="wedged-callback", daemon=False).start()
        def body():
            if sys.argv[1] == "arena":
                raise ArenaError("camera.path: no such video 'gone.avi'")
            raise RuntimeError("declare failed")
        sd = BoundedShutdown(0.2)
        sd.begin()
        sys.exit(sd.main(body))
    """)
    for kind, rc, said in (("arena", 2, "kbarena: camera.path: no such video 'gone.avi'"),
                           ("other", 1, "RuntimeError: declare failed")):
        r = subprocess.run([sys.executable, "-c", code, kind], cwd=REPO, capture_output=True, text=True, timeout=60)
        assert r.returncode == rc, r.stderr
        assert said in r.stderr and "left behind: wedged-callback" in r.stderr
