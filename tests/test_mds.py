"""MDS solvers (canon/mds.py) and the registered MDS methods (canon/methods/geodesic_mds.py)."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import Mesh, canonical_form
from canonforms.canon.mds import classical_scaling, fastmap, landmark_mds, nystrom_mds, smacof
from conftest import BACKENDS  # the run's backends (CANONFORMS_TEST_BACKENDS)
from meshes import bent_tube

# the first backend of the run ("cpu" here; "cuda:0" on the GPU box, whose Warp has no CPU compiler)
HOST = BACKENDS[0]
HAS_OPENCL = any(b.startswith("opencl") for b in BACKENDS)


def _dist(P):
    return np.linalg.norm(P[:, None] - P[None], axis=2)


def _noisy(rng, n, noise=0.1):
    D = _dist(rng.normal(size=(n, 3))) * (1 + noise * rng.random((n, n)))
    D = 0.5 * (D + D.T)
    np.fill_diagonal(D, 0.0)
    return D


def _procrustes_residual(A, B, *, scale=False):
    """RMS of A - (R B + t) after the best rotation/reflection R (and scale) and translation."""
    A0, B0 = A - A.mean(0), B - B.mean(0)
    U, S, Vt = np.linalg.svd(B0.T @ A0)
    R = U @ Vt
    s = S.sum() / (B0 ** 2).sum() if scale else 1.0
    return float(np.sqrt(((A0 - s * B0 @ R) ** 2).sum(axis=1).mean()))


# ----------------------------------------------------------------------------- SMACOF


def test_textbook_step_borg_groenen(device):
    # Borg & Groenen, Modern Multidimensional Scaling, p. 154 (scikit-learn's test_smacof)
    sim = np.array([[0, 5, 3, 4], [5, 0, 2, 2], [3, 2, 0, 1], [4, 2, 1, 0]], dtype=float)
    Z = np.array([[-0.266, -0.539], [0.451, 0.252], [0.016, -0.238], [-0.200, 0.524]])
    res = smacof(sim, init=Z, n_components=2, max_iter=1, rtol=0.0, device=device)
    X_true = np.array([[-1.415, -2.471], [1.633, 1.107], [0.249, -0.067], [-0.468, 1.431]])
    np.testing.assert_array_almost_equal(res.embedding_, X_true, decimal=3)
    assert res.n_iter_ == 1 and res.embedding_.shape == (4, 2)


@pytest.mark.parametrize("metric", [True, False])
def test_matches_sklearn_from_same_start(device, rng, metric):
    sk_smacof = pytest.importorskip("sklearn.manifold").smacof  # not on the GPU box

    n = 130
    D = _noisy(rng, n, noise=0.3)
    X0 = rng.uniform(size=(n, 3))
    ours = smacof(D, n_components=3, metric=metric, init=X0, max_iter=40, rtol=0.0, device=device)
    X_sk, s1_sk, it_sk = sk_smacof(
        D, metric=metric, n_components=3, init=X0, n_init=1, n_jobs=None, max_iter=40, verbose=0,
        eps=0.0, random_state=0, return_n_iter=True, normalized_stress=True,
    )
    assert ours.n_iter_ == it_sk == 40
    # same iterates up to float32 rounding; non-metric Stress-1 is ours against the disparities
    # fitted to the final X, scikit-learn's against the previous ones: ours may be lower, by < 0.5%
    assert np.abs(ours.embedding_ - X_sk).max() < 1e-3 * np.abs(X_sk).max()
    if metric:
        assert ours.stress1_ == pytest.approx(s1_sk, rel=1e-5)
        _, raw_sk = sk_smacof(D, metric=True, n_components=3, init=X0, n_init=1, n_jobs=None, max_iter=40,
                              verbose=0, eps=0.0, random_state=0, return_n_iter=False,
                              normalized_stress=False)
        assert ours.stress_ == pytest.approx(raw_sk, rel=1e-5)
    else:
        assert s1_sk * (1 - 5e-3) <= ours.stress1_ <= s1_sk * (1 + 1e-6)


@pytest.mark.parametrize("metric", [True, False])
def test_stress_never_increases(device, rng, metric):
    D = _noisy(rng, 90, noise=0.3)
    res = smacof(D, metric=metric, max_iter=60, rtol=0.0, random_state=3, device=device)
    col = 0 if metric else 1
    h = res.history_[:, col]
    # metric: raw stress (a majorisation guarantee); non-metric: Stress-1 after the first update
    start = 0 if metric else 1
    assert np.all(np.diff(h[start:]) <= 1e-5 * h[start])
    assert res.stress1_ == pytest.approx(res.history_[-1, 1])


def test_recovers_euclidean_configuration(device, rng):
    n = 200
    P = rng.normal(size=(n, 3)) * np.array([3.0, 2.0, 1.0])
    D = _dist(P)
    res = smacof(D, init="classical", max_iter=100, rtol=1e-9, device=device)
    assert _procrustes_residual(P, res.embedding_) < 1e-3
    assert res.stress1_ < 1e-4
    # from a random start too (a local minimum is possible in principle; this seed reaches the global one)
    res = smacof(D, init=None, random_state=0, max_iter=300, rtol=1e-9, device=device)
    assert _procrustes_residual(P, res.embedding_) < 2e-2


def test_rtol_stops_early(rng):
    D = _noisy(rng, 80)
    res = smacof(D, max_iter=300, rtol=1e-3, random_state=0, device=HOST)
    assert res.converged_ and res.n_iter_ < 300
    h = res.history_[:, 0]
    assert h[-2] / h[-1] - 1 < 1e-3
    assert np.all(h[:-2] / h[1:-1] - 1 >= 1e-3)


def test_weighted_smacof_reduces_weighted_stress(device, rng):
    n = 60
    D = _noisy(rng, n)
    W = rng.random((n, n))
    W = 0.5 * (W + W.T)
    res = smacof(D, weights=W, max_iter=30, rtol=0.0, random_state=1, device=device)
    h = res.history_[:, 0]
    assert np.all(np.diff(h) <= 1e-5 * h[0])
    X = res.embedding_
    assert res.stress_ == pytest.approx(0.5 * float((W * (D - _dist(X)) ** 2).sum()), rel=1e-4)


def test_smacof_bad_input(rng):
    D = _noisy(rng, 10)
    with pytest.raises(ValueError, match="symmetric"):
        smacof(D + np.triu(np.ones_like(D)), device=HOST)
    with pytest.raises(ValueError, match="diagonal"):
        smacof(D + np.eye(10), device=HOST)
    with pytest.raises(ValueError, match="NaN/inf"):
        smacof(np.where(D > 1, np.inf, D), device=HOST)
    with pytest.raises(ValueError, match="at most 3"):
        smacof(D, n_components=4, device=HOST)
    with pytest.raises(ValueError, match="init"):
        smacof(D, init="pca", device=HOST)
    with pytest.raises(ValueError, match="init"):
        smacof(D, init=np.zeros((9, 3)), device=HOST)
    with pytest.raises(ValueError, match="weights"):
        smacof(D, metric=False, weights=np.ones_like(D), device=HOST)


# ----------------------------------------------------------------------------- classical, FastMap, Nyström


@pytest.mark.parametrize("n", [50, 700])  # dense eigh path and the eigsh path
def test_classical_scaling_equals_eigh(rng, n):
    D = _noisy(rng, n, noise=0.05)
    X = classical_scaling(D, 3)
    J = np.eye(n) - 1.0 / n
    B = -0.5 * J @ (D**2) @ J
    w, V = np.linalg.eigh(B)
    Xr = V[:, ::-1][:, :3] * np.sqrt(w[::-1][:3])
    # eigenvectors up to sign
    for c in range(3):
        s = np.sign(Xr[:, c] @ X[:, c])
        np.testing.assert_allclose(X[:, c], s * Xr[:, c], atol=1e-8 * np.abs(Xr).max())
    np.testing.assert_allclose(classical_scaling(D**2, 3, squared=True), X, atol=1e-10 * np.abs(X).max())


def test_classical_scaling_recovers_points(rng):
    P = rng.normal(size=(120, 3))
    X = classical_scaling(_dist(P), 3)
    assert _procrustes_residual(P, X) < 1e-10


def test_fastmap_reproduces_exact_distances(rng):
    n = 300
    P = rng.normal(size=(n, 3)) * np.array([4.0, 2.0, 1.0])
    D = _dist(P)
    calls = []

    def rows(src):
        calls.append(len(src))
        return D[src]

    X = fastmap(rows, n, 3, n_pivot_iter=2, random_state=0)
    np.testing.assert_allclose(_dist(X), D, atol=1e-8 * D.max())
    assert sum(calls) <= 3 * (2 * 2 + 1)  # pivot rows only, never the full matrix


def test_landmark_mds_on_exact_points(rng):
    n = 400
    P = rng.normal(size=(n, 3))
    idx = rng.choice(n, size=12, replace=False)
    X = landmark_mds(_dist(P)[idx], idx, 3)
    assert _procrustes_residual(P, X) < 1e-8


def test_nystrom_mds_exact_on_euclidean(rng):
    n = 300
    P = rng.normal(size=(n, 3))
    idx = rng.choice(n, size=20, replace=False)
    Z = nystrom_mds((_dist(P) ** 2)[:, idx], idx, 3)
    assert _procrustes_residual(P, Z) < 1e-8


def test_nystrom_close_to_classical_on_mesh():
    from canonforms.canon.geodesics import geodesic_distances
    from canonforms.canon.sampling import farthest_point_sampling

    mesh = bent_tube(60.0)
    D = geodesic_distances(mesh.vertices, mesh.faces, method="fmm", device=HOST)
    X_full = classical_scaling(D, 3)
    scale = np.sqrt((X_full**2).sum(1).mean())
    rel = {}
    for q in (10, 20):
        idx, DL = farthest_point_sampling(mesh.vertices, mesh.faces, q, seed=0, method="fmm", device=HOST)
        Z = nystrom_mds((DL**2).T, idx, 3)
        rel[q] = [_procrustes_residual(X_full[:, :c], Z[:, :c]) / scale for c in (1, 3)]
        print(f"Nystrom MDS q={q}: relative Procrustes residual vs full classical scaling,"
              f" first axis {rel[q][0]:.4f}, all three {rel[q][1]:.4f}")
    # measured: q=10 0.010 / 0.29 (10 landmarks on a thin tube barely see its cross-section),
    # q=20 0.006 / 0.027
    assert rel[10][0] < 0.03 and rel[20][0] < 0.03
    assert rel[20][1] < 0.05
    assert rel[20][1] < rel[10][1]


def test_solver_bad_input(rng):
    with pytest.raises(ValueError, match="landmark_idx"):
        nystrom_mds(np.ones((10, 3)), np.array([0, 0, 1]))
    with pytest.raises(ValueError, match="landmark_idx"):
        landmark_mds(np.ones((3, 10)), np.array([0, 1, 99]))
    with pytest.raises(ValueError, match="n_components"):
        classical_scaling(_noisy(rng, 5), 0)
    with pytest.raises(ValueError, match="dist_fn"):
        fastmap(lambda s: np.full((1, 5), np.inf), 5)


# ----------------------------------------------------------------------------- registered methods

MDS_METHODS = ["classic_mds", "fast_mds", "ls_mds", "nonmetric_mds", "accelerated_mds_10", "accelerated_mds_20"]


@pytest.fixture(scope="module")
def poses():
    return bent_tube(10.0, radius=0.8), bent_tube(100.0, radius=0.8)


@pytest.mark.parametrize("method", MDS_METHODS)
def test_method_canonical_form_and_pose_invariance(poses, method):
    a, b = poses
    ca = canonical_form(a, method, device=HOST)
    cb = canonical_form(b, method, device=HOST)
    for m, c in [(a, ca), (b, cb)]:
        assert c.vertices.shape == m.vertices.shape and np.all(np.isfinite(c.vertices))
        np.testing.assert_array_equal(c.faces, m.faces)
    size = np.sqrt(((a.vertices - a.vertices.mean(0)) ** 2).sum(1).mean())
    before = _procrustes_residual(a.vertices, b.vertices) / size
    after = _procrustes_residual(ca.vertices, cb.vertices) / size
    print(f"{method}: pose residual after rigid alignment, original {before:.4f}, canonical {after:.4f}")
    # FastMap is the crudest (the paper's weakest MDS row): measured 0.33 vs 0.50 here
    factor = 0.75 if method == "fast_mds" else 0.5
    assert after < factor * before, (before, after)


def test_method_on_opencl_and_simplified(poses):
    a, _ = poses
    if HAS_OPENCL:
        c = canonical_form(a, "ls_mds", device="opencl", max_iter=10)
        assert np.all(np.isfinite(c.vertices))
    c2 = canonical_form(a, "classic_mds", device=HOST, simplify_to=120)
    full = canonical_form(a, "classic_mds", device=HOST)
    size = np.sqrt(((full.vertices - full.vertices.mean(0)) ** 2).sum(1).mean())
    assert _procrustes_residual(full.vertices, c2.vertices) / size < 0.1


def test_disconnected_mesh_is_finite():
    a = bent_tube(0.0)
    V = np.vstack([a.vertices, a.vertices + np.array([5.0, 0, 0])])
    F = np.vstack([a.faces, a.faces + len(a.vertices)])
    two = Mesh(V, F)
    for method in ["classic_mds", "accelerated_mds_10", "fast_mds"]:
        c = canonical_form(two, method, device=HOST)
        assert np.all(np.isfinite(c.vertices))


def test_method_bad_parameters(poses):
    with pytest.raises(ValueError, match="geodesic_method"):
        canonical_form(poses[0], "classic_mds", geodesic_method="exact")
    with pytest.raises(ValueError, match="simplify_to"):
        canonical_form(poses[0], "ls_mds", simplify_to=2)


@pytest.mark.parametrize("method", MDS_METHODS + ["gps"])
def test_zero_area_mesh_is_refused(method):
    """All vertices at one point: a clear error, not an all-zero 'canonical form'."""
    flat = Mesh(np.zeros((4, 3)), np.array([[0, 1, 2], [0, 2, 3]]), name="collapsed")
    with pytest.raises(ValueError, match="zero surface area"):
        canonical_form(flat, method, device=HOST)
    # the original mesh is still its own (trivial) canonical form
    np.testing.assert_array_equal(canonical_form(flat, "original").vertices, flat.vertices)
