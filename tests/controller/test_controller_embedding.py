import numpy as np
import pytest

from controller.embedding import (GridEmbedding, RFFEmbedding, SupportEmbedding, SwarmBatch, mean_embedding,
                                  mmd2, mmd2_gram, mmd2_gram_fast, pad_swarms, self_terms, swarms_from_offsets)


def brute_mmd2(a, b, sigma):
    def k(x, y):
        return np.exp(-0.5 * sum(((x[d] - y[d]) / sigma[d]) ** 2 for d in range(2)))
    kaa = sum(k(x, y) for x in a for y in a) / len(a) ** 2
    kbb = sum(k(x, y) for x in b for y in b) / len(b) ** 2
    kab = sum(k(x, y) for x in a for y in b) / (len(a) * len(b))
    return kaa + kbb - 2 * kab


def random_swarms(rng, B, n, spread=0.1):
    centres = rng.uniform(-0.4, 0.4, (B, 1, 2))
    return SwarmBatch(centres + spread * rng.standard_normal((B, n, 2)), np.full(B, n))


SIGMA = np.array([0.12, 0.2])


def test_mmd_matches_brute_force_for_different_sizes():
    rng = np.random.default_rng(0)
    for n, m in [(1, 1), (3, 7), (15, 4), (9, 9)]:
        a = rng.normal(0, 0.2, (n, 2))
        b = rng.normal(0.1, 0.15, (m, 2))
        assert mmd2(a, b, SIGMA) == pytest.approx(brute_mmd2(a, b, SIGMA), rel=1e-5, abs=1e-7)


def test_gram_of_padded_batches_matches_pairwise():
    rng = np.random.default_rng(1)
    A = [rng.normal(0, 0.2, (n, 2)) for n in (2, 5, 11)]
    B = [rng.normal(0, 0.2, (n, 2)) for n in (1, 8)]
    G = mmd2_gram(pad_swarms(A), pad_swarms(B), SIGMA)
    ref = np.array([[brute_mmd2(a, b, SIGMA) for b in B] for a in A])
    np.testing.assert_allclose(G, ref, rtol=1e-5, atol=1e-7)


def test_offsets_layout_equals_list_layout():
    rng = np.random.default_rng(2)
    swarms = [rng.normal(size=(n, 2)) for n in (3, 1, 6)]
    flat = np.concatenate(swarms)
    offsets = np.cumsum([0] + [len(s) for s in swarms])
    a, b = swarms_from_offsets(flat, offsets), pad_swarms(swarms)
    np.testing.assert_array_equal(a.counts, b.counts)
    np.testing.assert_allclose(a.points[a.mask], b.points[b.mask])


def test_permutation_and_size_invariance():
    rng = np.random.default_rng(3)
    a = rng.normal(0, 0.2, (12, 2))
    b = rng.normal(0.05, 0.2, (10, 2))
    base = mmd2(a, b, SIGMA)
    assert mmd2(a[rng.permutation(12)], b[rng.permutation(10)], SIGMA) == pytest.approx(base, rel=1e-5)
    # The same empirical distribution with every robot repeated is the same state.
    assert mmd2(np.repeat(a, 3, axis=0), np.repeat(b, 2, axis=0), SIGMA) == pytest.approx(base, rel=1e-5)
    assert mmd2(a, np.repeat(a, 4, axis=0), SIGMA) == pytest.approx(0.0, abs=1e-6)
    assert base > 1e-3


def test_mean_embedding_and_self_terms_agree():
    rng = np.random.default_rng(4)
    a = rng.normal(0, 0.2, (7, 2))
    mu = mean_embedding(a, a, SIGMA)
    assert self_terms(SwarmBatch.single(a), SIGMA)[0] == pytest.approx(mu.mean(), rel=1e-9)


def test_grid_gram_is_close_to_exact_for_large_swarms():
    rng = np.random.default_rng(5)
    A, B = random_swarms(rng, 6, 400), random_swarms(rng, 5, 300)
    sigma = np.array([0.2, 0.22])
    exact = mmd2_gram(A, B, sigma)
    fast = mmd2_gram_fast(A, B, sigma, method="grid", spacing=0.25)
    assert np.linalg.norm(fast - exact) / np.linalg.norm(exact) < 0.01
    # coarser grids are worse: the approximation really depends on the grid
    coarse = mmd2_gram_fast(A, B, sigma, method="grid", spacing=1.0)
    assert np.linalg.norm(coarse - exact) > np.linalg.norm(fast - exact)


