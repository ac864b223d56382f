"""Row 13 of the paper's tables: Lian, Godil & Xiao's feature-preserved canonical form (2013).

Lian, Godil, Xiao, "Feature-preserved 3D canonical form" (IJCV 2013): an
MDS canonical form fixes where every part of the shape should go, but it
smooths and distorts the details; the parts themselves are near-rigid, so
the original parts are moved rigidly onto their places in the MDS form and
joined.  Here:

1. the guide: the ``classic_mds`` canonical form (all-pairs geodesics +
   classical scaling), computed on a quadric simplification to about
   ``guide_vertices`` vertices and carried back to every vertex (the paper's
   protocol of MDS on about 2,000 vertices; ``guide_vertices=None`` uses the
   full mesh), scaled to the mesh's edge lengths and aligned rigidly onto
   the mesh (the mirror image is tried as well, see :func:`canonforms.canon.methods.constrained_mds.aligned_embedding`);
2. the mesh segmented into near-rigid parts by random walks on its face
   dual graph (:func:`canonforms.canon.segmentation.random_walk_segmentation`,
   Lai et al. 2008; farthest-point seeds, tiny parts merged); each vertex
   belongs to the part holding most of its faces;
3. each part moved by the rigid motion (Kabsch,
   :func:`canonforms.canon.procrustes.procrustes`, no reflection) that best
   carries its original vertices onto their guide positions;
4. the parts joined smoothly by as-rigid-as-possible deformation
   (:class:`canonforms.canon.arap.ARAP`) of the original mesh, started from
   the moved parts: every vertex at least ``seam_width * sqrt(area)`` away
   from a part boundary (along the edges) is a soft handle whose target is its rigidly moved
   position; the seam bands are free and ARAP closes them.

A disconnected mesh is processed one connected component at a time
(:func:`canonforms.canon.methods.components.per_component`).

How it departs from the paper: the segmentation and the joining step are
this library's own choices (Lai's random walks on the original mesh, the
segmentation methods.md names for this row, and ARAP with soft rigid
targets), not a transcription of the paper's procedure; the segmentation
parameters are *unverified* (``n_seeds``, ``min_area``; Lai's ``eta`` and
``sigma`` as published), and so are ``seam_width`` and ``handle_weight``.
"""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh, sorted_unique
from ..registry import register

__all__ = ["lian"]


def _seam_distance(V: np.ndarray, F: np.ndarray, vertex_part: np.ndarray, limit: float) -> np.ndarray:
    """``(n,)`` distance along the edges from each vertex to the nearest part boundary, capped at ``limit``.

    A vertex is on a boundary (distance 0) when one of its edges joins two
    part labels; the distance is the shortest path through mesh edges
    (Euclidean edge lengths, Dijkstra from all boundary vertices at once),
    so a band of width ``limit`` has the same extent on the surface at any
    resolution.  Vertices farther than ``limit`` (or in a part without a
    boundary) get ``inf``.
    """
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    from ..quality import unique_edges

    n = len(V)
    E = unique_edges(F)
    on = vertex_part[E[:, 0]] != vertex_part[E[:, 1]]
    src = sorted_unique(E[on])
    if src.size == 0:
        return np.full(n, np.inf)
    w = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)
    w = np.maximum(w, 1e-12 * max(float(w.max()), 1e-300))  # zero-length edges still connect
    A = sp.csr_matrix((np.r_[w, w], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n))
    return dijkstra(A, directed=False, indices=src, min_only=True, limit=float(limit))


@register("lian", label="Lian et al.",
          approximation="random-walk parts of the original mesh joined by ARAP with soft rigid targets")
