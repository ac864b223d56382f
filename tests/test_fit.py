"""Geodesic-prior shape fitting (LIMP supplement 2.1) and the torch wrapper of the heat geodesics."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import Mesh
from canonforms.canon.fit import fit_geodesics, fit_objective
from canonforms.canon.heat import HeatSolver, heat_geodesic_gradient, heat_geodesics_torch
from canonforms.canon.meshops import icosphere
from canonforms.canon.quality import unique_edges


@pytest.fixture(scope="module")
def sphere():
    V, F = icosphere(2)
    return V, F, HeatSolver(V, F).all_pairs()


def test_fit_to_sphere_metric(sphere):
    V, F, T = sphere
    W = V * np.array([1.6, 1.0, 0.7])  # an ellipsoid with the sphere's connectivity
    S = np.arange(0, len(V), 8)
    r = fit_geodesics(Mesh(W, F), T, sources=S, max_iter=25)
    # measured: 0.209 -> about 0.03 with 60 iterations; 25 must at least halve it
    assert r.rel_error_before > 0.15
    assert r.rel_error_after < 0.5 * r.rel_error_before
    assert np.all(np.isfinite(r.vertices))


def test_objective_gradient_matches_finite_differences(sphere, rng):
    V, F, T = sphere
    X = V * np.array([1.2, 1.0, 0.9]) + 0.01 * rng.standard_normal(V.shape)
    S = np.array([0, 17, 40])
    E = unique_edges(F)
    l0 = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    _, g = fit_objective(X, F, T[S], S, E, l0, 0.1)
    dirs = rng.standard_normal((3,) + X.shape)
    for d in dirs:
        h = 1e-6
        fp, _ = fit_objective(X + h * d, F, T[S], S, E, l0, 0.1)
        fm, _ = fit_objective(X - h * d, F, T[S], S, E, l0, 0.1)
        assert (fp - fm) / (2 * h) == pytest.approx(float(np.sum(g * d)), rel=1e-4, abs=1e-9)


def test_bad_target(sphere):
    V, F, T = sphere
    with pytest.raises(ValueError, match="D_target"):
        fit_geodesics(Mesh(V, F), T[:3])
    with pytest.raises(ValueError, match="NaN"):
        fit_geodesics(Mesh(V, F), np.full_like(T, np.nan))


@pytest.mark.parametrize("tdev", ["cpu", "cuda"])
def test_torch_wrapper(sphere, rng, tdev):
    torch = pytest.importorskip("torch")
    if tdev == "cuda" and not torch.cuda.is_available():
        pytest.skip("torch has no CUDA device here")
    V, F, _ = sphere
    S = np.array([0, 50])
    W = rng.standard_normal((2, len(V)))
    Vt = torch.tensor(V, dtype=torch.float64, device=tdev, requires_grad=True)
    D = heat_geodesics_torch(Vt, F, S)
    assert D.device.type == tdev
    (D * torch.tensor(W, device=tdev)).sum().backward()
    ref = heat_geodesic_gradient(V, F, S, W)
    assert np.allclose(Vt.grad.cpu().numpy(), ref, rtol=1e-10, atol=1e-12)
