"""Gaussian curvature by angle defect, the conformal factor and 2-ring local maxima.

These are the per-vertex scalars the Euclidean canonical forms (Pickup et al.
2015) use to pick their feature points (:mod:`canonforms.canon.methods.euclidean`).

Angle defect
------------
:func:`angle_defect` is the *integrated* discrete Gaussian curvature of the
area around each vertex: ``K_i = 2 pi - sum of the corner angles at i`` for an
interior vertex and ``K_i = pi - sum of the corner angles at i`` for a vertex on
the boundary (the geodesic-curvature term of Gauss-Bonnet is left out, so a
flat disc has ``K = 0`` everywhere, interior and rim alike).  With that
convention a closed mesh satisfies the discrete Gauss-Bonnet theorem
``sum_i K_i = 2 pi chi`` exactly (4 pi for genus 0); a mesh with boundary sums
to ``2 pi chi`` minus the boundary's total turning.  A vertex is on the boundary
when one of its edges belongs to exactly one face.  A vertex in no face gets
``K = 0``.

Conformal factor (Ben-Chen & Gotsman 2008)
------------------------------------------
The factor ``phi`` is the log-scale of the conformal map to the metric of
uniform curvature: the target integrated curvature is
``K_T,i = (sum_c K) A_i / A_c`` (``A_i`` the lumped vertex area, ``A_c`` and
``sum_c K`` the area and total curvature of the connected component ``c`` of
``i``) and ``phi`` solves the Poisson equation ``Delta phi = K_T - K``.
Ben-Chen & Gotsman write it ``L phi = K_T - K`` with the negative semi-definite
cotangent operator; with this library's **positive** semi-definite stiffness
``L`` (:func:`canonforms.canon.operators.cotan_laplacian`) the same equation
reads ``L phi = K - K_T``.  ``phi`` is then largest on protrusions (limb and
finger tips, where the curvature is concentrated) and constant on a round
sphere.  The right-hand side sums to zero on every component, so the singular
system is consistent: one vertex a component is pinned (``phi = 0``), the rest
is solved -- on the host by a sparse LU (``scipy.sparse.linalg.splu``, exact to
rounding), or on a Warp device by Jacobi-preconditioned conjugate gradient
(:func:`canonforms.kernels.sparse_solve.spd_cg`, relative residual ``1e-10``;
the default on CUDA, so a full-resolution form needs no host factorisation) --
and ``phi`` is shifted to zero area-weighted mean on each component.  :func:`normalise_factor` maps
``phi`` affinely onto ``[0, 1]`` (min-max over the whole mesh), the
"normalised conformal factor" of Pickup et al.

Local maxima
------------
:func:`local_maxima` marks vertices whose value is strictly the largest over
their 2-ring (the vertices reachable by at most two edges).  Exact ties are
broken by the vertex index (the lower index wins), so a plateau yields one
maximum, not none.
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.sparse as sp

from .mesh import as_mesh_arrays, unique_edges
from .operators import cotan_laplacian, symmetric_factor, vertex_areas
from .validate import vertex_components

__all__ = [
    "boundary_vertices",
    "angle_defect",
    "conformal_factor",
    "normalise_factor",
    "ring_adjacency",
    "local_maxima",
]


def _faces_of(V, F):
    V, F = as_mesh_arrays(V, F)
    if len(F) == 0:
        raise ValueError("mesh has no faces")
    return V, F


def boundary_vertices(F: np.ndarray, n: int) -> np.ndarray:
    """``(n,)`` bool: vertices on an edge that belongs to exactly one face."""
    F = np.asarray(F)
    F = np.asarray(F, dtype=np.int64)
    a = np.concatenate([F[:, 0], F[:, 1], F[:, 2]])
    b = np.concatenate([F[:, 1], F[:, 2], F[:, 0]])
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key, count = np.unique((lo * n + hi)[lo != hi], return_counts=True)
    once = key[count == 1]
    on = np.zeros(n, dtype=bool)
    on[once // n] = True
    on[once % n] = True
    return on


def _corner_angles(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``(m, 3)`` interior angle at each corner (atan2 form: accurate for slivers, 0 for a degenerate corner)."""
    A = np.empty((len(F), 3))
    for k in range(3):
        a = V[F[:, (k + 1) % 3]] - V[F[:, k]]
        b = V[F[:, (k + 2) % 3]] - V[F[:, k]]
        A[:, k] = np.arctan2(np.linalg.norm(np.cross(a, b), axis=1), np.einsum("ij,ij->i", a, b))
    return A


