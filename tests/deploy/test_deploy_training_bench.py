"""``kbarena bench training``: CPU seconds per AC-REPS iteration, split, and exact-MMD throughput."""
import json

from deploy.cli import main


def test_training_bench_splits_each_iteration_and_extrapolates_the_paper_run(capsys):
    assert main(["bench", "training", "--iterations", "2", "--episodes", "2", "--steps", "6", "--robots", "4",
                 "--episodes-per-chunk", "2", "--mmd-states", "30"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out["mmd_exact_ns_per_pair"]) == {"decision_25x300", "learn_30x300"}
    assert all(v > 0 for v in out["mmd_exact_ns_per_pair"].values())
    its = out["iterations"]
    assert [r["iteration"] for r in its] == [1, 2]
    for r in its:
        assert r["cpu_s"] > 0 and 0 < r["rollout_cpu_s"] <= r["cpu_s"] + 0.01
        assert abs(r["rollout_cpu_s"] + r["learn_cpu_s"] - r["cpu_s"]) < 0.02
    assert out["cpu_s_per_iteration"] == its[1]["cpu_s"]
    assert abs(out["paper_run_cpu_s"] - (its[0]["cpu_s"] + 19 * its[1]["cpu_s"])) < 0.1
    assert out["env"] == "deploy.envs:make_twin_vector_env" and out["robots"] == 4
