"""Test shapes of the detail-preserving rows (ARAP, segmentation): numpy + scikit-image only.

``dumbbell(res)``: two boxes joined by a thin square neck along x, the zero
set of a box-union signed distance meshed by marching cubes, outward
oriented; vertices with ``x < 0`` belong to the left box, ``x > 0`` the right.
"""

from __future__ import annotations

import numpy as np


def _box_sdf(P, centre, half):
    q = np.abs(P - centre) - half
    return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)


def dumbbell(res: int = 40, *, neck: float = 0.12) -> tuple[np.ndarray, np.ndarray]:
    """Two 1 x 1 x 1 boxes centred at x = -1 and x = +1 joined by a neck of half-width ``neck``."""
    from skimage.measure import marching_cubes

    lo, hi = np.array([-1.7, -0.7, -0.7]), np.array([1.7, 0.7, 0.7])
    h = (hi - lo)[1] / res
    axes = [np.arange(lo[k], hi[k] + h / 2, h) for k in range(3)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    d = np.minimum.reduce([
        _box_sdf(P, np.array([-1.0, 0, 0]), np.array([0.5, 0.5, 0.5])),
        _box_sdf(P, np.array([1.0, 0, 0]), np.array([0.5, 0.5, 0.5])),
        _box_sdf(P, np.zeros(3), np.array([0.6, neck, neck])),
    ])
    V, F, _, _ = marching_cubes(d, 0.0, spacing=(h, h, h), allow_degenerate=False)
    V = V + lo
    F = F.astype(np.int64)
    # outward orientation: positive signed volume
    vol = np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0
    if vol < 0:
        F = F[:, ::-1].copy()
    return V, F
