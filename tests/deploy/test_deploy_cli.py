import subprocess
import sys

import pytest

from deploy.cli import build_parser, main


def test_every_command_has_help(capsys):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert "demo" in sub.choices and "bench" in sub.choices
    for name, p in sub.choices.items():
        assert p.description or p.format_help(), name
        with pytest.raises(SystemExit) as e:
            main([name, "--help"])
        assert e.value.code == 0
    assert "usage" in capsys.readouterr().out


def test_bad_config_exits_2_with_one_line(tmp_path):
    bad = tmp_path / "arena.toml"
    bad.write_text("[robots]\nmodel = 'fast'\n")
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "demo", "--config", str(bad), "--no-video"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert str(bad) in lines[0] and "'robots.model'" in lines[0] and "direct, phototaxis" in lines[0]
    assert "Traceback" not in r.stderr


def test_missing_config_exits_2(tmp_path):
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "demo", "--config", str(tmp_path / "none.toml")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "no such file" in r.stderr


def test_loop_bench_with_no_recorder_seconds_names_the_option(capsys):
    # Checked before any frame is rendered: an instant one-line error, not a crash at the end.
    assert main(["bench", "loop", "--no-nodes", "--cases", "recorder", "--recorder-seconds", "0"]) == 2
    err = capsys.readouterr().err
    assert "--recorder-seconds 0" in err and "Traceback" not in err
