"""Sparse-weight Guttman transform (kernels/sparse_smacof.py + canon/sparse_mds.py) against dense numpy, every backend."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon.mesh import unique_edges
from canonforms.canon.meshops import icosphere
from canonforms.canon.sparse_mds import LaplacianSolver, sparse_guttman_step, sparse_smacof, weight_laplacian
from canonforms.kernels import resolve_device
from canonforms.kernels.sparse_smacof import PairCSR, SparseGuttmanOperator, SparseSmacofTuning, check_points


def problem(rng, *, two_parts=False, zero_weights=True):
    """Edges of an icosphere (optionally two disjoint ones) + feature pairs, some weights exactly 0."""
    V, F = icosphere(2)
    if two_parts:
        V = np.r_[V, V * 0.7 + 3.0]
        F = np.r_[F, F + len(V) // 2]
    n = len(V)
    E = unique_edges(F)
    edge_set = {tuple(e) for e in E.tolist()}
    cand = rng.choice(n // 2 if two_parts else n, 12, replace=False)  # features on the first part only
    a, b = np.triu_indices(len(cand), 1)
    fp = np.sort(np.c_[cand[a], cand[b]], axis=1)
    fp = np.array([p for p in fp.tolist() if tuple(p) not in edge_set])  # the dense reference has one value a pair
    P = np.r_[E, fp]
    delta = np.r_[np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1), np.full(len(fp), 3.0)]
    w = np.r_[rng.uniform(0.5, 2.0, len(E)), rng.uniform(0.1, 1.0, len(fp))]
    if zero_weights:
        w[rng.choice(len(w), len(w) // 10, replace=False)] = 0.0
    X = V + 0.05 * rng.normal(size=V.shape)
    return P, delta, w, X


def dense_reference(P, delta, w, X):
    """Dense numpy Guttman step ``pinv(V) B(X) X`` and the stress, with the same zero/non-zero weights."""
    n = len(X)
    W = np.zeros((n, n))
    D = np.zeros((n, n))
    W[P[:, 0], P[:, 1]] = W[P[:, 1], P[:, 0]] = w
    D[P[:, 0], P[:, 1]] = D[P[:, 1], P[:, 0]] = delta
    Vm = np.diag(W.sum(axis=1)) - W
    dist = np.linalg.norm(X[:, None] - X[None], axis=2)
    Bm = -np.divide(W * D, dist, out=np.zeros_like(dist), where=dist > 0)
    np.fill_diagonal(Bm, 0.0)
    np.fill_diagonal(Bm, -Bm.sum(axis=1))
    stress = float(np.sum(np.triu(W * (D - dist) ** 2, 1)))
    return np.linalg.pinv(Vm) @ Bm @ X, Bm @ X, stress


@pytest.mark.parametrize("two_parts", [False, True])
def test_step_equals_dense_numpy(device, rng, two_parts):
    P, delta, w, X = problem(rng, two_parts=two_parts)
    Xr, BXr, sr = dense_reference(P, delta, w, X)
    # the pass alone
    op = SparseGuttmanOperator(PairCSR(P, delta, w, len(X)), device=device)
    BX, s = op.apply(X)
    np.testing.assert_allclose(BX, BXr, atol=1e-5 * np.abs(BXr).max())
    assert abs(s - sr) <= 1e-5 * sr
    # the whole step
    Xs, s2 = sparse_guttman_step(P, delta, w, X, device=device)
    np.testing.assert_allclose(Xs, Xr, atol=1e-5 * np.abs(Xr).max())
    assert s2 == s


def test_zero_weight_pairs_are_absent(device, rng):
    P, delta, w, X = problem(rng)
    keep = w > 0
    a, sa = sparse_guttman_step(P, delta, w, X, device=device)
    b, sb = sparse_guttman_step(P[keep], delta[keep], w[keep], X, device=device)
    np.testing.assert_array_equal(a, b)
    assert sa == sb


def test_repeated_pair_adds_its_terms(device, rng):
    P, delta, w, X = problem(rng, zero_weights=False)
    # the pair (P0) twice with weights w1, w2 and targets d1, d2 == once with w1 + w2 and the weighted mean target
    w1, w2, d1, d2 = 0.7, 1.9, 0.2, 0.5
    Pa = np.r_[P, P[:1], P[:1]]
    A, _ = sparse_guttman_step(Pa, np.r_[delta, d1, d2], np.r_[w, w1, w2], X, device=device)
    wb = w.copy()
    db = delta.copy()
    db[0] = (w[0] * delta[0] + w1 * d1 + w2 * d2) / (w[0] + w1 + w2)
    wb[0] = w[0] + w1 + w2
    B, _ = sparse_guttman_step(P, db, wb, X, device=device)
    np.testing.assert_allclose(A, B, atol=2e-5 * np.abs(B).max())


def test_stress_never_increases(device, rng):
    P, delta, w, X = problem(rng, two_parts=True)
    res = sparse_smacof(P, delta, w, X, max_iter=40, rtol=0.0, device=device)
    h = np.array(res.history)
    assert len(h) >= 5
    assert np.all(np.diff(h) <= 1e-6 * h[0]), np.diff(h).max()
    assert h[-1] < 0.9 * h[0]
    # zero mean on each pair-graph component
    lab = LaplacianSolver(PairCSR(P, delta, w, len(X))).labels
    for c in np.unique(lab):
        assert np.abs(res.X[lab == c].mean(axis=0)).max() < 1e-9


def test_device_cg_majorises(device, rng):
    P, delta, w, X = problem(rng, two_parts=True)
    if not resolve_device(device).is_warp:
        with pytest.raises(ValueError, match="Warp device"):
            sparse_smacof(P, delta, w, X, solver="cg", device=device)
        return
    res = sparse_smacof(P, delta, w, X, max_iter=40, rtol=0.0, solver="cg", cg_iters=5, cg_tol=None, device=device)
    h = np.array(res.history)
    # an inexact majorisation step: the stress still never increases
    assert np.all(np.diff(h) <= 1e-6 * h[0]), np.diff(h).max()
    exact = sparse_smacof(P, delta, w, X, max_iter=40, rtol=0.0, device=device)
    assert res.stress <= 1.05 * exact.stress
    # replaying the CG iterations as a CUDA graph (ignored on the CPU) runs the same kernels: same result
    gr = sparse_smacof(P, delta, w, X, max_iter=40, rtol=0.0, solver="cg", cg_iters=5, cg_tol=None, device=device,
                       tuning=SparseSmacofTuning(cuda_graph=True))
    np.testing.assert_array_equal(gr.X, res.X)
    assert gr.history == res.history
    # the CG's block size (on CUDA; the CPU runs one thread) changes only the order of the block sums
    bl = sparse_smacof(P, delta, w, X, max_iter=40, rtol=0.0, solver="cg", cg_iters=5, cg_tol=None, device=device,
                       tuning=SparseSmacofTuning(cg_block_dim=32))
    np.testing.assert_allclose(bl.X, res.X, atol=1e-4 * np.abs(res.X).max())
    # one CG step with many iterations is the exact Guttman step
    one = sparse_smacof(P, delta, w, X, max_iter=1, rtol=0.0, solver="cg", cg_iters=300, cg_tol=None, device=device)
    Xr, _, _ = dense_reference(P, delta, w, X)
    np.testing.assert_allclose(one.X, Xr, atol=1e-4 * np.abs(Xr).max())


def test_device_cg_to_tolerance_takes_the_factorisation_steps(device):
    """The default CG step (to cg_tol) is the exact step: same stopping step, same stress (Pickup's rule)."""
    if not resolve_device(device).is_warp:
        pytest.skip("solver='cg' runs on Warp devices (checked by test_device_cg_majorises)")
    from canonforms.canon.conformal import normalise_factor
    from canonforms.canon.methods.euclidean import BETA_RANDOM, euclidean_pairs, feature_points
    from canonforms.retrieval.synthetic import generate_model

    m = generate_model("humanoid", 0, 0, n_vertices=1000)
    V = m.vertices - m.vertices.mean(axis=0)
    V = V / np.linalg.norm(V, axis=1).max()
    idx, phi = feature_points(V, m.faces, pad=True)
    P, delta, w = euclidean_pairs(V, m.faces, idx, normalise_factor(phi), beta=BETA_RANDOM, normalised=False)
    exact = sparse_smacof(P, delta, w, V, solver="factor", device=device)
    cg = sparse_smacof(P, delta, w, V, solver="cg", device=device)
    assert cg.n_iter == exact.n_iter
    assert abs(cg.stress - exact.stress) <= 1e-4 * exact.stress
    # a fixed 10 iterations a step stops no later, never lower
    short = sparse_smacof(P, delta, w, V, solver="cg", cg_tol=None, device=device)
    assert short.n_iter <= exact.n_iter and short.stress >= cg.stress * (1 - 1e-6)
    with pytest.raises(ValueError, match="even"):
        sparse_smacof(P, delta, w, V, solver="cg", cg_iters=5, device=device)
    # the caller's word that the pairs are connected skips finding the components: the same run
    told = sparse_smacof(P, delta, w, V, solver="cg", device=device, connected=True)
    np.testing.assert_array_equal(told.X, cg.X)
    assert told.history == cg.history
    lone = np.flatnonzero(np.bincount(P.ravel(), minlength=len(V)) > 0)[-1]
    keep = (P != lone).all(axis=1)
    with pytest.raises(ValueError, match="connected=True"):
        sparse_smacof(P[keep], delta[keep], w[keep], V, solver="cg", device=device, connected=True)


def test_exact_configuration_is_a_fixed_point(device, rng):
    V, F = icosphere(2)
    E = unique_edges(F)
    delta = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    res = sparse_smacof(E, delta, np.ones(len(E)), V, max_iter=5, device=device)
    assert res.history[0] < 1e-9
    np.testing.assert_allclose(res.X, V - V.mean(axis=0), atol=1e-5)


def test_weight_laplacian_rows_sum_to_zero(rng):
    P, delta, w, _ = problem(rng)
    V = weight_laplacian(PairCSR(P, delta, w, 162))
    assert abs(V - V.T).max() == 0
    np.testing.assert_allclose(np.asarray(V.sum(axis=1)).ravel(), 0, atol=1e-12)


def test_tuning_and_bad_input(device, rng):
    P, delta, w, X = problem(rng)
    with pytest.raises(ValueError, match="power of two"):
        SparseSmacofTuning(block_dim=100)
    for bad in (100, 2048, -1):
        with pytest.raises(ValueError, match="cg_block_dim"):
            SparseSmacofTuning(cg_block_dim=bad)
    # the launch shape changes nothing but the float32 rounding order
    a, _ = sparse_guttman_step(P, delta, w, X, device=device, tuning=SparseSmacofTuning(block_dim=64))
    b, _ = sparse_guttman_step(P, delta, w, X, device=device)
    np.testing.assert_allclose(a, b, atol=1e-6 * np.abs(b).max())
    n = len(X)
    with pytest.raises(ValueError, match="itself"):
        PairCSR(np.r_[P, [[3, 3]]], np.r_[delta, 1.0], np.r_[w, 1.0], n)
    with pytest.raises(ValueError, match=">= 0"):
        PairCSR(P, delta, -w, n)
    with pytest.raises(ValueError, match="out of range"):
        PairCSR(np.r_[P, [[0, n]]], np.r_[delta, 1.0], np.r_[w, 1.0], n)
    with pytest.raises(ValueError, match="NaN"):
        PairCSR(P, np.where(np.arange(len(delta)) == 2, np.nan, delta), w, n)
    with pytest.raises(ValueError, match="one value a pair"):
        PairCSR(P, delta[:-1], w, n)
    X2 = X.copy()
    X2[5, 1] = np.inf
    with pytest.raises(ValueError, match="NaN"):
        sparse_smacof(P, delta, w, X2, device=device)
    with pytest.raises(ValueError, match="solver"):
        sparse_smacof(P, delta, w, X, solver="dense", device=device)


def test_check_points_names_the_argument():
    X = np.zeros((4, 3), dtype=np.int32)
    assert check_points(X, 4) is not None and check_points(X, 4).dtype == np.int32  # the dtype is the caller's
    with pytest.raises(ValueError, match=r"^X0 must be \(4, 3\), got shape \(4, 2\)"):
        check_points(np.zeros((4, 2)), 4, "X0")
    with pytest.raises(ValueError, match="^X must be real, got dtype bool"):
        check_points(np.zeros((4, 3), dtype=bool), 4)
    with pytest.raises(ValueError, match="^X must be real, got dtype complex128"):
        check_points(np.zeros((4, 3), dtype=complex), 4)
    with pytest.raises(ValueError, match="^X0 contains NaN/inf"):
        check_points(np.full((4, 3), np.nan), 4, "X0")
