"""Variance-unfolding projected-gradient kernel: numpy references, constraint tolerance, SDP variance, a folded strip."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from canonforms.canon.meshops import icosphere
from canonforms.canon.unfold import (DistanceConstraints, bending_pairs, edge_constraints, hard_equalities,
                                     host_chebyshev, host_step, host_sweep, lle_penalty, lle_weights, pair_spread_matrix, two_ring_pairs, unfold)
from canonforms.kernels.unfold import UnfoldKernel, UnfoldTuning

from conftest import needs_warp_cpu

#: float32 kernels against float64 numpy, relative to the coordinates' magnitude
F32 = 2e-6
WARP_KERNEL = UnfoldTuning(host_on_cpu=False)  # the Warp CPU kernels themselves (explicit: not the host path)


def _strip(k=15, fold=0.0):
    """A 2 x k triangle strip along x, folded by ``fold`` radians about the line x = (k-1)/2."""
    V = np.zeros((2 * k, 3))
    V[:k, 0] = V[k:, 0] = np.arange(k, dtype=float)
    V[k:, 1] = 1.0
    F = np.array([f for i in range(k - 1) for f in ([i, i + 1, k + i], [i + 1, k + i + 1, k + i])])
    m = (k - 1) / 2
    x = V[:, 0] - m
    on = x > 0
    V[on, 0] = m + x[on] * np.cos(fold)
    V[on, 2] = x[on] * np.sin(fold)
    return V, F


def _variance(X):
    return float(np.mean(np.sum((X - X.mean(0)) ** 2, axis=1)))


def _kernel(X, c, A=None, B=None, device="cpu"):
    n = len(X)
    A = sp.csr_matrix((n, n)) if A is None else A
    return UnfoldKernel(X, A, B, *c.csr(n), device=device, tuning=WARP_KERNEL)


def test_one_step_matches_numpy(device, rng):
    V, F = icosphere(2)
    X = V + 0.05 * rng.standard_normal(V.shape)
    n = len(X)
    A = lle_penalty(lle_weights(V, F), 0.3) + pair_spread_matrix(np.array([[0, 5], [3, 100]]), np.array([0.5, 1.0]), n)
    B = 0.1 * rng.standard_normal((n, 3))
    c = edge_constraints(V, F)
    K = _kernel(X, c, A, B, device)
    K.step(0.05, 0.7)
    ref = host_step(X, A, B, 0.7, 0.05)
    assert np.abs(K.positions() - ref).max() < F32 * np.abs(ref).max()
    K.project(1, 1.5)
    ref = host_sweep(ref, c, 1.5)
    assert np.abs(K.positions() - ref).max() < 2 * F32 * np.abs(ref).max()


def test_sweep_with_bounds_and_stiffness_matches_numpy(device, rng):
    V, F = icosphere(2)
    n = len(V)
    E = edge_constraints(V, F)
    P = two_ring_pairs(F, n)
    lo = np.linalg.norm(V[P[:, 1]] - V[P[:, 0]], axis=1)
    c = DistanceConstraints.concat(E, DistanceConstraints.from_lengths(P, lo, lower_only=True, stiffness=0.4))
    X = 0.8 * V + 0.02 * rng.standard_normal(V.shape)
    K = _kernel(X, c, device=device)
    K.project(3, 1.2)
    ref = X
    for _ in range(3):
        ref = host_sweep(ref, c, 1.2)
    assert np.abs(K.positions() - ref).max() < 4 * F32
    assert K.violation() == pytest.approx(float(c.violation(ref).max()), rel=1e-4)


def test_projection_reaches_tolerance(device, rng):
    V, F = icosphere(2)
    c = edge_constraints(V, F)
    X = V + 0.01 * rng.standard_normal(V.shape)
    assert c.violation(X).max() > 0.1
    K = _kernel(X, c, device=device)
    sweeps, viol = K.project_until(1e-4, 5000, 1.5)
    assert viol <= 1e-4 and sweeps < 5000
    # the host-side check agrees: every edge constraint holds to the stated tolerance
    assert c.violation(K.positions()).max() <= 1e-4 * 1.01


def test_chebyshev_sweeps_match_numpy(device, rng):
    V, F = icosphere(2)
    c = edge_constraints(V, F)
    X = V + 0.01 * rng.standard_normal(V.shape)
    K = _kernel(X, c, device=device)
    sweeps, _ = K.project_until(1e-12, 40, 1.0, rho=0.99)  # 40 sweeps: 10 plain, 30 weighted
    ref = host_chebyshev(X, c, 1.0, 0.99, 40)
    assert sweeps == 40
    assert np.abs(K.positions() - ref).max() < 40 * F32 * np.abs(ref).max()


def test_chebyshev_sweeps_after_plain_sweeps_and_omega_change(device, rng):
    # plain sweeps swap two of the three position buffers between Chebyshev runs; every
    # run must still read the current and previous positions and write the third buffer
    V, F = icosphere(2)
    c = edge_constraints(V, F)
    X = V + 0.01 * rng.standard_normal(V.shape)
    K = _kernel(X, c, device=device)
    ref = X
    for omega, plain in ((1.0, 1), (1.2, 2), (1.0, 1)):
        K.project(plain, 1.5)
        for _ in range(plain):
            ref = host_sweep(ref, c, 1.5)
        assert K.project_until(1e-12, 23, omega, rho=0.99)[0] == 23
        ref = host_chebyshev(ref, c, omega, 0.99, 23)
        assert np.abs(K.positions() - ref).max() < 100 * F32 * np.abs(ref).max()


def test_chebyshev_projection_reaches_tolerance_sooner(device, rng):
    # a long strip stretched by 5 % along its length: the slow, limb-long mode of the plain sweeps
    V, F = _strip(k=80)
    c = edge_constraints(V, F)
    X = V * np.array([1.05, 1.0, 1.0]) + 1e-3 * rng.standard_normal(V.shape)
    plain, v0 = _kernel(X, c, device=device).project_until(1e-3, 20000, 1.5)
    K = _kernel(X, c, device=device)
    cheb, v1 = K.project_until(1e-3, 20000, 1.0, rho=0.999)
    assert v0 <= 1e-3 and v1 <= 1e-3 and cheb < plain / 3
    # the host-side check agrees: every edge holds to the stated tolerance
    assert c.violation(K.positions()).max() <= 1e-3 * 1.01


def test_polish_keeps_only_the_hard_equalities(device, rng):
    V, F = icosphere(2)
    n = len(V)
    E = edge_constraints(V, F)
    P = bending_pairs(F)
    lp = np.linalg.norm(V[P[:, 1]] - V[P[:, 0]], axis=1)
    P2 = two_ring_pairs(F, n)
    lo2 = np.linalg.norm(V[P2[:, 1]] - V[P2[:, 0]], axis=1)
    # springs that disagree with the edges (rest 20 % shorter) and lower bounds: left out of the polish
    c = DistanceConstraints.concat(E, DistanceConstraints.from_lengths(P, 0.8 * lp, stiffness=0.5),
                                   DistanceConstraints.from_lengths(P2, lo2, lower_only=True))
    h = hard_equalities(c)
    assert len(h.pairs) == len(E.pairs)
    r = unfold(V + 0.01 * rng.standard_normal(V.shape), c, iterations=0, settle=50, tol=1e-3, device=device,
               tuning=WARP_KERNEL)
    assert r.converged and r.violation <= 1e-3 and E.violation(r.X).max() <= 1e-3 * 1.01
    assert r.mean_violation == pytest.approx(float(E.violation(r.X).mean()), rel=1e-6, abs=1e-7)


def test_deterministic(device, rng):
    V, F = _strip(fold=2.0)
    c = edge_constraints(V, F)
    runs = [unfold(V, c, iterations=50, device=device, tuning=WARP_KERNEL).X for _ in range(2)]
    assert np.array_equal(runs[0], runs[1])


def test_folded_strip_unfolds_flat(device):
    V, F = _strip(fold=2.6)  # folded by ~150 degrees
    c = edge_constraints(V, F)
    r = unfold(V, c, device=device, tuning=WARP_KERNEL)
    assert r.converged and r.violation <= 1e-3
    sv = np.linalg.svd(r.X - r.X.mean(0), compute_uv=False)
    flat, _ = _strip(fold=0.0)
    assert sv[2] < 0.02 * sv[0]  # planar to 2 % of its length
    assert _variance(r.X) == pytest.approx(_variance(flat), rel=5e-3)


def test_variance_matches_sdp(device):
    """Maximum variance unfolding as an SDP (cvxpy + Clarabel) on a 30-vertex strip: the kernel reaches its variance."""
    cp = pytest.importorskip("cvxpy")
    V, F = _strip(k=15, fold=1.2)
    c = edge_constraints(V, F)
    n = len(V)
    K = cp.Variable((n, n), PSD=True)
    i, j = c.pairs[:, 0], c.pairs[:, 1]
    cons = [cp.sum(K) == 0] + [K[a, a] + K[b, b] - 2 * K[a, b] == l * l for a, b, l in zip(i, j, c.lo)]
    prob = cp.Problem(cp.Maximize(cp.trace(K)), cons)
    prob.solve(solver=cp.CLARABEL)
    sdp_var = float(prob.value) / n
    r = unfold(V, c, tol=1e-4, max_polish=20000, device=device, tuning=WARP_KERNEL)
    assert r.violation <= 1e-4
    # within 0.2 %: the edges still hold to 1e-4 relative, which allows that much extra spread
    assert _variance(r.X) == pytest.approx(sdp_var, rel=2e-3)


@needs_warp_cpu
def test_host_path_equals_kernel_path():
    V, F = _strip(fold=2.0)
    c = edge_constraints(V, F)
    a = unfold(V, c, iterations=40, tol=1e-3, device="cpu", tuning=UnfoldTuning(host_on_cpu=True)).X
    b = unfold(V, c, iterations=40, tol=1e-3, device="cpu", tuning=WARP_KERNEL).X
    assert np.abs(a - b).max() < 1e-3 * np.abs(a).max()


def test_constraint_builders():
    V, F = icosphere(1)
    n = len(V)
    P2 = two_ring_pairs(F, n)
    E = edge_constraints(V, F).pairs
    assert len(np.intersect1d(P2[:, 0] * n + P2[:, 1], E[:, 0] * n + E[:, 1])) == 0
    B = bending_pairs(F)
    assert len(B) == len(E)  # closed manifold: one pair per edge (no duplicates on a 2-sphere this fine)
    W = lle_weights(V, F)
    assert np.allclose(np.asarray(W.sum(axis=1)).ravel(), 1.0)
    A = lle_penalty(W, 1.0)
    assert abs(A - A.T).max() < 1e-12 and np.linalg.eigvalsh(A.toarray()).min() > -1e-9


def test_bad_input():
    V, F = icosphere(1)
    # (validation happens before any kernel is built: runs on a GPU box without Warp's CPU compiler too)
    c = edge_constraints(V, F)
    n = len(V)
    with pytest.raises(ValueError, match="NaN"):
        unfold(np.full_like(V, np.nan), c)
    with pytest.raises(ValueError, match="omega"):
        unfold(V, c, omega=2.5)
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        unfold(V[:, :2], c)
    with pytest.raises(ValueError, match="lower bounds"):
        DistanceConstraints(c.pairs, np.zeros(len(c.lo)), c.hi, c.w)
    with pytest.raises(ValueError, match="stiffness"):
        DistanceConstraints(c.pairs, c.lo, c.hi, np.full(len(c.lo), 2.0))
    with pytest.raises(ValueError, match="A must be"):
        UnfoldKernel(V, np.eye(n), None, *c.csr(n))
    with pytest.raises(ValueError, match="power of two"):
        UnfoldTuning(block_dim=100)
