"""Content-keyed draws from a descriptor pool: row keys, canonical order, bottom-k sample, k-means++ race."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.retrieval.vocabulary import KEY_BITS, content_kmeans, content_sample, order_free_rows, row_keys


def _sift(rng, n):
    return rng.integers(0, 256, size=(n, 128)).astype(np.uint8)


def _last_bit_noise(rng, X):
    """``X`` (float32) with about a sixth of its entries moved by one unit in the last place."""
    flip = rng.random(X.shape) < 1 / 6
    to = np.where(rng.random(X.shape) < 0.5, -np.inf, np.inf).astype(X.dtype)
    return np.where(flip, np.nextafter(X, to), X)


def _clusters(rng, n_per=300, k=5, d=16, spread=0.05):
    centres = rng.normal(size=(k, d))
    X = np.concatenate([c + spread * rng.normal(size=(n_per, d)) for c in centres]).astype(np.float32)
    return X, centres


def test_row_keys_quantise_below_the_row_maximum(rng):
    X = rng.normal(size=(2000, 162)).astype(np.float32)
    h = row_keys(X)
    assert h.dtype == np.uint64 and h.shape == (2000,) and np.unique(h).size == 2000
    np.testing.assert_array_equal(row_keys(X[::-1]), h[::-1])
    # last-bit changes of many entries keep nearly every key (a byte hash would change ~all of them)
    Y = _last_bit_noise(rng, X)
    assert np.any(Y != X, axis=1).mean() > 0.99
    assert (row_keys(Y) != h).mean() < 0.01
    # a change above the quantum changes the key
    Z = X.copy()
    Z[:, 0] += 4 * np.abs(Z).max(1) * 2.0**-KEY_BITS
    assert np.all(row_keys(Z) != h)
    # integer rows are keyed exactly: distinct rows, distinct keys; equal rows, equal keys
    S = _sift(rng, 3000)
    S[100] = S[7]
    hs = row_keys(S)
    assert hs[100] == hs[7] and np.unique(hs).size == np.unique(S, axis=0).shape[0]
    np.testing.assert_array_equal(row_keys(S.astype(np.float32)), hs)  # values, not dtype
    with pytest.raises(ValueError, match="NaN or infinite"):
        row_keys(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match=r"\(M, d\)"):
        row_keys(np.zeros(3))


def test_order_free_rows_is_a_permutation_independent_of_order(rng):
    X = rng.integers(0, 4, (500, 6)).astype(np.uint8)  # many duplicate rows
    Y = order_free_rows(X)
    assert Y.dtype == X.dtype and Y.shape == X.shape
    np.testing.assert_array_equal(np.sort(Y.view("V6").ravel()), np.sort(X.view("V6").ravel()))
    for _ in range(3):
        np.testing.assert_array_equal(order_free_rows(X[rng.permutation(500)]), Y)
    F = rng.normal(size=(50, 162)).astype(np.float32)
    np.testing.assert_array_equal(order_free_rows(F[::-1]), order_free_rows(F))
    # near-equal rows (equal keys, different bytes) are ordered by their bytes
    G = np.repeat(F[:1], 4, axis=0)
    G[1:, 0] = np.nextafter(G[1:, 0], np.float32(np.inf)) + np.arange(3, dtype=np.float32) * 0
    np.testing.assert_array_equal(order_free_rows(G[::-1]), order_free_rows(G))
    with pytest.raises(ValueError, match=r"\(M, d\)"):
        order_free_rows(np.zeros(3))


def test_content_sample_is_stable_order_free_and_uniform(rng):
    X = _sift(rng, 2000)
    idx = content_sample(X, 100, seed=7)
    assert idx.shape == (100,) and np.all(np.diff(idx) > 0)
    picked = {X[i].tobytes() for i in idx}
    # order-free: a permutation of the rows picks the same rows
    perm = rng.permutation(len(X))
    assert {X[perm][i].tobytes() for i in content_sample(X[perm], 100, seed=7)} == picked
    # stable: changing one row changes the sample by at most that row (a position draw changes most of it)
    Y = X.copy()
    Y[5] = 255 - Y[5]
    other = {Y[i].tobytes() for i in content_sample(Y, 100, seed=7)}
    assert len(picked - other) <= 1 and len(other - picked) <= 1
    assert {X[i].tobytes() for i in content_sample(X, 100, seed=8)} != picked
    # uniform: over seeds every row is taken about k / M of the time
    counts = np.zeros(len(X))
    for s in range(200):
        counts[content_sample(X, 100, seed=s)] += 1
    assert abs(counts.mean() - 10.0) < 1e-9 and counts.std() < 2 * np.sqrt(10.0)
    # float rows moved in their last bit: the same sample, nearly row for row
    F = rng.normal(size=(2000, 162)).astype(np.float32)
    a = content_sample(F, 100, seed=3)
    b = content_sample(_last_bit_noise(rng, F), 100, seed=3)
    assert np.intersect1d(a, b).size >= 97


def test_kmeanspp_race_draws_with_probability_proportional_to_squared_distance(rng):
    # the second pick, given the first, follows D^2 / sum D^2 (k-means++'s law)
    X = np.array([[0.0], [1.0], [2.0], [4.0]])
    first = {}
    for s in range(4000):
        c = content_kmeans(X, 2, seed=s, iterations=0)
        first.setdefault(float(c[0, 0]), []).append(float(c[1, 0]))
    assert set(first) == {0.0, 1.0, 2.0, 4.0}
    n_first = np.array([len(first[v]) for v in (0.0, 1.0, 2.0, 4.0)])
    assert np.all(np.abs(n_first / 4000 - 0.25) < 0.03)  # the first pick is uniform
    seconds = np.array(first[0.0])  # after 0: D^2 = 1, 4, 16 of 21
    freq = np.array([(seconds == v).mean() for v in (1.0, 2.0, 4.0)])
    np.testing.assert_allclose(freq, np.array([1, 4, 16]) / 21, atol=0.05)


def test_content_kmeans_finds_separated_clusters_and_is_order_free(rng):
    X, centres = _clusters(rng, spread=0.01)  # a second pick in one cluster: probability about 1e-4
    C = content_kmeans(X, 5, seed=0)
    assert C.shape == (5, 16) and C.dtype == np.float64
    d = np.linalg.norm(C[:, None] - centres[None], axis=-1)
    assert sorted(d.argmin(1).tolist()) == [0, 1, 2, 3, 4] and d.min(1).max() < 0.01
    perm = rng.permutation(len(X))
    Cp = content_kmeans(X[perm], 5, seed=0)
    # the same seeding picks; Lloyd's means differ only by summation order
    np.testing.assert_allclose(Cp, C, rtol=0, atol=1e-12)
    assert not np.allclose(content_kmeans(X, 7, seed=1)[:5], content_kmeans(X, 7, seed=2)[:5])


def test_content_kmeans_is_stable_to_last_bit_changes(rng):
    # 40 overlapping clusters: Lloyd's result depends on the seeding, so a redrawn seeding shows
    X, _ = _clusters(rng, n_per=50, k=40, d=8, spread=0.6)
    Y = _last_bit_noise(rng, X)
    C = content_kmeans(X, 30, seed=4)
    np.testing.assert_allclose(content_kmeans(Y, 30, seed=4), C, rtol=0, atol=1e-5)
    # one row moved above the quantum: the same seeds (a positional draw redraws them all), and
    # Lloyd's centres move by about that row's share of its cluster mean
    Z = X.copy()
    Z[17] += 0.05 * rng.normal(size=X.shape[1])
    np.testing.assert_array_equal(content_kmeans(Z, 30, seed=4, iterations=0), content_kmeans(X, 30, seed=4, iterations=0))
    assert np.abs(content_kmeans(Z, 30, seed=4) - C).max() < 0.1


def test_content_kmeans_duplicates_and_too_few_rows(rng):
    X = np.repeat(np.eye(3), 50, axis=0)  # 3 distinct rows, 50 copies each
    C = content_kmeans(X[rng.permutation(150)], 3, seed=0)
    assert sorted(map(tuple, C)) == sorted(map(tuple, np.eye(3)))
    with pytest.raises(ValueError, match="only 3 distinct rows"):
        content_kmeans(X, 4, seed=0)
    # distinct rows closer than the rounding of |x|^2 - 2 x.c + |c|^2 are still told apart
    Y = np.concatenate([X, X[:1] + [1e-9, 0.0, 0.0]])
    C = content_kmeans(Y, 4, seed=0, iterations=0)
    assert len({tuple(c) for c in C}) == 4
    with pytest.raises(ValueError, match="k must be >= 1"):
        content_kmeans(X, 0, seed=0)


def test_codebook_kmeans_without_scikit_learn_uses_the_content_race(rng, monkeypatch):
    import sys

    from canonforms.retrieval.features import Codebook

    X = np.concatenate([_sift(rng, 200) // 4 + 64 * k for k in range(3)]).astype(np.uint8)
    monkeypatch.setitem(sys.modules, "sklearn.cluster", None)  # import fails: the scipy fallback
    a = Codebook.fit(X, n_words=3, method="kmeans", random_state=1)
    b = Codebook.fit(X[rng.permutation(len(X))], n_words=3, method="kmeans", random_state=1)
    np.testing.assert_allclose(a.words, b.words, rtol=0, atol=1e-4)  # order-free up to summation order
    means = np.stack([X[200 * k : 200 * (k + 1)].astype(float).mean(0) for k in range(3)])
    d = np.linalg.norm(a.words[:, None] - means[None], axis=-1)
    assert sorted(d.argmin(1).tolist()) == [0, 1, 2] and d.min(1).max() < 1e-3


def test_keys_given_once_give_the_same_draws(rng):
    """order_free_rows(..., return_keys=True) hands its keys on: the same samples, centres and codebooks."""
    from canonforms.retrieval.features import Codebook

    P = rng.integers(0, 256, (3000, 128)).astype(np.uint8)
    X, keys = order_free_rows(P, return_keys=True)
    assert np.array_equal(X, order_free_rows(P)) and np.array_equal(keys, row_keys(X))
    assert np.array_equal(content_sample(X, 50, 7, keys=keys), content_sample(X, 50, 7))
    Y, ky = order_free_rows(rng.standard_normal((400, 8)), return_keys=True)
    assert np.array_equal(content_kmeans(Y, 6, 3, keys=ky), content_kmeans(Y, 6, 3))
    for s in (0, 1):
        assert np.array_equal(Codebook.fit(X, 40, random_state=s, keys=keys).words,
                              Codebook.fit(X, 40, random_state=s).words)
    with pytest.raises(ValueError, match="row_keys"):
        content_sample(X, 5, 0, keys=keys[:-1])
    with pytest.raises(ValueError, match="uint64"):
        content_kmeans(Y, 6, 3, keys=ky.astype(np.int64))
