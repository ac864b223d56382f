"""Host-side symmetrisation of a square distance matrix in place (private to ``canonforms``).

One-source-at-a-time distances ``D[s, v]`` are not exactly symmetric: an
all-pairs matrix is made symmetric either by the minimum of ``D`` and
``D^T`` (front propagation, whose errors are one-sided overestimates) or by
their mean (the heat method).  Both are element-wise, so walking the matrix
in square tiles gives exactly the whole-matrix result without an ``(n, n)``
temporary; numpy arrays and memory maps alike.
"""

from __future__ import annotations

import numpy as np

__all__ = ["symmetrize_inplace"]


def symmetrize_inplace(D: np.ndarray, how: str, tile: int = 1024) -> None:
    """``D <- minimum(D, D^T)`` (``how="min"``) or ``(D + D^T) / 2`` (``how="mean"``), tile by tile.

    Parameters
    ----------
    D : (n, n) float array or memmap
        Overwritten.
    how : {"min", "mean"}
    tile : int
        Side of the square tiles (memory only: the result does not depend on it).
    """
    if how not in ("min", "mean"):
        raise ValueError(f"how must be 'min' or 'mean', got {how!r}")
    n = D.shape[0]
    for i in range(0, n, tile):
        for j in range(i, n, tile):
            a = np.asarray(D[i:i + tile, j:j + tile])
            bt = np.asarray(D[j:j + tile, i:i + tile]).T
            m = np.minimum(a, bt) if how == "min" else 0.5 * (a + bt)
            D[i:i + tile, j:j + tile] = m
            D[j:j + tile, i:i + tile] = m.T
