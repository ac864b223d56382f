"""Discrete differential operators on triangle meshes (host side, float64, scipy.sparse).

Conventions (said once, used everywhere)
----------------------------------------
* ``cotan_laplacian(V, F)`` returns the **positive semi-definite** stiffness
  matrix ``L`` with ``L_ij = -1/2 (cot a_ij + cot b_ij)`` for an edge ``ij``
  and ``L_ii = -sum_j L_ij``: rows sum to zero, ``x^T L x >= 0``.  (libigl's
  ``cotmatrix`` is ``-L``.)
* ``mass_matrix(V, F)`` is the lumped (barycentric) mass: a third of the area
  of every incident face on the diagonal.
* Degenerate triangles get cotangents clamped to ``TOL.max_cot`` so that the
  matrix stays finite; a zero-area face contributes nothing to the mass.
* Symmetric systems built from these operators are factored by
  :func:`symmetric_factor` (SuperLU in symmetric mode), once per matrix.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .mesh import unique_edges
from .tolerances import TOL, Tolerances

__all__ = [
    "face_areas",
    "face_normals",
    "vertex_areas",
    "cotangents",
    "cotan_laplacian",
    "mass_matrix",
    "edge_adjacency",
    "face_gradient_operator",
    "symmetric_factor",
]


def face_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``(m,)`` triangle areas."""
    c = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    return 0.5 * np.linalg.norm(c, axis=1)


def face_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``(m, 3)`` unit normals; zero for degenerate faces (never NaN)."""
    c = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    nrm = np.linalg.norm(c, axis=1, keepdims=True)
    return np.divide(c, nrm, out=np.zeros_like(c), where=nrm > 0)


def vertex_areas(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``(n,)`` barycentric vertex areas (the lumped mass diagonal)."""
    A = face_areas(V, F) / 3.0
    return np.bincount(F.ravel(), weights=np.repeat(A, 3), minlength=len(V))


def cotangents(V: np.ndarray, F: np.ndarray, tol: Tolerances = TOL) -> np.ndarray:
    """``(m, 3)`` cotangent of the angle at each corner, clamped to ``+-tol.max_cot``."""
    C = np.empty((len(F), 3))
    for k in range(3):
        a = V[F[:, (k + 1) % 3]] - V[F[:, k]]
        b = V[F[:, (k + 2) % 3]] - V[F[:, k]]
        cos = np.einsum("ij,ij->i", a, b)
        sin = np.linalg.norm(np.cross(a, b), axis=1)
        # clamp: a zero-area corner would give cot = inf (or 0/0)
        sin = np.maximum(sin, np.abs(cos) / tol.max_cot + 1e-300)
        C[:, k] = np.clip(cos / sin, -tol.max_cot, tol.max_cot)
    return C


def cotan_laplacian(V: np.ndarray, F: np.ndarray, tol: Tolerances = TOL) -> sp.csr_matrix:
    """PSD cotangent Laplacian ``L (n, n)`` (see the module Notes for the sign)."""
    n = len(V)
    C = cotangents(V, F, tol)
    rows, cols, vals = [], [], []
    for k in range(3):
        i, j = F[:, (k + 1) % 3], F[:, (k + 2) % 3]  # edge opposite corner k
        w = -0.5 * C[:, k]
        rows += [i, j]
        cols += [j, i]
        vals += [w, w]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    W = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    W.setdiag(0)  # a face with a repeated index would write to the diagonal
    W.eliminate_zeros()
    d = -np.asarray(W.sum(axis=1)).ravel()
    return (W + sp.diags(d)).tocsr()


def mass_matrix(V: np.ndarray, F: np.ndarray) -> sp.dia_matrix:
    """Lumped mass ``M (n, n)``, diagonal, barycentric."""
    return sp.diags(vertex_areas(V, F))


def edge_adjacency(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """Symmetric ``(n, n)`` matrix of Euclidean edge lengths (the edge graph)."""
    E = unique_edges(F)
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    w = np.maximum(w, TOL.clamp)  # csgraph treats an explicit 0 as "no edge"
    n = len(V)
    A = sp.csr_matrix((np.r_[w, w], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n))
    return A


def face_gradient_operator(V: np.ndarray, F: np.ndarray) -> sp.csr_matrix:
    """``G (3m, n)``: per-face gradient of a piecewise-linear function.

    Rows ``3f + c`` hold the c-th coordinate of the gradient on face f.
    Degenerate faces get a zero gradient.
    """
    m, n = len(F), len(V)
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # 2A * normal
    dbl = np.einsum("ij,ij->i", N, N)  # (2A)^2
    inv = np.divide(1.0, dbl, out=np.zeros(m), where=dbl > 0)
    rows, cols, vals = [], [], []
    for k in range(3):
        e = V[F[:, (k + 2) % 3]] - V[F[:, (k + 1) % 3]]  # edge opposite corner k
        g = np.cross(N, e) * inv[:, None]  # grad of hat function k
        for c in range(3):
            rows.append(3 * np.arange(m) + c)
            cols.append(F[:, k])
            vals.append(g[:, c])
    return sp.csr_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * m, n)
    )


def symmetric_factor(A: sp.spmatrix, *, ordering: str = "COLAMD", pivot_threshold: float = 0.0):
    """Sparse LU of a symmetric matrix by SuperLU in symmetric mode.

    Symmetric mode takes the pivots from the diagonal (a row interchange only
    where a diagonal entry is below ``pivot_threshold`` times the largest
    entry of its column).  A positive-definite matrix needs no interchange
    (``pivot_threshold=0``); a symmetric matrix with a few negative
    eigenvalues (a shifted Laplacian ``S - mu I``) is factored with a small
    threshold such as ``0.1``, which keeps the diagonal pivots wherever they
    are not tiny.  On mesh Laplacians symmetric mode factors several times
    faster than SuperLU's default partial pivoting with the same ordering
    and fill (docs/performance.md).

    Parameters
    ----------
    A : (n, n) scipy.sparse matrix, symmetric
    ordering : {"COLAMD", "MMD_AT_PLUS_A"}
        Fill-reducing column ordering.  Minimum degree on ``A^T + A`` gives
        less fill on irregular meshes of up to tens of thousands of vertices;
        COLAMD stays fast on large regular ones (docs/perf_euclidean.md).
    pivot_threshold : float in [0, 1]

    Returns
    -------
    scipy.sparse.linalg.SuperLU
        ``.solve(b)`` for ``b`` of shape ``(n,)`` or ``(n, k)``.

    Raises
    ------
    RuntimeError
        SuperLU's "Factor is exactly singular"; callers say which system it was.
    """
    if ordering not in ("COLAMD", "MMD_AT_PLUS_A"):
        raise ValueError(f"ordering must be 'COLAMD' or 'MMD_AT_PLUS_A', got {ordering!r}")
    if not 0.0 <= pivot_threshold <= 1.0:
        raise ValueError(f"pivot_threshold must lie in [0, 1], got {pivot_threshold}")
    return spla.splu(sp.csc_matrix(A), permc_spec=ordering, diag_pivot_thresh=float(pivot_threshold),
                     options={"SymmetricMode": True})
