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
rounding) on the numpy assembly, or on a Warp device, where the curvature,
areas and pinned Laplacian are assembled
(:class:`canonforms.kernels.cotan_system.CotanSystem`) and solved by
Jacobi-preconditioned conjugate gradient
(:class:`canonforms.kernels.sparse_solve.DeviceSystem`, relative residual
``1e-10``) without leaving the device; the default on CUDA, so a
full-resolution form needs no host factorisation -- and ``phi`` is shifted to
zero area-weighted mean on each component.  :func:`normalise_factor` maps
``phi`` affinely onto ``[0, 1]`` (min-max over the whole mesh), the
"normalised conformal factor" of Pickup et al.

Edge topology
-------------
:func:`edge_topology` finds a mesh's edges once (one sort of the ``3 m``
corner keys): the edge list, the edge opposite each corner, the faces of each
edge (hence the boundary), the 1-ring by vertex and the connected components.
The curvature, the factor, the maxima and the Euclidean rows' pair list all
take it as ``topology=``.

Local maxima
------------
:func:`local_maxima` marks vertices whose value is strictly the largest over
their 2-ring (the vertices reachable by at most two edges).  Exact ties are
broken by the vertex index (the lower index wins), so a plateau yields one
maximum, not none.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order as _breadth_first
from scipy.sparse.csgraph import connected_components as _graph_components

from ..kernels._order import stable_order
from .mesh import as_mesh_arrays, unique_edges
from .operators import symmetric_factor
from .tolerances import TOL

__all__ = [
    "EdgeTopology",
    "edge_topology",
    "boundary_vertices",
    "angle_defect",
    "conformal_factor",
    "normalise_factor",
    "ring_adjacency",
    "local_maxima",
]


#: CG iterations between two residual checks on the device (even: one captured CUDA graph serves every run
#: of them, the parity of the double-buffered sums being the same at each start)
_CG_CHECK = 50


def _faces_of(V, F):
    V, F = as_mesh_arrays(V, F)
    if len(F) == 0:
        raise ValueError("mesh has no faces")
    return V, F


@dataclass(frozen=True, eq=False)
class EdgeTopology:
    """The edges of a triangle mesh, found once and shared by the curvature, factor and maxima steps.

    Attributes
    ----------
    n : int
        Number of vertices.
    faces : (m, 3) int64
        The triangles it was found from.
    edges : (e, 2) int64
        Sorted unique undirected edges ``i < j`` (the rows of
        :func:`canonforms.canon.mesh.unique_edges`, same order).
    corner_edge : (m, 3) int64
        Index into ``edges`` of the edge opposite each corner (``-1``: the
        corner of a face with a repeated index, whose opposite "edge" joins a
        vertex to itself).
    edge_faces : (e,) int64
        How many face corners see each edge (1: a boundary edge).
    edge_corners : (sum edge_faces,) int64
        The corners (``3 f + k``) opposite each edge, grouped by edge in edge
        order, ascending within an edge (edge ``e``'s corners start at
        ``cumsum(edge_faces)[e - 1]``).
    """

    n: int
    faces: np.ndarray
    edges: np.ndarray
    corner_edge: np.ndarray
    edge_faces: np.ndarray
    edge_corners: np.ndarray

    @cached_property
    def vertex_corners(self) -> tuple[np.ndarray, np.ndarray]:
        """The corners at each vertex: ``(offsets (n + 1,), corners)`` (``3 f + k``, grouped by vertex, ascending)."""
        flat = self.faces.ravel()
        offsets = np.zeros(self.n + 1, dtype=np.int64)
        np.cumsum(np.bincount(flat, minlength=self.n), out=offsets[1:])
        return offsets, stable_order(flat, self.n)[0]

    @cached_property
    def boundary(self) -> np.ndarray:
        """``(n,)`` bool: vertices on an edge that belongs to exactly one face."""
        on = np.zeros(self.n, dtype=bool)
        on[self.edges[self.edge_faces == 1].ravel()] = True
        return on

    @cached_property
    def components(self) -> tuple[int, np.ndarray]:
        """:func:`canonforms.canon.validate.vertex_components` of the faces: ``(count, labels)``, ``-1`` for no face.

        Found on the edge graph (the same connectivity: a face joins its
        vertices by its edges), whose CSR :attr:`neighbours` already holds.
        """
        offsets, nbr = self.neighbours
        n = self.n
        # the edge graph is symmetric: a directed search along it reaches a vertex's whole component
        graph = sp.csr_matrix((np.ones(len(nbr), dtype=np.int8), nbr, offsets), shape=(n, n))
        used = np.bincount(self.faces.ravel(), minlength=n) > 0
        if not used.any():
            return 0, np.full(n, -1, dtype=np.int64)
        if used.all() and len(_breadth_first(graph, 0, directed=True, return_predecessors=False)) == n:
            return 1, np.zeros(n, dtype=np.int64)  # the usual case: one search, nothing to renumber
        count, raw = _graph_components(graph, directed=True, connection="strong")
        # renumber the components that hold a used vertex densely, in order of their lowest vertex
        first = np.full(count, n, dtype=np.int64)
        np.minimum.at(first, raw[used], np.flatnonzero(used))
        order = np.argsort(first, kind="stable")
        rank = np.full(count, -1, dtype=np.int64)
        k = int(np.count_nonzero(first < n))
        rank[order[:k]] = np.arange(k)
        return k, np.where(used, rank[raw], -1)

    @cached_property
    def neighbours(self) -> tuple[np.ndarray, np.ndarray]:
        """The 1-ring by vertex: ``(offsets (n + 1,), nbr)`` (``nbr[offsets[i]:offsets[i + 1]]``: the neighbours of ``i``)."""
        return self._adjacency[:2]

    @cached_property
    def neighbour_edges(self) -> np.ndarray:
        """Index into :attr:`edges` of every entry of :attr:`neighbours` ``nbr``."""
        return self._adjacency[2]

    @cached_property
    def _adjacency(self):
        E = self.edges
        e = len(E)
        src, dst = np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]]
        order = stable_order(src, self.n)[0]
        offsets = np.zeros(self.n + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=self.n), out=offsets[1:])
        return offsets, dst[order], order % max(e, 1)


