"""LSTD, REPS and the weighted sparse GP on problems with known answers."""
import numpy as np
import pytest

from controller.lstd import lstd
from controller.reps import kl_to_uniform, reps_weights
from controller.sparse_gp import fit_weighted_sparse_gp


def test_lstd_recovers_chain_value_function():
    # 6-state chain, move right with p=0.8 else stay; reward 1 in the last state,
    # which is absorbing-terminal.  Tabular features: LSTD must give V exactly.
    n, gamma, p = 6, 0.9, 0.8
    P = np.zeros((n, n))
    for s in range(n - 1):
        P[s, s + 1], P[s, s] = p, 1 - p
    r = np.zeros(n)
    r[n - 2] = 1.0 * p  # expected reward of stepping into the goal
    V = np.linalg.solve(np.eye(n - 1) - gamma * P[:-1, :-1], r[:-1])
    rng = np.random.default_rng(0)
    s = rng.integers(0, n - 1, 20000)
    s_next = np.where(rng.random(len(s)) < p, s + 1, s)
    rewards = (s_next == n - 1).astype(float)
    terminal = s_next == n - 1
    phi = np.eye(n)[s]
    phi_next = np.eye(n)[s_next]
    theta = lstd(phi, phi_next, rewards, gamma, terminal=terminal, ridge=1e-9, projection_ridge=1e-12)
    np.testing.assert_allclose(theta[:-1], V, rtol=0.03)


def test_lstd_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="disagree"):
        lstd(np.ones((4, 2)), np.ones((3, 2)), np.ones(4), 0.9)


def test_reps_weights_meet_kl_bound_and_prefer_high_q():
    rng = np.random.default_rng(1)
    n = 2000
    s = rng.uniform(-1, 1, n)
    a = rng.uniform(-1, 1, n)
    q = -(a - 0.5 * s) ** 2 + 3 * s  # best action depends on the state; 3*s is pure baseline
    centres = np.linspace(-1, 1, 15)
    psi = np.exp(-0.5 * ((s[:, None] - centres[None]) / 0.2) ** 2)
    for eps in (0.1, 0.5, 1.0):
        res = reps_weights(q, psi, epsilon=eps, tolerance=0.05)
        assert res.accepted
        assert abs(kl_to_uniform(res.weights) - eps) < 0.05
        assert res.weights.sum() == pytest.approx(1.0)
        # weights favour good actions, not good states
        good = np.abs(a - 0.5 * s) < 0.2
        assert res.weights[good].mean() > (1 + eps) * res.weights[~good].mean()
        hi_s = s > 0.5
        assert res.weights[hi_s].sum() == pytest.approx(hi_s.mean(), abs=0.1)


def test_reps_falls_back_to_uniform_when_bound_cannot_be_met():
    q = np.array([1.0, 1.0, 1.0, 1.0])  # no spread: no weighting reaches KL 0.5
    res = reps_weights(q, np.ones((4, 1)), epsilon=0.5)
    assert not res.accepted
    np.testing.assert_allclose(res.weights, 0.25)


def _rbf(x, z, ell=0.3):
    return np.exp(-0.5 * ((x[:, None] - z[None]) / ell) ** 2)


def test_weighted_gp_reproduces_weighted_target():
    rng = np.random.default_rng(2)
    x = rng.uniform(-1, 1, 600)
    # two candidate outputs per input; the weights pick sin(3x)
    good = np.sin(3 * x)
    bad = -good + 0.5
    y = np.concatenate([good, bad])[:, None]
    xx = np.concatenate([x, x])
    w = np.concatenate([np.ones_like(x), 1e-4 * np.ones_like(x)])
    z = np.linspace(-1, 1, 40)
    gp = fit_weighted_sparse_gp(_rbf(xx, z), _rbf(z, z), y, w, prior_variance=0.1, noise_variance=0.05)
    xt = np.linspace(-0.9, 0.9, 50)
    mean = gp.mean(_rbf(xt, z))[:, 0]
    np.testing.assert_allclose(mean, np.sin(3 * xt), atol=0.08)
    # uniform weights give the average of the two targets instead
    gp_u = fit_weighted_sparse_gp(_rbf(xx, z), _rbf(z, z), y, np.ones_like(w))
    np.testing.assert_allclose(gp_u.mean(_rbf(xt, z))[:, 0], 0.25, atol=0.08)
    # exploration is smallest near support points and never below the noise
    std = gp.std(_rbf(np.array([0.0, 5.0]), z))
    assert np.sqrt(0.05) <= std[0] < std[1] <= np.sqrt(0.15) + 1e-12


def test_gp_survives_duplicate_support_states():
    x = np.repeat(np.linspace(-1, 1, 5), 20)
    z = np.repeat(np.linspace(-1, 1, 5), 3)  # every support state three times
    gp = fit_weighted_sparse_gp(_rbf(x, z), _rbf(z, z), x[:, None], np.ones_like(x))
    assert np.all(np.isfinite(gp.alpha))
