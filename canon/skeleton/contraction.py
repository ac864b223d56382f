"""Laplacian mesh contraction (Au, Tai, Chu, Cohen-Or, Lee 2008, "Skeleton extraction by mesh contraction").

Each iteration ``t`` solves, in least squares and independently for the x, y
and z coordinates,

    [ W_L L_t ] X_{t+1} = [ 0           ]
    [ W_H     ]           [ W_H X_t     ]

with ``L_t`` the cotangent Laplacian of the current (contracted) mesh
(:func:`canonforms.canon.operators.cotan_laplacian`, PSD convention; the
sign does not matter because only ``L^T L`` enters), ``W_L`` a scalar and
``W_H = diag(w_H,i)``.  The normal equations
``(W_L^2 L^T L + W_H^2) X = W_H^2 X_t`` are symmetric positive definite
(``W_H > 0``) and are solved with one sparse LU factorisation an iteration
(all three coordinates share it).  The Laplacian term pulls every vertex
towards the centroid of its cotangent-weighted neighbours, i.e. along the
inward normal in proportion to curvature; the attraction term holds it in
place.  Tubular parts shrink to curves.

Parameters of the public MATLAB code of Pickup et al. 2016 (which follows
Au et al.): the mesh is first centred on its bounding-box centre and scaled
to a largest vertex radius of 100; ``W_L^0 = 1e-3 sqrt(mean face area)``,
``W_H^0 = 1``; after each iteration ``W_L <- min(3 W_L, 2048)`` and
``w_H,i = min(sqrt(A_i^0 / A_i^t), 10000)`` with ``A_i`` the one-ring area of
vertex ``i`` (the product of the per-iteration factors
``sqrt(A_i^{t-1} / A_i^t)`` telescopes to this).  It stops after
``max_iter = 20`` iterations, when the total area falls below
``area_ratio = 0.01`` of the initial one, or when an iterate is not finite
or its area grows again (a degenerate solve); on the last two the previous
iterate is returned.

Invariants: the vertex order and the faces are those of the input; the
result is returned in the input's coordinates (the normalisation is undone).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..operators import cotan_laplacian, face_areas, symmetric_factor

__all__ = ["ContractionResult", "contract_mesh"]


@dataclass(frozen=True)
class ContractionResult:
    """Outcome of :func:`contract_mesh`.

    Attributes
    ----------
    vertices : (n, 3) float64
        Contracted positions in the input's coordinates.
    n_iter : int
        Solves accepted.
    area_ratio : float
        Final total area / initial total area.
    stop : str
        ``"area"``, ``"max_iter"``, ``"nonfinite"`` or ``"area_increase"``.
    """

    vertices: np.ndarray
    n_iter: int
    area_ratio: float
    stop: str


def _ring_areas(V, F, n):
    A = face_areas(V, F)
    return np.bincount(F.ravel(), weights=np.repeat(A, 3), minlength=n), float(A.sum())


def contract_mesh(V, F, *, max_iter: int = 20, area_ratio: float = 0.01, wl_scale: float = 1e-3,
                  sl: float = 3.0, wl_max: float = 2048.0, wh_max: float = 10000.0) -> ContractionResult:
    """Contract a closed triangle mesh towards its curve skeleton (see the module docstring).

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array
        A mesh whose vertices are all used by some face with non-zero area.
    max_iter : int
        Largest number of contraction solves (20 in the MATLAB code).
    area_ratio : float
        Stop once the total area is below this fraction of the initial one.
    wl_scale : float
        ``W_L^0 = wl_scale * sqrt(mean face area)`` (after normalising to radius 100).
    sl : float
        ``W_L`` growth factor an iteration.
    wl_max, wh_max : float
        Caps of ``W_L`` and of each ``w_H,i``.

    Returns
    -------
    ContractionResult

    Raises
    ------
    ValueError
        Wrong shapes, non-finite input, a vertex in no face, zero total area,
        or a first solve that is already not finite.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) == 0:
        raise ValueError(f"contract_mesh needs V (n, 3) and non-empty F (m, 3), got {V.shape} and {F.shape}")
    if not np.all(np.isfinite(V)):
        raise ValueError("contract_mesh: vertices contain NaN/inf")
    if F.min() < 0 or F.max() >= len(V):
        raise ValueError("contract_mesh: face index out of range")
    if max_iter < 0 or not (0.0 <= area_ratio < 1.0):
        raise ValueError(f"max_iter must be >= 0 and area_ratio in [0, 1), got {max_iter}, {area_ratio}")
    n = len(V)
    used = np.bincount(F.ravel(), minlength=n) > 0
    if not used.all():
        raise ValueError(f"contract_mesh: {int((~used).sum())} vertex(es) belong to no face")

    centre = 0.5 * (V.min(axis=0) + V.max(axis=0))
    radius = float(np.linalg.norm(V - centre, axis=1).max())
    if radius <= 0:
        raise ValueError("contract_mesh: all vertices coincide")
    scale = 100.0 / radius
    X = (V - centre) * scale
    ring0, area0 = _ring_areas(X, F, n)
    if area0 <= 0:
        raise ValueError("contract_mesh: the mesh has zero total area")
    # a vertex whose one-ring area is zero would get an infinite attraction weight; cap it
    ring0 = np.maximum(ring0, 1e-12 * area0 / n)
    wl = wl_scale * np.sqrt(area0 / len(F))
    wh = np.ones(n)
    stop, it, ratio = "max_iter", 0, 1.0
    prev_area = area0
    for it_try in range(max_iter):
        L = cotan_laplacian(X, F)
        A = (wl * wl) * (L.T @ L) + sp.diags(wh * wh)
        rhs = (wh * wh)[:, None] * X
        try:
            Xn = symmetric_factor(A, ordering="MMD_AT_PLUS_A").solve(rhs)
        except RuntimeError:  # exactly singular factor: a degenerate system
            Xn = np.full_like(X, np.nan)
        if not np.all(np.isfinite(Xn)):
            if it_try == 0:
                raise ValueError("contract_mesh: the first contraction solve is not finite (degenerate mesh)")
            stop = "nonfinite"
            break
        ring, area = _ring_areas(Xn, F, n)
        if area > prev_area * (1.0 + 1e-9):
            stop = "area_increase"
            break
        X, prev_area, it = Xn, area, it + 1
        ratio = area / area0
        if ratio < area_ratio:
            stop = "area"
            break
        wl = min(wl * sl, wl_max)
        wh = np.minimum(np.sqrt(ring0 / np.maximum(ring, 1e-300)), wh_max)
    return ContractionResult(X / scale + centre, it, float(ratio), stop)
