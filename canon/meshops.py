"""Whole-mesh operations: normalise, simplify, components, clean-up.

Every function takes a :class:`~canonforms.canon.Mesh` and returns a new one.
Operations that change the vertex set store ``metadata["vertex_map"]``: a
read-only ``(n_input,) int64`` array giving, for each vertex of the *input*
mesh of that call, the index of the vertex of the output mesh that stands
for it, or ``-1`` if it has none (dropped).  Maps of successive calls
compose with :func:`compose_vertex_maps`.  Other metadata is carried over,
except a stored ``report`` (from :func:`~canonforms.canon.load_mesh`) and an
earlier ``vertex_map``, which describe the old vertex set.
"""

from __future__ import annotations

import numpy as np

from .mesh import Mesh, sorted_unique
from .validate import vertex_components

__all__ = [
    "normalize",
    "simplify",
    "largest_component",
    "connected_components",
    "remove_unreferenced",
    "merge_duplicate_vertices",
    "compose_vertex_maps",
    "icosphere",
]


def _ro(a) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=np.int64)
    a.setflags(write=False)
    return a


def compose_vertex_maps(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """The map of applying ``first`` then ``second`` (``-1`` stays ``-1``).

    Parameters
    ----------
    first : (n0,) int64
        Input-to-output map of the first operation.
    second : (n1,) int64
        Map of the second operation, defined on the first one's output.

    Returns
    -------
    (n0,) int64
    """
    first = np.asarray(first, dtype=np.int64)
    second = np.asarray(second, dtype=np.int64)
    if first.size and first.max() >= second.size:
        raise ValueError(
            f"vertex maps do not chain: first maps to index {int(first.max())},"
            f" second covers {second.size} vertices"
        )
    out = np.full(first.shape, -1, dtype=np.int64)
    ok = first >= 0
    out[ok] = second[first[ok]]
    return _ro(out)


#: metadata that describes the topology of one vertex set: not carried to a new one
_TOPOLOGY_KEYS = ("report", "vertex_map")


def _carried_metadata(mesh: Mesh, **meta) -> dict:
    m = {k: v for k, v in mesh.metadata.items() if k not in _TOPOLOGY_KEYS}
    m.update(meta)
    return m


def _reindex(mesh: Mesh, keep_vertices: np.ndarray, faces: np.ndarray, **meta) -> Mesh:
    """Mesh on the vertices ``keep_vertices`` (sorted original indices) and the given faces."""
    vmap = np.full(mesh.n_vertices, -1, dtype=np.int64)
    vmap[keep_vertices] = np.arange(keep_vertices.size)
    F = vmap[faces]
    m = _carried_metadata(mesh, **meta)
    m["vertex_map"] = _ro(vmap)
    return Mesh(mesh.vertices[keep_vertices], F, mesh.name, m)


def normalize(mesh: Mesh) -> tuple[Mesh, np.ndarray, float]:
    """Centre a mesh on its surface centroid and scale it to unit maximum radius.

    Parameters
    ----------
    mesh : Mesh

    Returns
    -------
    normalized : Mesh
        Vertices ``(V - center) / scale``; same faces;
        ``metadata["normalization"] = {"center": [...], "scale": s}``.
    center : (3,) float64
        The area-weighted surface centroid ``sum_f A_f c_f / sum_f A_f``
        (``c_f`` the face centroids): unlike the vertex mean it does not move
        when a region is meshed more finely.  If the total area is zero (all
        faces degenerate) the mean of the referenced vertices is used.
    scale : float
        The largest distance from ``center`` to a referenced vertex; after
        normalisation the farthest vertex is at distance 1.

    Raises
    ------
    ValueError
        Every referenced vertex coincides with the centre (nothing to scale).
    """
    V, F = mesh.vertices, mesh.faces
    A = mesh.face_areas  # (m,)
    total = float(A.sum())
    used = sorted_unique(F)
    if total > 0.0:
        c = (A[:, None] * V[F].mean(axis=1)).sum(axis=0) / total
    else:
        c = V[used].mean(axis=0)
    r = float(np.linalg.norm(V[used] - c, axis=1).max())
    if not r > 0.0:
        raise ValueError(f"cannot normalise {mesh.name or 'mesh'}: all vertices coincide (the mesh is one point)")
    X = (V - c) / r
    return mesh.with_vertices(X, normalization={"center": c.tolist(), "scale": r}), c, r


def simplify(mesh: Mesh, n_vertices: int, *, aggressiveness: float = 7.0) -> Mesh:
    """Decimate to about ``n_vertices`` vertices with quadric edge collapse.

    Uses fast-simplification (Garland-Heckbert quadrics, the Fast Quadric
    Mesh Simplification code).

    Parameters
    ----------
    mesh : Mesh
    n_vertices : int
        Target vertex count.  fast-simplification targets a *face* count; we
        ask for ``round(n_faces * n_vertices / mesh.n_vertices)`` faces, which
        on closed meshes lands within a few vertices of the target (it is a
        target, not a guarantee).  A target at or above the current count
        returns an unchanged copy with the identity map.
    aggressiveness : float
        fast-simplification's ``agg``: higher is faster and coarser (0..10).

    Returns
    -------
    Mesh
        ``metadata["vertex_map"]``: for each input vertex, the output vertex
        it was collapsed into (following the recorded collapse history, so
        the map follows the surface rather than nearest positions, which
        could jump between touching limbs); ``-1`` for unreferenced input
        vertices.  ``metadata["simplified_from"]`` is the input vertex count.

    Notes
    -----
    The output positions and faces come from replaying the collapse history
    (``fast_simplification.replay_simplification``), so they are consistent
    with the map by construction; they agree with the one-shot result to
    about 1e-6 of the mesh size.
    """
    import fast_simplification

    n_target = int(n_vertices)
    if n_target < 4:
        raise ValueError(f"simplify needs a target of at least 4 vertices, got {n_vertices}")
    if n_target >= mesh.n_vertices:
        ident = np.arange(mesh.n_vertices)
        return Mesh(
            mesh.vertices,
            mesh.faces,
            mesh.name,
            _carried_metadata(mesh, vertex_map=_ro(ident), simplified_from=mesh.n_vertices),
        )
    # fast-simplification's bindings refuse read-only arrays: pass copies
    V, F = mesh.vertices.copy(), mesh.faces.copy()
    target_faces = max(1, int(round(mesh.n_faces * n_target / mesh.n_vertices)))
    _, _, collapses = fast_simplification.simplify(
        V, F, target_count=target_faces, agg=float(aggressiveness), return_collapses=True
    )
    P, T, vmap = fast_simplification.replay_simplification(V, F, collapses)
    T = np.asarray(T, dtype=np.int64).reshape(-1, 3)
    vmap = np.asarray(vmap, dtype=np.int64)
    meta = _carried_metadata(mesh, vertex_map=_ro(vmap), simplified_from=mesh.n_vertices)
    return Mesh(np.asarray(P, dtype=np.float64), T, mesh.name, meta)


def connected_components(mesh: Mesh) -> tuple[int, np.ndarray]:
    """Connected components of a mesh (vertices sharing a face are connected).

    Returns
    -------
    n_components : int
    labels : (n,) int64
        ``0 .. n_components-1`` in order of each component's lowest vertex
        index; ``-1`` for unreferenced vertices.
    """
    return vertex_components(mesh.faces, mesh.n_vertices)


def largest_component(mesh: Mesh) -> Mesh:
    """The connected component with the most vertices (ties: lowest label).

    Returns
    -------
    Mesh
        Its vertices in their original order, its faces; ``metadata["vertex_map"]``
        maps each input vertex to its output index or ``-1``.  A connected
        mesh without unreferenced vertices comes back with the identity map.
    """
    n_comp, labels = connected_components(mesh)
    sizes = np.bincount(labels[labels >= 0], minlength=n_comp)
    best = int(np.argmax(sizes))
    keep_v = np.flatnonzero(labels == best)
    keep_f = labels[mesh.faces[:, 0]] == best
    return _reindex(mesh, keep_v, mesh.faces[keep_f], n_components_input=int(n_comp))


def remove_unreferenced(mesh: Mesh) -> Mesh:
    """Drop vertices no face uses (``metadata["vertex_map"]`` records the renumbering)."""
    used = np.zeros(mesh.n_vertices, dtype=bool)
    used[mesh.faces.ravel()] = True
    return _reindex(mesh, np.flatnonzero(used), mesh.faces)


def merge_duplicate_vertices(mesh: Mesh, tol: float = 0.0) -> Mesh:
    """Weld vertices closer than ``tol`` (exactly equal ones when ``tol == 0``).

    Parameters
    ----------
    mesh : Mesh
    tol : float
        Euclidean distance.  With ``tol > 0`` welding is transitive: a chain
        of vertices each within ``tol`` of the next becomes one vertex.

    Returns
    -------
    Mesh
        One vertex per group, at the position of the group's lowest-index
        member, numbered in order of first appearance; faces re-indexed.
        Faces that become degenerate are kept (see :func:`validate_mesh`).
        ``metadata["vertex_map"]``: input vertex -> welded vertex.
    """
    tol = float(tol)
    if not tol >= 0.0:
        raise ValueError(f"tol must be >= 0, got {tol}")
    V = mesh.vertices
    n = mesh.n_vertices
    if tol == 0.0:
        # +0.0 and -0.0 compare equal but differ in bytes: add 0.0 to fold them
        _, first, inv = np.unique(V + 0.0, axis=0, return_index=True, return_inverse=True)
        root = first[inv.ravel()]
    else:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components as cc
        from scipy.spatial import cKDTree

        pairs = cKDTree(V).query_pairs(tol, output_type="ndarray")
        G = coo_matrix((np.ones(len(pairs), dtype=np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        _, lab = cc(G, directed=False)
        first = np.full(lab.max() + 1, n, dtype=np.int64)
        np.minimum.at(first, lab, np.arange(n))
        root = first[lab]
    reps = sorted_unique(root)  # sorted lowest-index members = order of first appearance
    new_index = np.full(n, -1, dtype=np.int64)
    new_index[reps] = np.arange(reps.size)
    vmap = new_index[root]
    meta = _carried_metadata(mesh, vertex_map=_ro(vmap))
    return Mesh(V[reps], vmap[mesh.faces], mesh.name, meta)


def icosphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere: ``V (10*4**s+2, 3) float64``, ``F (20*4**s, 3) int64`` (outward CCW).

    Numpy only (no trimesh), so tests and benchmarks run on machines without it;
    each level's edge midpoints are projected onto the sphere.
    """
    t = (1.0 + 5 ** 0.5) / 2.0
    V = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t],
                  [0, -1, -t], [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]],
                 dtype=np.float64)
    F = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9],
                  [5, 11, 4], [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2],
                  [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10],
                  [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    V /= np.linalg.norm(V, axis=1, keepdims=True)
    for _ in range(subdivisions):
        E = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(E, axis=0, return_inverse=True)
        mid = V[uniq].mean(axis=1)
        mid /= np.linalg.norm(mid, axis=1, keepdims=True)
        m = F.shape[0]
        e01, e12, e20 = (inv.reshape(-1)[i * m:(i + 1) * m] + V.shape[0] for i in range(3))
        V = np.concatenate([V, mid])
        a, b, c = F[:, 0], F[:, 1], F[:, 2]
        F = np.concatenate([np.stack([a, e01, e20], 1), np.stack([b, e12, e01], 1),
                            np.stack([c, e20, e12], 1), np.stack([e01, e12, e20], 1)])
    return V, F