def angle_defect(V, F) -> np.ndarray:
    """Integrated Gaussian curvature ``K (n,)`` by angle defect (module docstring: boundary convention).

    Parameters
    ----------
    V : (n, 3) array_like
    F : (m, 3) array_like of int

    Returns
    -------
    K : (n,) float64
        ``2 pi - sum of angles`` (interior), ``pi - sum of angles`` (boundary), 0 (in no face).
    """
    V, F = _faces_of(V, F)
    n = len(V)
    ang = np.bincount(F.ravel(), weights=_corner_angles(V, F).ravel(), minlength=n)
    used = np.bincount(F.ravel(), minlength=n) > 0
    full = np.where(boundary_vertices(F, n), np.pi, 2.0 * np.pi)
    return np.where(used, full - ang, 0.0)


def conformal_factor(V, F, *, K=None, solver: str = "auto", device=None, rtol: float = 1e-10) -> np.ndarray:
    """The conformal factor ``phi (n,)`` of Ben-Chen & Gotsman (2008); see the module docstring.

    Parameters
    ----------
    V : (n, 3) array_like
    F : (m, 3) array_like of int
    K : (n,) array_like, optional
        The angle defect of ``(V, F)`` if already computed (:func:`angle_defect`).
    solver : {"auto", "factor", "cg"}
        ``"factor"``: host sparse LU.  ``"cg"``: Jacobi-preconditioned CG on
        the Warp device ``device`` to relative residual ``rtol``; where it
        does not get there within ``n`` iterations the host LU is used
        instead, with a warning.  ``"auto"``: ``"cg"`` on CUDA devices,
        ``"factor"`` elsewhere.
    device : None or str
        Where ``"cg"`` runs (and what ``"auto"`` looks at).
    rtol : float
        CG's relative residual ``|L_r phi_r - rhs_r| / |rhs_r|``.

    Returns
    -------
    phi : (n,) float64
        Zero area-weighted mean on every connected component; 0 on vertices
        in no face.  Residual ``|L phi - (K - K_T)|`` at the level of the
        sparse LU's rounding (``"factor"``), or ``rtol`` relative (``"cg"``).

    Raises
    ------
    ValueError
        No faces, NaN/inf coordinates, or a component of zero area (every
        face degenerate): the target curvature ``K_T`` is undefined there;
        an unknown ``solver``, or ``"cg"`` on an OpenCL device.
    """
    if solver not in ("auto", "factor", "cg"):
        raise ValueError(f"solver must be 'auto', 'factor' or 'cg', got {solver!r}")
    V, F = _faces_of(V, F)
    n = len(V)
    if K is None:
        K = angle_defect(V, F)
    else:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (n,) or not np.all(np.isfinite(K)):
            raise ValueError(f"K must be ({n},) finite, got shape {K.shape}")
    area = vertex_areas(V, F)
    n_comp, lab = vertex_components(F, n)  # -1: a vertex in no face (phi = 0, not solved for)
    used = np.flatnonzero(lab >= 0)
    lab_used = lab[used]
    comp_area = np.bincount(lab_used, weights=area[used], minlength=n_comp)
    comp_K = np.bincount(lab_used, weights=K[used], minlength=n_comp)
    if np.any(comp_area <= 0):
        raise ValueError("a connected component has zero area (all its faces degenerate): no conformal factor")
    rhs = K.copy()
    rhs[used] -= comp_K[lab_used] * area[used] / comp_area[lab_used]
    L = cotan_laplacian(V, F).tocsr()
    # pin the lowest vertex of every component (labels are numbered in that order)
    pin = lab < 0
    pin[used[np.unique(lab_used, return_index=True)[1]]] = True
    keep = np.flatnonzero(~pin)
    phi = np.zeros(n)
    if len(keep):
        phi[keep] = _solve_pinned(L[keep][:, keep], rhs[keep], solver, device, rtol)
    # zero area-weighted mean on every component
    mean = np.bincount(lab_used, weights=area[used] * phi[used], minlength=n_comp) / comp_area
    phi[used] -= mean[lab_used]
    if not np.all(np.isfinite(phi)):
        raise ValueError("the conformal-factor solve produced NaN/inf (degenerate Laplacian)")
    return phi


