"""Curve skeletons by mesh contraction (Au, Tai, Chu, Cohen-Or, Lee 2008).

    from canonforms.canon.skeleton import curve_skeleton
    sk = curve_skeleton(mesh)          # sk.nodes (k, 3), sk.edges (e, 2), sk.vertex_to_node (n,)

Pipeline (one module a step):

1. :mod:`.contraction` -- Laplacian contraction of the surface to a
   zero-volume shape (the public MATLAB code's weights and stopping rules).
2. :mod:`.surgery` -- half-edge collapses by shape + sampling cost until no
   triangle is left: a 1-D graph whose nodes own the vertices collapsed
   into them.
3. :mod:`.graph` -- embedding refinement (each node re-centred at the mean
   of the *original* positions of the vertices it owns), junction merging
   by centredness, and joining of pieces by their shortest Euclidean edge.

Approximation: by default the first two steps run on a quadric
simplification of the mesh to ``simplify_to = 2000`` vertices (the paper's
protocol simplified every model to 2,000 vertices for all methods), and
every input vertex inherits the node of the simplified vertex it was
collapsed into (the simplification's collapse history, not a nearest-point
search, so touching limbs do not swap vertices).  The refinement then uses
all input vertices.  ``simplify_to=None`` runs on the full mesh.

Input: a triangle mesh whose vertices are all used by faces of non-zero
total area.  Closed manifold meshes are what Au et al. designed it for; an
open or non-manifold mesh still contracts (boundaries shrink too) and gives
a graph, without guarantees on its shape.  A mesh in several pieces gives a
skeleton in pieces, which are joined by their shortest Euclidean edge (the
MATLAB code's rule) so that graph distances stay finite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mesh import Mesh
from .contraction import ContractionResult, contract_mesh
from .graph import compact, join_pieces, merge_junctions, recentre, skeleton_distances, smooth_chains, straighten
from .surgery import collapse_to_skeleton

__all__ = ["Skeleton", "curve_skeleton", "contract_mesh", "ContractionResult", "collapse_to_skeleton",
           "skeleton_distances", "straighten"]


@dataclass(frozen=True)
class Skeleton:
    """A curve skeleton with its vertex-to-node map.

    Attributes
    ----------
    nodes : (k, 3) float64
        Node positions (after refinement), in the mesh's coordinates.
    edges : (e, 2) int64
        Bones, pairs of node indices ``a < b``, no duplicates; the graph is connected.
    vertex_to_node : (n,) int64
        The node every mesh vertex belongs to.
    contraction : ContractionResult
        How the contraction ended (on the simplified mesh if one was used).
    """

    nodes: np.ndarray
    edges: np.ndarray
    vertex_to_node: np.ndarray
    contraction: ContractionResult

    @property
    def degrees(self) -> np.ndarray:
        """``(k,)`` number of bones at each node."""
        return np.bincount(self.edges.ravel(), minlength=len(self.nodes))

    def distances(self) -> np.ndarray:
        """``(k, k)`` shortest-path lengths along the bones."""
        return skeleton_distances(self.nodes, self.edges)


def curve_skeleton(mesh: Mesh, *, simplify_to: int | None = 2000, w_shape: float = 1.0, w_sample: float = 1.0,
                   junction_ratio: float = 0.9, smooth_iterations: int = 10, max_iter: int = 20,
                   area_ratio: float = 0.01) -> Skeleton:
    """Curve skeleton of ``mesh`` (see the package docstring).

    Parameters
    ----------
    mesh : Mesh
    simplify_to : int or None
        Contract and collapse a simplification to about this many vertices
        (>= 4); None: the full mesh.
    w_shape, w_sample : float
        Surgery cost weights (:func:`collapse_to_skeleton`).
    junction_ratio : float
        Junction merging threshold (:func:`canonforms.canon.skeleton.graph.merge_junctions`).
    smooth_iterations : int
        Laplacian smoothing passes over the chain nodes after refinement
        (:func:`canonforms.canon.skeleton.graph.smooth_chains`; 0: none).
    max_iter, area_ratio : int, float
        Contraction stopping rules (:func:`contract_mesh`).

    Returns
    -------
    Skeleton

    Raises
    ------
    ValueError
        A mesh without faces, with a vertex in no face, or of zero area
        (from :func:`contract_mesh`); bad parameters.
    """
    if not isinstance(mesh, Mesh):
        raise TypeError(f"curve_skeleton needs a canonforms Mesh, got {type(mesh).__name__}")
    if mesh.n_faces == 0:
        raise ValueError("curve_skeleton: the mesh has no faces")
    if simplify_to is not None and (not isinstance(simplify_to, (int, np.integer)) or simplify_to < 4):
        raise ValueError(f"simplify_to must be None or an integer >= 4, got {simplify_to!r}")
    if not (0.0 < junction_ratio <= 1.0):
        raise ValueError(f"junction_ratio must be in (0, 1], got {junction_ratio}")
    V = mesh.vertices
    used = np.bincount(mesh.faces.ravel(), minlength=mesh.n_vertices) > 0
    if not used.all():
        raise ValueError(f"curve_skeleton: {int((~used).sum())} vertex(es) belong to no face")
    work, fine_to_work = mesh, None
    if simplify_to is not None and simplify_to < mesh.n_vertices:
        from ..meshops import simplify

        work = simplify(mesh, int(simplify_to))
        fine_to_work = np.asarray(work.metadata["vertex_map"], dtype=np.int64)
        if np.any(fine_to_work < 0):
            raise ValueError("curve_skeleton: the simplification lost a vertex (unreferenced input vertex)")
        # a simplified vertex may end up in no face; contraction needs every vertex in a face
        wused = np.bincount(work.faces.ravel(), minlength=work.n_vertices) > 0
        if not wused.all():
            keep = np.flatnonzero(wused)
            remap = np.full(work.n_vertices, -1, dtype=np.int64)
            remap[keep] = np.arange(len(keep))
            from scipy.spatial import cKDTree

            lost = np.flatnonzero(~wused)
            _, near = cKDTree(work.vertices[keep]).query(work.vertices[lost])
            remap[lost] = near
            fine_to_work = remap[fine_to_work]
            work = Mesh(work.vertices[keep], remap[work.faces])
    con = contract_mesh(work.vertices, work.faces, max_iter=max_iter, area_ratio=area_ratio)
    node_ids, edges, work_to_node = collapse_to_skeleton(con.vertices, work.faces, w_shape=w_shape,
                                                         w_sample=w_sample)
    v2n = work_to_node if fine_to_work is None else work_to_node[fine_to_work]
    k = len(node_ids)
    nodes, edges, v2n = compact(np.zeros((k, 3)), edges, v2n)
    nodes = recentre(V, v2n, len(nodes))
    nodes, edges, v2n = merge_junctions(V, nodes, edges, v2n, ratio=junction_ratio)
    nodes = recentre(V, v2n, len(nodes))
    edges = join_pieces(nodes, edges)
    nodes = smooth_chains(nodes, edges, iterations=smooth_iterations)
    return Skeleton(nodes, edges, v2n, con)
