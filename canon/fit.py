"""Geodesic-prior shape fitting: move vertices until their heat-method distances match a target.

The LIMP supplement (Cosmo et al. 2020, section 2.1) shows that the
differentiable heat method lets one optimise a shape for a metric: fitting
a mesh to the distance matrix of a sphere yields a "deflated ball" (an
isometric-ish surface, not necessarily round, since the metric fixes the
shape only up to isometry and the heat method is approximate).

:func:`fit_geodesics` minimises

    ``E(V) = sum_{s, j} (D_sj(V) - T_sj)^2 / sum T_sj^2
             + lam * sum_e (l_e(V) - l_e(V0))^2 / sum_e l_e(V0)^2``

with ``D(V)`` the heat-method distances from the ``sources`` rows
(:class:`~canonforms.canon.heat.HeatSolver`), their exact gradient by the
adjoint of :func:`~canonforms.canon.heat.heat_geodesic_gradient`, and an
edge regulariser keeping edge lengths near the start's (it stops the
triangles from degenerating, which the metric term alone allows).  The
optimiser is scipy's L-BFGS-B on the flattened positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from .heat import HeatSolver, heat_geodesic_gradient
from .mesh import Mesh
from .quality import unique_edges

__all__ = ["FitResult", "fit_geodesics", "fit_objective"]


@dataclass
class FitResult:
    """Output of :func:`fit_geodesics`.

    Attributes
    ----------
    vertices : (n, 3) float64
    rel_error_before, rel_error_after : float
        ``||D - T||_F / ||T||_F`` over the source rows, at the start and the end.
    loss : float
    n_iter : int
    """

    vertices: np.ndarray
    rel_error_before: float
    rel_error_after: float
    loss: float
    n_iter: int


def _check_target(D_target, sources, n):
    T = np.asarray(D_target, dtype=np.float64)
    if sources is None:
        if T.shape != (n, n):
            raise ValueError(f"D_target must be ({n}, {n}) when sources is None, got {T.shape}")
        sources = np.arange(n)
    else:
        sources = np.atleast_1d(np.asarray(sources))
        if sources.dtype.kind not in "iu":
            raise ValueError(f"sources must be integer vertex indices, got dtype {sources.dtype}")
        if T.shape == (n, n):
            T = T[sources]
        if T.shape != (len(sources), n):
            raise ValueError(f"D_target must be ({len(sources)}, {n}) or ({n}, {n}), got {T.shape}")
        if sources.min() < 0 or sources.max() >= n:
            raise ValueError(f"sources out of range [0, {n})")
    if not np.all(np.isfinite(T)):
        raise ValueError("D_target contains NaN/inf (disconnected target?)")
    if np.any(T < 0) or not np.any(T > 0):
        raise ValueError("D_target must be non-negative and not all zero")
    return T, sources.astype(np.int64)


def fit_objective(V, F, T, sources, E, l0, lam: float):
    """``(E(V), dE/dV (n, 3))`` of the module docstring (heat ``t`` follows ``V``)."""
    solver = HeatSolver(V, F)
    D = solver.distances(sources)
    R = D - T
    nt = float(np.sum(T * T))
    loss = float(np.sum(R * R)) / nt
    g = heat_geodesic_gradient(V, F, sources, 2.0 * R / nt, solver=solver)
    d = V[E[:, 1]] - V[E[:, 0]]
    L = np.linalg.norm(d, axis=1)
    nl = float(l0 @ l0)
    loss += lam * float(np.sum((L - l0) ** 2)) / nl
    ge = (2.0 * lam / nl) * ((L - l0) / np.where(L > 0, L, 1.0))[:, None] * d
    np.add.at(g, E[:, 1], ge)
    np.add.at(g, E[:, 0], -ge)
    return loss, g


def fit_geodesics(mesh: Mesh, D_target, *, sources=None, lam: float = 0.1, max_iter: int = 100,
                  gtol: float = 1e-8) -> FitResult:
    """Fit vertex positions so that heat-method distances match ``D_target``.

    Parameters
    ----------
    mesh : Mesh
        Start shape; its faces are kept.
    D_target : (n, n) or (k, n) float64
        Target distances (rows = ``sources``).
    sources : (k,) int, optional
        Source vertices of the fitted rows (default all ``n``).
    lam : float
        Weight of the edge regulariser (default 0.1).
    max_iter : int
        L-BFGS iterations (default 100).
    gtol : float
        L-BFGS projected-gradient tolerance (default 1e-8).

    Returns
    -------
    FitResult
    """
    if not isinstance(mesh, Mesh):
        raise TypeError(f"fit_geodesics needs a canonforms Mesh, got {type(mesh).__name__}")
    if lam < 0:
        raise ValueError(f"lam must be >= 0, got {lam}")
    V0 = np.asarray(mesh.vertices, dtype=np.float64)
    F = np.asarray(mesh.faces, dtype=np.int64)
    n = len(V0)
    T, S = _check_target(D_target, sources, n)
    E = unique_edges(F)
    l0 = np.linalg.norm(V0[E[:, 1]] - V0[E[:, 0]], axis=1)
    nT = float(np.linalg.norm(T))

    def rel(V):
        return float(np.linalg.norm(HeatSolver(V, F).distances(S) - T) / nT)

    def fun(x):
        loss, g = fit_objective(x.reshape(n, 3), F, T, S, E, l0, lam)
        return loss, g.ravel()

    before = rel(V0)
    opt = minimize(fun, V0.ravel(), jac=True, method="L-BFGS-B", options=dict(maxiter=int(max_iter), gtol=gtol))
    V = opt.x.reshape(n, 3)
    return FitResult(V, before, rel(V), float(opt.fun), int(opt.nit))