def lian(mesh: Mesh, *, device=None, guide_vertices=2000, n_seeds: int = 24, min_area: float = 0.01,
         seam_width: float = 0.05, handle_weight: float = 1.0, max_iter: int = 20, geodesic_method: str = "fmm",
         seed: int = 0):
    """Near-rigid parts of the original mesh moved rigidly onto an MDS guide and joined by ARAP.

    Parameters
    ----------
    mesh : Mesh
        Outward-oriented faces (the segmentation's concave creases depend on it).
    device : None or str
        Where the geodesics (guide and segmentation seeds) run.
    guide_vertices : int or None
        Vertex count of the simplification the MDS guide is computed on
        (default 2,000, the paper's protocol); None: the full mesh.
    n_seeds : int
        Random-walk seeds, i.e. at most this many parts (default 24: more
        parts follow the guide better, each seam costs detail; see
        ``docs/perf_constrained_lian.md`` for the trade-off on the built-in data set).
    min_area : float
        Parts below this fraction of the area merge into a neighbour (0.01).
    seam_width : float
        Half-width of the free band around each part boundary, as a fraction
        of ``sqrt(surface area)`` of the connected component (default 0.05:
        about two edge rings at 2,000 vertices); measured along the edges, so
        the band keeps its extent on the surface at any resolution.
    handle_weight : float
        Soft-handle weight of the part vertices, relative to the mean
        diagonal of the cotangent Laplacian (default 1).
    max_iter : int
        ARAP iterations (default 20).
    geodesic_method : {"fmm", "heat", "graph"}
    seed : int
        Seeds the farthest-point seeds.

    Returns
    -------
    (n, 3) float64
    """
    from ..arap import ARAP
    from ..procrustes import procrustes
    from ..registry import canonical_form
    from ..segmentation import random_walk_segmentation
    from .components import per_component
    from .constrained_mds import _check_positive_int, aligned_embedding

    if guide_vertices is not None:
        _check_positive_int("guide_vertices", guide_vertices, 4)
    _check_positive_int("n_seeds", n_seeds)
    if not (np.isfinite(seam_width) and seam_width >= 0):
        raise ValueError(f"seam_width must be finite and >= 0, got {seam_width!r}")
    _check_positive_int("max_iter", max_iter)
    if not (np.isfinite(handle_weight) and handle_weight > 0):
        raise ValueError(f"handle_weight must be positive and finite, got {handle_weight!r}")
    if mesh.n_vertices < 4:
        raise ValueError(f"lian needs at least 4 vertices, got {mesh.n_vertices}")

    def form(V, F):
        n = len(V)
        simplify_to = None if guide_vertices is None or guide_vertices >= n else int(guide_vertices)
        guide = canonical_form(Mesh(V, F, mesh.name), "classic_mds", device=device,
                               geodesic_method=geodesic_method, simplify_to=simplify_to).vertices
        G = aligned_embedding(V, F, guide)
        seg = random_walk_segmentation(V, F, n_seeds=int(n_seeds), min_area=min_area, seed=seed,
                                       geodesic_method=geodesic_method, device=device)
        part = seg.vertex_labels(F, n)  # (n,), -1 for a vertex in no face
        moved = G.copy()  # vertices of no part (unreferenced) follow the guide
        fitted = np.zeros(n, dtype=bool)
        for p in range(seg.n_segments):
            vp = np.flatnonzero(part == p)
            # a rigid fit needs three points off a line; smaller parts are left to ARAP
            if vp.size < 4:
                continue
            moved[vp] = procrustes(G[vp], V[vp]).apply(V[vp])
            fitted[vp] = True
        area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()
        width = float(seam_width) * float(np.sqrt(area))
        dist = _seam_distance(V, F, part, width)
        handles = np.flatnonzero(fitted & (dist >= width))
        if handles.size < 3:
            # one part only, or seams everywhere: the guide-aligned mesh as one rigid piece
            handles = np.flatnonzero(fitted) if np.count_nonzero(fitted) >= 3 else np.arange(n)
        solver = ARAP(V, F, handles, soft_weight=handle_weight)
        return solver.deform(moved[handles], init=moved, n_steps=1, max_iter=int(max_iter)).vertices

    return per_component(mesh, form)
