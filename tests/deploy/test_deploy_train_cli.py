"""`kbarena train`, `plot value` and `eval` end to end on tiny settings, and
their argument errors."""
import csv
import json

import numpy as np
import pytest

from controller.policy import load_policy
from deploy.cli import main

TINY = """
[run]
iterations = 2
episodes = 3
steps = 8
workers = 1
seed = 4
output = "{out}"
[env.kwargs]
model = "direct"
[task]
w = 0.0
n_robots = 5
[acreps]
max_samples = 40
n_features = 12
[gp]
n_support = 12
"""


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    d = tmp_path_factory.mktemp("train")
    cfg = d / "train.toml"
    cfg.write_text(TINY.format(out=d / "tiny.npz"))
    assert main(["train", "--config", str(cfg), "--quiet"]) == 0
    return d / "tiny.npz"


def test_tiny_training_writes_policy_curve_png_and_csv(tiny_policy):
    p = load_policy(tiny_policy)
    assert p.w == 0.0 and p.n_support == 12 and p.value is not None and len(p.value) == 12
    meta = p.metadata
    assert meta["complete"] and meta["iterations"] == 2 and meta["trained_by"] == "kbarena train"
    assert [h["iteration"] for h in meta["history"]] == [1, 2]
    png = tiny_policy.with_name("tiny_curve.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader(open(tiny_policy.with_name("tiny_curve.csv"))))
    assert [int(r["iteration"]) for r in rows] == [1, 2]
    assert float(rows[1]["mean_reward"]) == pytest.approx(meta["history"][1]["mean_reward"])


def test_training_is_repeatable_from_the_command(tiny_policy, tmp_path):
    cfg = tmp_path / "train.toml"
    cfg.write_text(TINY.format(out=tmp_path / "again.npz"))
    assert main(["train", "--config", str(cfg), "--quiet"]) == 0
    a, b = load_policy(tiny_policy), load_policy(tmp_path / "again.npz")
    np.testing.assert_array_equal(a.gp.alpha, b.gp.alpha)
    np.testing.assert_array_equal(a.value.theta_v, b.value.theta_v)


def test_plot_value_and_evaluations_on_a_tiny_policy(tiny_policy, tmp_path):
    png = tmp_path / "v.png"
    assert main(["plot", "value", "--policy", str(tiny_policy), "--policy", str(tiny_policy),
                 "--resolution", "7", "--out", str(png)]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"
    values = [float(r["value"]) for r in csv.DictReader(open(png.with_suffix(".csv")))]
    assert len(values) == 2 * 49 and np.isnan(values).sum() > 0 and np.isfinite(values).sum() > 40

    ss = tmp_path / "ss.png"
    assert main(["eval", "swarm-size", "--policy", str(tiny_policy), "--sizes", "3,8", "--episodes", "2",
                 "--steps", "3", "--workers", "1", "--out", str(ss), "--quiet"]) == 0
    rows = list(csv.DictReader(open(ss.with_suffix(".csv"))))
    assert [int(r["robots"]) for r in rows] == [3, 8] and ss.exists()

    out = tmp_path / "push.json"
    assert main(["eval", "push", "--policy", str(tiny_policy), "--baseline", "--seeds", "1", "--time-limit", "4",
                 "--workers", "1", "--out", str(out), "--quiet"]) == 0
    summary = json.loads(out.read_text())["summary"]
    assert set(summary) == {"direct", "phototaxis"}
    assert set(summary["direct"]) == {"policy", "baseline"}
    assert len(list(csv.DictReader(open(out.with_suffix(".csv"))))) == 4
    # --first-seed repeats a measurement on other start states.
    out2 = tmp_path / "push2.json"
    assert main(["eval", "push", "--policy", str(tiny_policy), "--seeds", "2", "--first-seed", "5", "--models", "direct",
                 "--time-limit", "2", "--workers", "1", "--out", str(out2), "--quiet"]) == 0
    assert [int(r["seed"]) for r in csv.DictReader(open(out2.with_suffix(".csv")))] == [5, 6]


def _one_line_error(capsys, argv, *words):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    for w in words:
        assert w in err[0], err[0]


def test_missing_and_bad_files_exit_2_with_one_line(tmp_path, capsys):
    missing = tmp_path / "none.npz"
    _one_line_error(capsys, ["train", "--config", str(tmp_path / "none.toml")], "none.toml", "no such")
    for argv in (["plot", "value", "--policy", str(missing)],
                 ["eval", "swarm-size", "--policy", str(missing)],
                 ["eval", "push", "--policy", str(missing)]):
        _one_line_error(capsys, argv, "none.npz", "no such policy file")
    junk = tmp_path / "junk.npz"
    junk.write_text("not a zip")
    _one_line_error(capsys, ["plot", "value", "--policy", str(junk)], "junk.npz", "not a policy file")


def test_policy_with_a_missing_key_is_named(tiny_policy, tmp_path, capsys):
    with np.load(tiny_policy, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "value_theta_v"}
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    _one_line_error(capsys, ["plot", "value", "--policy", str(bad)], "bad.npz", "value_theta_v")
    arrays["metadata"] = np.array(json.dumps({**json.loads(str(arrays["metadata"])), "has_value": False}))
    del arrays["alpha"]
    np.savez(bad, **arrays)
    _one_line_error(capsys, ["eval", "push", "--policy", str(bad)], "bad.npz", "'alpha'")


def test_bad_arguments_exit_2(tmp_path, tiny_policy, capsys):
    cfg = tmp_path / "t.toml"
    cfg.write_text("[run]\niterations = 0\n")
    _one_line_error(capsys, ["train", "--config", str(cfg)], "t.toml", "run.iterations")
    cfg.write_text("[run]\nitterations = 3\n")
    _one_line_error(capsys, ["train", "--config", str(cfg)], "t.toml", "itterations")
    cfg.write_text('[env]\nfactory = "no_such_module_xyz:make"\n')
    _one_line_error(capsys, ["train", "--config", str(cfg)], "t.toml", "cannot import")
    _one_line_error(capsys, ["eval", "swarm-size", "--policy", str(tiny_policy), "--sizes", "5,x"], "--sizes")
    _one_line_error(capsys, ["eval", "push", "--policy", str(tiny_policy), "--models", "fast"], "--models")
    _one_line_error(capsys, ["eval", "push", "--policy", str(tiny_policy), "--first-seed", "-1"], "--first-seed")
    _one_line_error(capsys, ["eval", "demo", "--first-seed", "-3"], "--first-seed")
    _one_line_error(capsys, ["plot", "value", "--policy", str(tiny_policy), "--out", "v.jpg"], "--out")


def test_worker_count_does_not_change_the_policy(tiny_policy, tmp_path):
    cfg = tmp_path / "train.toml"
    cfg.write_text(TINY.format(out=tmp_path / "two.npz").replace("episodes = 3", "episodes = 3\nepisodes_per_chunk = 1"))
    assert main(["train", "--config", str(cfg), "--quiet", "--workers", "2"]) == 0
    cfg.write_text(TINY.format(out=tmp_path / "one.npz").replace("episodes = 3", "episodes = 3\nepisodes_per_chunk = 1"))
    assert main(["train", "--config", str(cfg), "--quiet"]) == 0
    a, b = load_policy(tmp_path / "one.npz"), load_policy(tmp_path / "two.npz")
    np.testing.assert_array_equal(a.gp.alpha, b.gp.alpha)
    assert a.metadata["history"][1]["mean_reward"] == b.metadata["history"][1]["mean_reward"]


@pytest.mark.slow
def test_eval_demo_runs_the_demo_on_seeds_and_reports(tmp_path, capsys):
    from pathlib import Path

    demo = (Path(__file__).resolve().parents[2] / "deploy" / "configs" / "demo.toml").read_text()
    assert "time_limit = 900" in demo
    cfg = tmp_path / "short.toml"
    cfg.write_text(demo.replace("time_limit = 900", "time_limit = 3"))
    out = tmp_path / "demo.json"
    assert main(["eval", "demo", "--config", str(cfg), "--seeds", "1", "--first-seed", "3", "--workers", "1",
                 "--quiet", "--out", str(out)]) == 0
    report = json.loads(out.read_text())
    assert [r["seed"] for r in report["runs"]] == [3]
    s = report["summary"]
    # Three seconds are far too short to push the part 0.32 m: the run fails, and says where it ended.
    assert s["seeds"] == 1 and s["successes"] == 0 and s["success_rate"] == 0.0
    assert [f["seed"] for f in s["failed"]] == [3] and s["failed"][0]["position_error_mm"] > 250
    assert json.loads(capsys.readouterr().out)["seeds"] == 1
    _one_line_error(capsys, ["eval", "demo", "--out", "demo.txt"], "--out")
