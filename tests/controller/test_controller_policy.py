import json

import numpy as np
import pytest

from controller.embedding import SwarmBatch
from controller.kernels import Bandwidths, KernelSpec, StateBatch, state_kernel
from controller.movement import MovementPolicies, PushFrame, desired_w
from controller.policy import GPPolicy, PolicyFileError, load_policy, read_metadata, save_policy
from controller.sparse_gp import fit_weighted_sparse_gp


def make_policy(w=0.0, n_support=30, seed=0) -> GPPolicy:
    """A GP policy fitted to "move the light away from the swarm's mean"."""
    rng = np.random.default_rng(seed)
    n = 200
    centres = rng.uniform(-0.3, 0.3, (n, 1, 2))
    robots = centres + 0.04 * rng.standard_normal((n, 15, 2))
    light = centres[:, 0] + rng.normal(0, 0.05, (n, 2))
    states = StateBatch(light, SwarmBatch(robots, np.full(n, 15)))
    target = light - robots.mean(1)
    actions = 0.015 * target / np.linalg.norm(target, axis=1, keepdims=True)
    bw = Bandwidths(light=[0.2, 0.2], robots=[0.2, 0.2], action=[0.01, 0.01])
    support = np.arange(n_support)
    k_xz = state_kernel(states, states.take(support), bw)
    gp = fit_weighted_sparse_gp(k_xz, k_xz[support], actions / 0.015, np.ones(n))
    return GPPolicy(states.take(support), gp, bw, KernelSpec(), 0.015, 0.015,
                    {"w": w, "part": "square", "n_robots": 15, "config": {"iterations": 1}})


def test_round_trip_keeps_decisions(tmp_path):
    p = make_policy()
    path = save_policy(tmp_path / "p.npz", p)
    q = load_policy(path)
    rng = np.random.default_rng(3)
    for n in (1, 15, 40):
        robots = rng.normal(0, 0.1, (n, 2))
        np.testing.assert_allclose(p.act([0.05, 0.0], robots), q.act([0.05, 0.0], robots))
    meta = read_metadata(path)
    assert meta["w"] == 0.0 and meta["n_robots"] == 15 and meta["bandwidths"]["robots"] == [0.2, 0.2]
    assert np.linalg.norm(q.act([0.05, 0.0], robots)) <= 0.015 + 1e-12


def test_prior_policy_round_trip(tmp_path):
    p = GPPolicy.prior(metadata={"w": 1.0, "part": "T", "n_robots": 4})
    q = load_policy(save_policy(tmp_path / "prior.npz", p))
    assert q.n_support == 0
    np.testing.assert_allclose(q.act([0, 0], np.zeros((3, 2))), 0.0)


def _rewrite(src, dst, *, meta=None, drop=(), replace=None):
    with np.load(src, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k not in drop}
    if meta is not None:
        m = json.loads(str(arrays["metadata"]))
        meta(m)
        arrays["metadata"] = np.array(json.dumps(m))
    arrays.update(replace or {})
    np.savez(dst, **arrays)
    return dst


@pytest.mark.parametrize("change, key, words", [
    (dict(drop=("alpha",)), "alpha", "missing array"),
    (dict(replace={"chol_zz": np.zeros((3, 3))}), "chol_zz", "shape"),
    (dict(replace={"alpha": np.full((30, 2), np.nan)}), "alpha", "NaN"),
    (dict(meta=lambda m: m.update(version=99)), "metadata.version", "unsupported version"),
    (dict(meta=lambda m: m.update(w=1.5)), "metadata.w", "[0, 1]"),
    (dict(meta=lambda m: m.pop("part")), "metadata.part", "missing"),
    (dict(meta=lambda m: m.update(format="other")), "metadata.format", "kbarena-policy"),
    (dict(drop=("metadata",)), "metadata", "missing"),
])
def test_bad_policy_files_are_rejected_by_name(tmp_path, change, key, words):
    good = save_policy(tmp_path / "good.npz", make_policy())
    bad = _rewrite(good, tmp_path / "bad.npz", **change)
    with pytest.raises(PolicyFileError) as e:
        load_policy(bad)
    assert f"key '{key}'" in str(e.value) and words in str(e.value) and "bad.npz" in str(e.value)


def test_pickled_and_non_npz_files_are_rejected(tmp_path):
    good = save_policy(tmp_path / "good.npz", make_policy())
    obj = _rewrite(good, tmp_path / "obj.npz", replace={"alpha": np.array([{"x": 1}], dtype=object)})
    with pytest.raises(PolicyFileError, match="alpha"):
        load_policy(obj)
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(PolicyFileError, match="not a policy file"):
        load_policy(tmp_path / "junk.npz")
    with pytest.raises(PolicyFileError, match="no such policy file"):
        load_policy(tmp_path / "missing.npz")


def test_desired_w_and_nearest_policy():
    assert desired_w([0.1, 0.0], 0.0) == pytest.approx(0.0)
    assert desired_w([0.0, 0.0], 0.3) == pytest.approx(1.0)
    assert desired_w([0.05, 0.0], 1.0) == pytest.approx(0.5)
    mp = MovementPolicies([make_policy(0.0), make_policy(0.5, seed=1), make_policy(1.0, seed=2)])
    assert mp.select([0.1, 0], 0.01)[0] == 0
    assert mp.select([0.05, 0], -1.0)[0] == 1
    assert mp.select([0.0, 0], 0.5)[0] == 2


def test_push_frame_round_trip_and_mirror():
    f = PushFrame.for_errors([0.0, 1.0], -0.2, 0.0)  # push along +y, turn clockwise
    assert f.mirror
    np.testing.assert_allclose(f.to_policy([[0.0, 1.0]]), [[1.0, 0.0]], atol=1e-12)
    v = np.random.default_rng(0).normal(size=(5, 2))
    np.testing.assert_allclose(f.to_world(f.to_policy(v)), v, atol=1e-12)


def test_movement_is_equivariant_under_world_rotation_and_mirroring():
    mp = MovementPolicies([make_policy(0.0)])
    rng = np.random.default_rng(5)
    part = np.array([0.1, -0.2, 0.3])
    target = np.array([0.4, 0.1, 0.3])
    light = part[:2] + [-0.05, 0.02]
    robots = light + rng.normal(0, 0.03, (15, 2))
    base = mp.act(part, target, light, robots)
    for beta in (0.7, -2.0):
        R = np.array([[np.cos(beta), -np.sin(beta)], [np.sin(beta), np.cos(beta)]])
        rot = lambda p: p @ R.T  # noqa: E731
        part_r = np.r_[rot(part[:2]), part[2] + beta]
        target_r = np.r_[rot(target[:2]), target[2] + beta]
        step = mp.act(part_r, target_r, rot(light), rot(robots))
        np.testing.assert_allclose(step.action, rot(base.action), atol=1e-9)
    # mirroring the world in x (a reflection) mirrors the action when rotation flips sign
    M = np.array([1.0, -1.0])
    mirrored = mp.act(part * [1, -1, -1], (target * [1, -1, -1]) + [0, 0, -0.2], light * M, robots * M)
    turning = mp.act(part, target + [0, 0, 0.2], light, robots)
    np.testing.assert_allclose(mirrored.action, turning.action * M, atol=1e-9)
