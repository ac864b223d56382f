"""Validation of a triangle mesh or a sparse graph handed to a kernel (private to ``canonforms``).

One check for every kernel that takes ``(V, F)`` arrays: ``V`` real,
``(n, 3)`` and finite, ``F`` integer ``(m, 3)`` indexing rows of ``V``.  The
arrays come back as contiguous ``float64`` / ``int64`` copies, so a kernel
never sees a wrong dtype, a NaN or an out-of-range index.  One check for
every kernel that gathers over a CSR structure (:func:`check_csr`): row
pointers and column indices, returned as ``int32``.
"""

from __future__ import annotations

import numpy as np

__all__ = ["check_mesh", "check_csr"]


def check_mesh(V, F, *, max_coordinate: float | None = None, allow_empty: bool = True):
    """``(V float64 (n, 3), F int64 (m, 3))``, or a ``ValueError`` that says what is wrong.

    ``max_coordinate`` bounds ``|V|`` (kernels whose fixed-point arithmetic
    needs it); ``allow_empty=False`` refuses a mesh without triangles.
    """
    V = np.asarray(V)
    if V.ndim != 2 or V.shape[1] != 3:
        raise ValueError(f"V must be (n, 3), got shape {V.shape}")
    if not (np.issubdtype(V.dtype, np.floating) or np.issubdtype(V.dtype, np.integer)):
        raise ValueError(f"V must be real numbers, got dtype {V.dtype}")
    V = np.ascontiguousarray(V, dtype=np.float64)
    if not np.all(np.isfinite(V)):
        raise ValueError("V contains NaN or inf")
    if max_coordinate is not None and V.size and np.abs(V).max() > max_coordinate:
        raise ValueError(f"V has a coordinate of magnitude {np.abs(V).max():.3g} > {max_coordinate:g};"
                         " normalise the mesh into the unit ball first")
    F = np.asarray(F)
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"F must be (m, 3), got shape {F.shape}")
    if F.size and not np.issubdtype(F.dtype, np.integer):
        raise ValueError(f"F must be integer vertex indices, got dtype {F.dtype}")
    F = np.ascontiguousarray(F, dtype=np.int64)
    if F.shape[0] == 0 and not allow_empty:
        raise ValueError("F is empty: a mesh needs at least one triangle")
    if F.size and (F.min() < 0 or F.max() >= V.shape[0]):
        raise ValueError(f"F indexes vertices {int(F.min())}..{int(F.max())} but V has {V.shape[0]} rows")
    return V, F


def check_csr(rowptr, idx, n: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """``(rowptr int32 (n + 1,), idx int32 (K,))`` of an ``n``-row CSR, or a ``ValueError`` naming ``what``."""
    rowptr = np.ascontiguousarray(rowptr, dtype=np.int64)
    idx = np.ascontiguousarray(idx, dtype=np.int64)
    if rowptr.shape != (n + 1,) or rowptr[0] != 0 or np.any(np.diff(rowptr) < 0) or rowptr[-1] != len(idx):
        raise ValueError(f"{what}: rowptr must be a non-decreasing ({n + 1},) array from 0 to {len(idx)}")
    if len(idx) and (idx.min() < 0 or idx.max() >= n):
        raise ValueError(f"{what}: column indices out of range [0, {n})")
    if len(idx) >= 2**31:
        raise ValueError(f"{what}: too many entries for int32 indices ({len(idx)})")
    return rowptr.astype(np.int32), idx.astype(np.int32)