def _solve_pinned(Lr, rhs, solver, device, rtol):
    """``Lr x = rhs`` for the pinned (positive-definite) Laplacian: host LU or device CG (see conformal_factor)."""
    if solver != "factor":
        from ..kernels.device import resolve_device

        dev = resolve_device(device)
        if solver == "cg" or dev.is_cuda:
            from ..kernels.sparse_solve import spd_cg

            res = spd_cg(Lr, rhs, device=dev.name, rtol=rtol)
            if res.converged:
                return res.x
            warnings.warn(f"conformal factor: CG stopped at relative residual {res.residual:.1e} after "
                          f"{res.iterations} iterations (rtol {rtol:.0e}); solved by the host LU instead",
                          RuntimeWarning, stacklevel=3)
    return symmetric_factor(Lr).solve(rhs)


def normalise_factor(phi) -> np.ndarray:
    """``phi`` mapped affinely onto ``[0, 1]`` (min to 0, max to 1); all zeros when ``phi`` is constant."""
    phi = np.asarray(phi, dtype=np.float64)
    if phi.ndim != 1 or len(phi) == 0:
        raise ValueError(f"phi must be a non-empty 1-D array, got shape {phi.shape}")
    if not np.all(np.isfinite(phi)):
        raise ValueError("phi contains NaN/inf")
    lo, hi = float(phi.min()), float(phi.max())
    span = hi - lo
    if span <= 1e-12 * max(abs(lo), abs(hi), 1.0):
        return np.zeros_like(phi)
    return (phi - lo) / span


def ring_adjacency(F, n: int, rings: int = 2) -> sp.csr_matrix:
    """Boolean ``(n, n)`` CSR: ``j`` within ``rings`` edges of ``i`` (``i`` itself excluded)."""
    if rings < 1:
        raise ValueError(f"rings must be >= 1, got {rings}")
    E = unique_edges(F)
    A1 = sp.coo_matrix((np.ones(2 * len(E), dtype=np.int32), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])),
                       shape=(n, n)).tocsr()
    R = A1 + sp.identity(n, dtype=np.int32, format="csr")
    for _ in range(rings - 1):
        R = R @ (A1 + sp.identity(n, dtype=np.int32, format="csr"))
    R = R.tocsr()
    R.setdiag(0)
    R.eliminate_zeros()
    R.data[:] = 1
    return R.astype(bool)


def local_maxima(values, F, *, rings: int = 2) -> np.ndarray:
    """Indices of the vertices whose value beats every vertex within ``rings`` edges.

    Parameters
    ----------
    values : (n,) array_like
    F : (m, 3) array_like of int
    rings : int
        Neighbourhood radius in edges (2: the 2-ring, Pickup et al.).

    Returns
    -------
    idx : (k,) int64, sorted by decreasing value (ties: lower index first)

    Notes
    -----
    Ties are broken by the vertex index (lower index counts as larger), so
    exactly one vertex of a constant plateau is a maximum.  A vertex with no
    neighbour (in no face) is not reported.
    """
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1:
        raise ValueError(f"values must be 1-D, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError("values contain NaN/inf")
    n = len(v)
    if rings < 1:
        raise ValueError(f"rings must be >= 1, got {rings}")
    # rank: larger value -> larger rank; equal values -> the lower index ranks higher (ranks are distinct)
    order = np.lexsort((-np.arange(n), v))
    rank = np.empty(n, dtype=np.int64)
    rank[order] = np.arange(n)
    # the closed r-ring maximum of the ranks by r max-passes over the closed 1-ring (no r-ring matrix):
    # i is a strict maximum of its r-ring iff its rank is the closed r-ring maximum
    A1 = ring_adjacency(F, n, 1)
    has = np.diff(A1.indptr) > 0
    starts = A1.indptr[:-1][has]
    best = rank.copy()
    for _ in range(rings):
        nb = best.copy()
        nb[has] = np.maximum(best[has], np.maximum.reduceat(best[A1.indices], starts))
        best = nb
    idx = np.flatnonzero(has & (rank == best))
    return idx[np.argsort(-rank[idx], kind="stable")]
