import os
import signal
import subprocess
import sys

import pytest

from arena.atomic import atomic_open, atomic_write, atomic_write_many


def test_atomic_write_replaces_and_leaves_no_temp(tmp_path):
    p = tmp_path / "a.json"
    p.write_text("old")
    atomic_write(p, "new")
    assert p.read_text() == "new"
    assert [q.name for q in tmp_path.iterdir()] == ["a.json"]


def test_atomic_open_keeps_old_file_on_error(tmp_path):
    p = tmp_path / "policy.npz"
    p.write_bytes(b"good")
    with pytest.raises(RuntimeError):
        with atomic_open(p) as fh:
            fh.write(b"half")
            raise RuntimeError("killed mid-write")
    assert p.read_bytes() == b"good"
    assert [q.name for q in tmp_path.iterdir()] == ["policy.npz"]


def test_atomic_write_many_writes_all(tmp_path):
    a, b = tmp_path / "camera.json", tmp_path / "sub" / "table.json"
    atomic_write_many({a: "A", b: b"B"})
    assert a.read_text() == "A" and b.read_bytes() == b"B"


def test_kill_during_write_leaves_old_file(tmp_path):
    p = tmp_path / "big.bin"
    p.write_bytes(b"old")
    code = (
        "import sys, time\n"
        "from arena.atomic import atomic_open\n"
        "with atomic_open(sys.argv[1]) as fh:\n"
        "    fh.write(b'x' * 1000)\n"
        "    print('writing', flush=True)\n"
        "    time.sleep(30)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code, str(p)], stdout=subprocess.PIPE)
    assert proc.stdout.readline().strip() == b"writing"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert p.read_bytes() == b"old"
