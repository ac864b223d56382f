"""Heat-method geodesics (canon/heat.py): analytic cases, references, invariants, adjoint vs finite differences."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

import canonforms.canon.heat as heat
from canonforms.canon.heat import (
    HeatSolver,
    heat_geodesic_gradient,
    heat_geodesics_with_grad,
    mesh_components,
)
from canonforms.canon.operators import edge_adjacency
from meshes import grid, icosphere, two_spheres


def great_circle(V, S):
    return np.arccos(np.clip(V[S] @ V.T, -1.0, 1.0))


# ----------------------------------------------------------------------------- analytic cases

def test_flat_grid_close_to_euclidean():
    # Tolerances measured for this right-triangle grid at t = h^2: mean relative
    # error about 2% (Neumann, mean), 4% with pure Dirichlet (the zero boundary
    # bends the isolines, as the paper notes); worst absolute error about 1 h
    # (Neumann, mean), 3 h (Dirichlet, source two cells from the boundary).
    V, F = grid(21, 21)
    h = 1.0 / 20
    S = np.array([220, 0, 10, 57])
    E = np.linalg.norm(V[S][:, None] - V[None], axis=2)
    far = E > 0
    for boundary, tol, atol in (("neumann", 0.03, 1.5), ("dirichlet", 0.05, 4.0), ("mean", 0.03, 1.5)):
        D = HeatSolver(V, F, boundary=boundary).distances(S)
        assert D.shape == (4, len(V)) and D.dtype == np.float64
        np.testing.assert_array_equal(D[np.arange(4), S], 0.0)
        rel = np.abs(D - E)[far] / E[far]
        assert rel.mean() < tol, f"{boundary}: mean rel error {rel.mean():.4f} vs Euclidean"
        assert np.abs(D - E).max() < atol * h, f"{boundary}: max abs error {np.abs(D - E).max():.4f}"


def test_sphere_great_circle():
    V, F = icosphere(3)  # 642 vertices
    hs = HeatSolver(V, F)
    S = np.arange(0, len(V), 37)
    D = hs.distances(S)
    G = great_circle(V, S)
    far = G > 1e-9
    rel = np.abs(D - G)[far] / G[far]
    print(f"\nheat vs great circle, icosphere n={len(V)}: mean rel error {rel.mean():.4%}")
    assert rel.mean() < 0.025, f"mean relative error {rel.mean():.4f} vs great circle"
    assert np.abs(D - G).max() < 0.1


def test_refinement_reduces_sphere_error():
    errs = []
    for sub in (2, 3):
        V, F = icosphere(sub)
        S = np.array([0, 7])
        G = great_circle(V, S)
        far = G > 1e-9
        errs.append((np.abs(HeatSolver(V, F).distances(S) - G)[far] / G[far]).mean())
    assert errs[1] < errs[0], f"error did not shrink with refinement: {errs}"


def test_default_t_is_mean_edge_length_squared():
    V, F = icosphere(2)
    E = np.unique(np.sort(np.r_[F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1), axis=0)
    h = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1).mean()
    assert HeatSolver(V, F).t == pytest.approx(h * h, rel=1e-14)
    assert HeatSolver(V, F, t=0.3).t == 0.3


# ----------------------------------------------------------------------------- references

def test_matches_potpourri3d_heat():
    pp3d = pytest.importorskip("potpourri3d")
    V, F = icosphere(2)
    S = [0, 11, 100]
    D = HeatSolver(V, F).distances(S)
    P = np.stack([pp3d.MeshHeatMethodDistanceSolver(V, F).compute_distance(s) for s in S])
    # same discretisation (cotan L, lumped M, t = h^2, Neumann): equal up to
    # geometry-central's solver tolerances and its shift convention
    np.testing.assert_allclose(D, P, atol=2e-4 * np.pi)


def test_within_bound_of_dijkstra():
    # the edge graph only follows edges, so it overestimates the mesh geodesic
    # (6-12% on regular meshes); the heat distance sits below it, by less than
    # that bound
    V, F = icosphere(3)
    S = np.arange(0, len(V), 53)
    D = HeatSolver(V, F).distances(S)
    Dj = csgraph.dijkstra(edge_adjacency(V, F), indices=S)
    far = Dj > 0
    ratio = Dj[far] / D[far]
    assert np.mean(ratio) > 1.0, f"mean Dijkstra/heat {np.mean(ratio):.4f} should exceed 1"
    assert np.mean(ratio) < 1.15, f"mean Dijkstra/heat {np.mean(ratio):.4f}"
    assert np.all(D[far] < Dj[far] * 1.02 + 1e-9), "heat exceeds Dijkstra by more than 2%"


# ----------------------------------------------------------------------------- invariants

def test_all_pairs_symmetrised_by_mean():
    V, F = icosphere(2)
    hs = HeatSolver(V, F)
    raw = hs.all_pairs(symmetrize=False)
    np.testing.assert_allclose(raw, hs.distances(np.arange(len(V))), rtol=0, atol=1e-13)
    asym = np.abs(raw - raw.T).max()
    assert 0 < asym < 0.12, f"raw heat asymmetry {asym}"
    D = hs.all_pairs()
    np.testing.assert_array_equal(D, D.T)
    np.testing.assert_array_equal(np.diag(D), 0.0)
    np.testing.assert_allclose(D, 0.5 * (raw + raw.T), rtol=0, atol=1e-15)
    D32 = hs.all_pairs(dtype=np.float32)
    assert D32.dtype == np.float32
    np.testing.assert_allclose(D32, D, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("how", ["mean", "min"])
def test_symmetrize_tiles(how):
    from canonforms.kernels._symmetrize import symmetrize_inplace

    rng = np.random.default_rng(3)
    A = rng.random((37, 37))
    B = A.copy()
    symmetrize_inplace(B, how, tile=8)  # 37 = 4 * 8 + 5: tiles straddle the edge
    want = 0.5 * (A + A.T) if how == "mean" else np.minimum(A, A.T)
    np.testing.assert_array_equal(B, want)
    with pytest.raises(ValueError, match="how"):
        symmetrize_inplace(B, "max")


def test_disconnected_mesh_inf_between_components():
    V, F, V2, F2 = two_spheres()
    # plus one vertex in no face
    V3 = np.r_[V2, [[0.0, 9.0, 0.0]]]
    n = len(V)
    hs = HeatSolver(V3, F2)
    assert hs.n_components == 3
    S = np.array([0, 5, n + 3, 2 * n])
    D = hs.distances(S)
    assert np.all(np.isinf(D[:2, n:])) and np.all(np.isfinite(D[:2, :n]))
    assert np.all(np.isinf(D[2, :n])) and np.all(np.isfinite(D[2, n:2 * n])) and np.isinf(D[2, 2 * n])
    assert D[3, 2 * n] == 0.0 and np.all(np.isinf(D[3, :2 * n]))
    single = HeatSolver(V, F).distances([0, 5, 3])
    np.testing.assert_allclose(D[:2, :n], single[:2], rtol=0, atol=1e-10)
    np.testing.assert_allclose(D[2, n:2 * n], single[2], rtol=0, atol=1e-10)
    A = hs.all_pairs()
    assert np.isinf(A[0, n]) and np.isinf(A[n, 0]) and A[2 * n, 2 * n] == 0.0


def test_mesh_components_labels():
    _, _, V2, F2 = two_spheres()
    k, lab = mesh_components(F2, len(V2) + 2)
    assert k == 4
    assert len(set(lab[: len(V2) // 2])) == 1 and lab[0] != lab[len(V2) // 2]
    assert lab[-1] != lab[-2]


def test_factor_once_and_batches_agree(monkeypatch):
    V, F = icosphere(2)
    calls = []
    real = spla.splu
    monkeypatch.setattr(spla, "splu", lambda *a, **k: calls.append(1) or real(*a, **k))
    hs = HeatSolver(V, F)
    assert len(calls) == 2, "closed mesh: one heat and one Poisson factorization"
    S = np.arange(0, len(V), 3)
    a = hs.distances(S)
    b = hs.distances(S, batch_size=1)
    c = hs.distances(S, batch_size=7)
    hs.all_pairs(batch_size=50)
    assert len(calls) == 2, "distances() must reuse the factorizations"
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a, c, rtol=0, atol=1e-12)
    np.testing.assert_allclose(hs.distances(int(S[4])), a[4:5], rtol=0, atol=1e-12)


def test_device_argument_is_host_side(device):
    V, F = icosphere(1)
    ref = HeatSolver(V, F).distances([0, 3])
    np.testing.assert_array_equal(HeatSolver(V, F, device=device).distances([0, 3]), ref)


def test_bad_input():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="t must be"):
        HeatSolver(V, F, t=0.0)
    with pytest.raises(ValueError, match="t must be"):
        HeatSolver(V, F, t=np.nan)
    with pytest.raises(ValueError, match="boundary"):
        HeatSolver(V, F, boundary="robin")
    with pytest.raises(ValueError, match="faces"):
        HeatSolver(V, F[:, :2])
    with pytest.raises(ValueError, match="out of range"):
        HeatSolver(V, F + 100)
    with pytest.raises(ValueError, match="device"):
        HeatSolver(V, F, device="tpu")
    hs = HeatSolver(V, F)
    with pytest.raises(ValueError, match="out of range"):
        hs.distances([0, len(V)])
    with pytest.raises(ValueError, match="out of range"):
        hs.distances(-1)
    with pytest.raises(ValueError, match="empty"):
        hs.distances([])
    with pytest.raises(ValueError, match="integer"):
        hs.distances([0.5])
    with pytest.raises(ValueError, match="batch_size"):
        hs.distances([0], batch_size=0)
    with pytest.raises(ValueError, match="dL_dD"):
        heat_geodesic_gradient(V, F, [0, 1], np.ones((1, len(V))))
    with pytest.raises(ValueError, match="NaN"):
        heat_geodesic_gradient(V, F, [0], np.full((1, len(V)), np.nan))
    with pytest.raises(ValueError, match="different mesh"):
        heat_geodesic_gradient(V * 2, F, [0], np.ones((1, len(V))), solver=hs)
    with pytest.raises(ValueError, match="singular"):
        HeatSolver(np.zeros((3, 3)), np.array([[0, 1, 2]]), t=1.0)


# ----------------------------------------------------------------------------- gradient

def central_differences(f, V, h=1e-6):
    g = np.zeros_like(V)
    for i in range(V.shape[0]):
        for c in range(3):
            Xp, Xm = V.copy(), V.copy()
            Xp[i, c] += h
            Xm[i, c] -= h
            g[i, c] = (f(Xp) - f(Xm)) / (2 * h)
    return g


def check_gradient(V, F, S, W, **kw):
    g = heat_geodesic_gradient(V, F, S, W, **kw)

    def loss(X):
        D = HeatSolver(X, F, **kw).distances(S)
        return np.sum(np.where(np.isfinite(D), W * D, 0.0))

    fd = central_differences(loss, V)
    err = np.linalg.norm(g - fd) / np.linalg.norm(fd)
    assert err < 1e-4, f"adjoint vs central differences: relative error {err:.2e} ({kw})"
    return g


@pytest.mark.slow
@pytest.mark.parametrize("t", [None, 0.05])
def test_gradient_sphere(t, rng):
    V, F = icosphere(1)
    V = V * (1 + 0.05 * rng.standard_normal((len(V), 1)))  # not a symmetric sphere
    S = np.array([0, 5, 7])
    check_gradient(V, F, S, rng.standard_normal((3, len(V))), t=t)


@pytest.mark.slow
@pytest.mark.parametrize("boundary", ["neumann", "dirichlet", "mean"])
def test_gradient_boundary_modes(boundary, rng):
    V, F = grid(6, 5)
    V = V + 0.02 * rng.standard_normal(V.shape)  # off the plane, irregular
    S = np.array([0, 12, 4])  # 12 is interior, 0 and 4 on the boundary
    check_gradient(V, F, S, rng.standard_normal((3, len(V))), boundary=boundary)


@pytest.mark.slow
def test_gradient_disconnected(rng):
    V, F = icosphere(0)
    V2 = np.r_[V, V + [4.0, 0, 0]] * (1 + 0.05 * rng.standard_normal((2 * len(V), 1)))
    F2 = np.r_[F, F + len(V)]
    S = np.array([1, len(V) + 2])
    W = rng.standard_normal((2, len(V2)))
    g = check_gradient(V2, F2, S, W)
    assert np.abs(g).max() > 0


def test_gradient_translation_and_scale(rng):
    # invariants of any distance: translation leaves D unchanged, so the
    # gradient sums to zero; D is 1-homogeneous in V (t = h^2 scales too), so
    # sum_i <dL/dV_i, V_i> = sum dL/dD * D (Euler's theorem)
    V, F = icosphere(2)
    V = V * (1 + 0.05 * rng.standard_normal((len(V), 1)))
    S = np.array([3, 40])
    W = rng.standard_normal((2, len(V)))
    g = heat_geodesic_gradient(V, F, S, W)
    D = HeatSolver(V, F).distances(S)
    np.testing.assert_allclose(g.sum(axis=0), 0.0, atol=1e-9 * np.abs(g).sum())
    assert np.sum(g * V) == pytest.approx(np.sum(W * D), rel=1e-8)


def test_with_grad_convenience(rng):
    V, F = icosphere(1)
    S = [0, 9]
    target = rng.random((2, len(V)))

    def loss_fn(D):
        r = D - target
        return 0.5 * np.sum(r * r), r

    loss, D, g = heat_geodesics_with_grad(V, F, S, loss_fn)
    np.testing.assert_allclose(D, HeatSolver(V, F).distances(S), rtol=0, atol=1e-14)
    assert loss == pytest.approx(0.5 * np.sum((D - target) ** 2))
    np.testing.assert_allclose(g, heat_geodesic_gradient(V, F, S, D - target), rtol=1e-12, atol=1e-14)
    hs = HeatSolver(V, F)
    np.testing.assert_allclose(
        heat_geodesic_gradient(V, F, S, D - target, solver=hs), g, rtol=1e-12, atol=1e-14)


def test_torch_autograd_matches_adjoint(rng):
    torch = pytest.importorskip("torch")
    V, F = icosphere(1)
    S = np.array([0, 4])
    W = rng.standard_normal((2, len(V)))
    Vt = torch.tensor(V, dtype=torch.float64, requires_grad=True)
    D = heat.heat_geodesics_torch(Vt, F, S)
    (D * torch.tensor(W)).sum().backward()
    np.testing.assert_allclose(Vt.grad.numpy(), heat_geodesic_gradient(V, F, S, W), rtol=1e-10, atol=1e-12)
    assert torch.autograd.gradcheck(
        lambda X: heat.heat_geodesics_torch(X, F, S), (Vt.detach().clone().requires_grad_(),),
        eps=1e-6, atol=1e-5, rtol=1e-4)