def test_support_embedding_exact_and_grid_paths():
    rng = np.random.default_rng(6)
    support = random_swarms(rng, 40, 15)
    sigma = np.array([0.2, 0.22])
    emb = SupportEmbedding(support, sigma, grid_min_robots=100)
    small = rng.normal(0, 0.1, (15, 2))
    np.testing.assert_allclose(emb.mmd2(small), mmd2_gram(SwarmBatch.single(small), support, sigma)[0],
                               rtol=1e-5, atol=1e-7)
    big = rng.normal(0.1, 0.15, (1000, 2))
    exact = mmd2_gram(SwarmBatch.single(big), support, sigma)[0]
    assert np.linalg.norm(emb.mmd2(big) - exact) / np.linalg.norm(exact) < 0.01
    # robots far outside the support grid still count in the swarm size
    far = np.concatenate([big, np.full((1000, 2), 50.0)])
    exact_far = mmd2_gram(SwarmBatch.single(far), support, sigma)[0]
    assert np.linalg.norm(emb.mmd2(far) - exact_far) / np.linalg.norm(exact_far) < 0.01


def test_rff_is_unbiased_but_noisy():
    rng = np.random.default_rng(7)
    A, B = random_swarms(rng, 4, 50), random_swarms(rng, 4, 50)
    sigma = np.array([0.2, 0.2])
    exact = mmd2_gram(A, B, sigma)
    approx = RFFEmbedding(sigma, 4096, seed=1).gram(A, B)
    assert np.linalg.norm(approx - exact) / np.linalg.norm(exact) < 0.1


def test_bad_inputs_are_named():
    with pytest.raises(ValueError, match="bandwidths"):
        mmd2(np.zeros((2, 2)), np.ones((2, 2)), [0.0, 1.0])
    with pytest.raises(ValueError, match="counts"):
        SwarmBatch(np.zeros((2, 3, 2)), np.array([1, 4]))
    with pytest.raises(ValueError, match="spacing"):
        GridEmbedding([1, 1], [0, 0], [1, 1], spacing=0.0)


def _brute_gram64(A, B, sigma):
    """Squared MMD of every pair of padded swarms, summed pair by pair in float64."""
    def k(x, y):
        d = (x[:, None, :] - y[None, :, :]) / sigma
        return np.exp(-0.5 * (d ** 2).sum(-1)).mean()
    a = [A.points[i, :A.counts[i]] for i in range(len(A))]
    b = [B.points[j, :B.counts[j]] for j in range(len(B))]
    return np.array([[k(x, x) + k(y, y) - 2 * k(x, y) for y in b] for x in a])


@pytest.mark.parametrize("block", [1, 50, 1 << 17])
def test_exact_gram_is_float64_exact_however_it_is_blocked(monkeypatch, block):
    # Exact means exact: the sums are taken in float64 (no float32 kernel
    # values), whether the kernel blocks hold one pair of swarms or all of them.
    import controller.embedding as emb

    monkeypatch.setattr(emb, "_BLOCK", block)
    rng = np.random.default_rng(8)
    A = pad_swarms([rng.normal(0.3, 0.2, (n, 2)) for n in (1, 4, 15, 9, 15)])
    B = pad_swarms([rng.normal(0.25, 0.15, (n, 2)) for n in (15, 2, 7, 15)])
    ref = _brute_gram64(A, B, SIGMA)
    np.testing.assert_allclose(mmd2_gram(A, B, SIGMA), ref, rtol=1e-11, atol=1e-13)
    own = [np.exp(-0.5 * (((A.points[i, :c, None] - A.points[i, None, :c]) / SIGMA) ** 2).sum(-1)).mean()
           for i, c in enumerate(A.counts)]
    np.testing.assert_allclose(self_terms(A, SIGMA), own, rtol=1e-12)
    support = SupportEmbedding(B, SIGMA)
    np.testing.assert_allclose(support.gram(A), ref, rtol=1e-11, atol=1e-13)
    for i, c in enumerate(A.counts):
        np.testing.assert_allclose(support.mmd2(A.points[i, :c]), ref[i], rtol=1e-11, atol=1e-13)
    # identical swarms are at distance 0 (up to rounding)
    assert np.abs(mmd2_gram(A, A, SIGMA).diagonal()).max() < 1e-12