def edge_topology(F, n: int) -> EdgeTopology:
    """:class:`EdgeTopology` of the triangles ``F (m, 3)`` over ``n`` vertices: one sort of the ``3 m`` corner keys."""
    F = np.asarray(F, dtype=np.int64)
    n = int(n)
    m = len(F)
    if F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"F must be (m, 3), got shape {F.shape}")
    if m and (F.min() < 0 or F.max() >= n):
        raise ValueError(f"F indexes outside [0, {n})")
    # the edge opposite corner k joins F[:, k+1] and F[:, k+2]
    a, b = F[:, [1, 2, 0]].ravel(), F[:, [2, 0, 1]].ravel()
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    key = lo * n + hi
    real = np.flatnonzero(lo != hi)
    if len(real) == len(key):
        order, ks = stable_order(key, n * n)
    else:
        o, ks = stable_order(key[real], n * n)
        order = real[o]
    new = np.empty(ks.size, dtype=bool)
    if ks.size:
        new[0] = True
        np.not_equal(ks[1:], ks[:-1], out=new[1:])
    eid = np.cumsum(new) - 1
    corner_edge = np.full(3 * m, -1, dtype=np.int64)
    corner_edge[order] = eid
    uk = ks[new]
    edges = np.stack([uk // n, uk % n], axis=1) if uk.size else np.empty((0, 2), dtype=np.int64)
    return EdgeTopology(n, F, edges, corner_edge.reshape(m, 3), np.bincount(eid, minlength=len(uk)), order)


def boundary_vertices(F: np.ndarray, n: int) -> np.ndarray:
    """``(n,)`` bool: vertices on an edge that belongs to exactly one face."""
    return edge_topology(F, n).boundary


def _corner_geometry(V: np.ndarray, F: np.ndarray):
    """Per corner: interior angle and clamped cotangent ``(m, 3)``; per face: twice the area ``(m,)``.

    One cross product a face (its norm is the sine term of all three
    corners).  Angles in the atan2 form (accurate for slivers, 0 for a
    degenerate corner); cotangents clamped to ``+-TOL.max_cot`` as in
    :func:`canonforms.canon.operators.cotangents`.
    """
    P0, P1, P2 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    e0, e1, e2 = P2 - P1, P0 - P2, P1 - P0  # the edge opposite each corner
    c = np.cross(e2, -e1)
    dbl = np.sqrt(np.einsum("ij,ij->i", c, c))
    cos = np.stack([-np.einsum("ij,ij->i", e2, e1), -np.einsum("ij,ij->i", e0, e2),
                    -np.einsum("ij,ij->i", e1, e0)], axis=1)
    angles = np.arctan2(dbl[:, None], cos)
    sin = np.maximum(dbl[:, None], np.abs(cos) / TOL.max_cot + 1e-300)
    cot = np.clip(cos / sin, -TOL.max_cot, TOL.max_cot)
    return angles, cot, dbl


def _defect(F, n, angles, topo):
    ang = np.bincount(F.ravel(), weights=angles.ravel(), minlength=n)
    used = np.bincount(F.ravel(), minlength=n) > 0
    full = np.where(topo.boundary, np.pi, 2.0 * np.pi)
    return np.where(used, full - ang, 0.0)


def _check_topology(topo, F, n):
    if topo is None:
        return edge_topology(F, n)
    if not isinstance(topo, EdgeTopology) or topo.n != n or topo.corner_edge.shape != F.shape:
        raise ValueError(f"topology must be the EdgeTopology of these faces ({len(F)} faces, {n} vertices)")
    return topo


def angle_defect(V, F, *, topology: EdgeTopology | None = None) -> np.ndarray:
    """Integrated Gaussian curvature ``K (n,)`` by angle defect (module docstring: boundary convention).

    Parameters
    ----------
    V : (n, 3) array_like
    F : (m, 3) array_like of int
    topology : EdgeTopology, optional
        :func:`edge_topology` of ``F``, if already found.

    Returns
    -------
    K : (n,) float64
        ``2 pi - sum of angles`` (interior), ``pi - sum of angles`` (boundary), 0 (in no face).
    """
    V, F = _faces_of(V, F)
    n = len(V)
    topo = _check_topology(topology, F, n)
    return _defect(F, n, _corner_geometry(V, F)[0], topo)


def conformal_factor(V, F, *, K=None, topology: EdgeTopology | None = None, solver: str = "auto", device=None,
                     rtol: float = 1e-10) -> np.ndarray:
    """The conformal factor ``phi (n,)`` of Ben-Chen & Gotsman (2008); see the module docstring.

    Parameters
    ----------
    V : (n, 3) array_like
    F : (m, 3) array_like of int
    K : (n,) array_like, optional
        The angle defect of ``(V, F)`` if already computed (:func:`angle_defect`).
    topology : EdgeTopology, optional
        :func:`edge_topology` of ``F``, if already found.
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

    Notes
    -----
    The Laplacian is assembled here from the edge list (the cotangent
    weights of :func:`canonforms.canon.operators.cotan_laplacian`, same
    clamping) with the pinned rows left out, so one pass over the corners
    gives the curvature, the vertex areas and the system: on the host for
    ``"factor"``, on the Warp device for ``"cg"``
    (:class:`canonforms.kernels.cotan_system.CotanSystem`, which keeps the
    matrix on the device for the solve).
    """
    if solver not in ("auto", "factor", "cg"):
        raise ValueError(f"solver must be 'auto', 'factor' or 'cg', got {solver!r}")
    V, F = _faces_of(V, F)
    n = len(V)
    topo = _check_topology(topology, F, n)
    if K is not None:
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (n,) or not np.all(np.isfinite(K)):
            raise ValueError(f"K must be ({n},) finite, got shape {K.shape}")
    on_device = None
    if solver != "factor":
        from ..kernels.device import resolve_device

        dev = resolve_device(device)
        if solver == "cg" and not dev.is_warp:
            raise ValueError(f"solver='cg' runs on Warp devices (cpu / cuda), got {dev.name}")
        if solver == "cg" or dev.is_cuda:
            on_device = dev.name
    n_comp, lab = topo.components  # -1: a vertex in no face (phi = 0, not solved for)
    used = np.flatnonzero(lab >= 0)
    lab_used = lab[used]
    # pin the lowest vertex of every component (labels are numbered in that order)
    pin = lab < 0
    pin[used[:1] if n_comp == 1 else used[np.unique(lab_used, return_index=True)[1]]] = True
    keep = np.flatnonzero(~pin)
    K_given = K
    phi = None
    if on_device is not None:
        from ..kernels.cotan_system import CotanSystem

        eoff = np.zeros(len(topo.edges) + 1, dtype=np.int64)
        np.cumsum(topo.edge_faces, out=eoff[1:])
        cs = CotanSystem(V, F, edge_offsets=eoff, edge_corners=topo.edge_corners,
                         vertex_offsets=topo.vertex_corners[0], vertex_corners=topo.vertex_corners[1],
                         nbr_offsets=topo.neighbours[0], nbr=topo.neighbours[1], nbr_edges=topo.neighbour_edges,
                         boundary=topo.boundary, pinned=pin, max_cot=TOL.max_cot, device=on_device)
        area = cs.area
        rhs, comp_area = _poisson_rhs(cs.K if K_given is None else K_given, area, n_comp, lab, pin)
        x = _device_solve(cs, rhs, keep, rtol) if len(keep) else np.zeros(0)
        if x is not None:
            phi = np.zeros(n)
            phi[keep] = x
    if phi is None:  # the host LU: asked for, or the device CG fell back
        angles, cot, dbl = _corner_geometry(V, F)
        area = np.bincount(F.ravel(), weights=np.repeat(dbl / 6.0, 3), minlength=n)
        rhs, comp_area = _poisson_rhs(_defect(F, n, angles, topo) if K_given is None else K_given, area, n_comp,
                                      lab, pin)
        phi = np.zeros(n)
        if len(keep):
            phi[keep] = symmetric_factor(_pinned_laplacian(topo, cot, keep)).solve(rhs[keep])
    # zero area-weighted mean on every component
    mean = np.bincount(lab_used, weights=area[used] * phi[used], minlength=n_comp) / comp_area
    phi[used] -= mean[lab_used]
    if not np.all(np.isfinite(phi)):
        raise ValueError("the conformal-factor solve produced NaN/inf (degenerate Laplacian)")
    return phi


def _poisson_rhs(K, area, n_comp, lab, pin):
    """``K - K_T`` (0 on pinned rows) and the component areas; a component of zero area is an error."""
    used = np.flatnonzero(lab >= 0)
    lab_used = lab[used]
    comp_area = np.bincount(lab_used, weights=area[used], minlength=n_comp)
    comp_K = np.bincount(lab_used, weights=K[used], minlength=n_comp)
    if np.any(comp_area <= 0):
        raise ValueError("a connected component has zero area (all its faces degenerate): no conformal factor")
    rhs = K.copy()
    rhs[used] -= comp_K[lab_used] * area[used] / comp_area[lab_used]
    rhs[pin] = 0.0
    return rhs, comp_area


def _device_solve(cs, rhs, keep, rtol):
    """CG on the device-assembled system; ``None`` (with a warning) where it cannot be trusted: host LU then."""
    if np.any(cs.diag[keep] <= 0):
        warnings.warn("conformal factor: the cotangent Laplacian has a non-positive diagonal entry (not positive "
                      "definite); solved by the host LU instead", RuntimeWarning, stacklevel=3)
        return None
    from ..kernels.device import warp

    wp = warp()
    d = cs.system.device
    bnorm = float(np.linalg.norm(rhs))
    if bnorm == 0.0:
        return np.zeros(len(keep))
    X = wp.zeros(len(rhs), dtype=wp.float64, device=d)
    iterations, residual = cs.system.solve(wp.array(rhs, dtype=wp.float64, device=d), X, rtol=rtol,
                                           maxiter=len(rhs), check_every=_CG_CHECK, bnorm=bnorm)
    if np.isfinite(residual) and residual <= 10 * rtol:
        return X.numpy()[keep]
    warnings.warn(f"conformal factor: CG stopped at relative residual {residual:.1e} after "
                  f"{iterations} iterations (rtol {rtol:.0e}); solved by the host LU instead",
                  RuntimeWarning, stacklevel=3)
    return None


def _pinned_laplacian(topo: EdgeTopology, cot: np.ndarray, keep: np.ndarray) -> sp.csr_matrix:
    """The PSD cotangent Laplacian restricted to the rows and columns ``keep`` (CSR, sorted indices)."""
    ce = topo.corner_edge.ravel()
    real = ce >= 0
    w = np.bincount(ce[real], weights=0.5 * cot.ravel()[real], minlength=len(topo.edges))
    E = topo.edges
    d = np.bincount(E.ravel(), weights=np.repeat(w, 2), minlength=topo.n)
    idx = np.full(topo.n, -1, dtype=np.int64)
    idx[keep] = np.arange(len(keep))
    a, b = idx[E[:, 0]], idx[E[:, 1]]
    both = (a >= 0) & (b >= 0) & (w != 0)
    a, b, w = a[both], b[both], w[both]
    k = len(keep)
    diag = np.arange(k)
    return sp.csr_matrix((np.r_[-w, -w, d[keep]], (np.r_[a, b, diag], np.r_[b, a, diag])), shape=(k, k))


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


def local_maxima(values, F, *, rings: int = 2, topology: EdgeTopology | None = None) -> np.ndarray:
    """Indices of the vertices whose value beats every vertex within ``rings`` edges.

    Parameters
    ----------
    values : (n,) array_like
    F : (m, 3) array_like of int
    rings : int
        Neighbourhood radius in edges (2: the 2-ring, Pickup et al.).
    topology : EdgeTopology, optional
        :func:`edge_topology` of ``F``, if already found.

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
    F = np.asarray(F, dtype=np.int64)
    topo = _check_topology(topology, F, n)
    offsets, nbr = topo.neighbours
    has = np.diff(offsets) > 0
    starts = offsets[:-1][has]
    best = rank.copy()
    for _ in range(rings):
        nb = best.copy()
        nb[has] = np.maximum(best[has], np.maximum.reduceat(best[nbr], starts))
        best = nb
    idx = np.flatnonzero(has & (rank == best))
    return idx[np.argsort(-rank[idx], kind="stable")]
