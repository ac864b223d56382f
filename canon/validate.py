"""One validator for triangle meshes: raise on broken arrays, report topology.

:func:`validate_mesh` works on a :class:`~canonforms.canon.Mesh` or on raw
``V (n, 3)``, ``F (m, 3)`` arrays.  It **raises** ``ValueError`` (naming what
it got) for what no algorithm can use: an empty mesh, wrong shapes or dtypes,
NaN/inf coordinates, face indices out of range (those checks are
:func:`~canonforms.canon.mesh.as_vertices` / :func:`~canonforms.canon.mesh.as_faces`).
Everything else is **reported** in a :class:`MeshReport` so that each method
can decide what it tolerates: degenerate and duplicate faces, unreferenced
vertices, non-manifold edges and vertices, boundary loops, connected
components, inconsistently oriented edges.  ``report.require(...)`` turns the
report into a specific exception when a method needs more.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .mesh import Mesh, as_mesh_arrays, sorted_unique
from .tolerances import TOL, Tolerances

__all__ = [
    "MeshError",
    "NonManifoldError",
    "MeshReport",
    "validate_mesh",
    "vertex_components",
]


class MeshError(ValueError):
    """A mesh lacks a property an algorithm needs (connected, watertight, clean, ...)."""


class NonManifoldError(MeshError):
    """An algorithm that needs a manifold mesh got a non-manifold one."""


def _ro(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class MeshReport:
    """Topological facts about a triangle mesh (what :func:`validate_mesh` found).

    Attributes
    ----------
    n_vertices, n_faces : int
    n_edges : int
        Distinct undirected edges (self edges of faces with a repeated index excluded).
    degenerate_faces : (k,) int64
        Faces with a repeated vertex index or an area at most
        ``tol.degenerate_area * mean_edge_length**2``.
    duplicate_faces : (k,) int64
        Faces whose vertex *set* equals that of an earlier face (the first
        occurrence is not listed), whatever their orientation.
    unreferenced_vertices : (k,) int64
        Vertices used by no face.
    nonmanifold_edges : (k, 2) int64
        Edges (sorted pairs) shared by more than two faces.
    nonmanifold_vertices : (k,) int64
        Vertices whose one-ring is not a single disk or half-disk: the faces
        around them split into several edge-connected fans (a "bow-tie"), or
        one of their edges is non-manifold.
    boundary_edges : (k, 2) int64
        Edges used by exactly one face.
    n_boundary_loops : int
        Boundary components of the surface obtained by splitting every
        bow-tie vertex into one vertex per fan: consecutive boundary edges
        of a loop meet in the same fan of faces.  Two triangles sharing one
        vertex have two loops; a sphere with two holes that touch at a
        vertex has one (walking the boundary passes from hole to hole
        there).  Around non-manifold edges chains may merge.
    n_components : int
        Connected components of the referenced vertices, two vertices being
        connected when they share a face.
    component_labels : (n,) int64
        Component of each vertex, ``0 .. n_components-1`` numbered in order
        of each component's lowest vertex index; ``-1`` for unreferenced vertices.
    inconsistent_edges : (k, 2) int64
        Edges with exactly two faces that traverse them in the same
        direction (the faces' orientations disagree).
    euler_characteristic : int
        ``V - E + F`` over referenced vertices.
    """

    n_vertices: int
    n_faces: int
    n_edges: int
    degenerate_faces: np.ndarray
    duplicate_faces: np.ndarray
    unreferenced_vertices: np.ndarray
    nonmanifold_edges: np.ndarray
    nonmanifold_vertices: np.ndarray
    boundary_edges: np.ndarray
    n_boundary_loops: int
    n_components: int
    component_labels: np.ndarray
    inconsistent_edges: np.ndarray
    euler_characteristic: int
    name: str = field(default="")

    # -- counts and predicates ----------------------------------------------
    @property
    def n_nonmanifold_edges(self) -> int:
        return int(len(self.nonmanifold_edges))

    @property
    def n_nonmanifold_vertices(self) -> int:
        return int(len(self.nonmanifold_vertices))

    @property
    def n_boundary_edges(self) -> int:
        return int(len(self.boundary_edges))

    @property
    def n_degenerate_faces(self) -> int:
        return int(len(self.degenerate_faces))

    @property
    def n_duplicate_faces(self) -> int:
        return int(len(self.duplicate_faces))

    @property
    def n_unreferenced_vertices(self) -> int:
        return int(len(self.unreferenced_vertices))

    @property
    def is_edge_manifold(self) -> bool:
        """No edge is shared by more than two faces."""
        return self.n_nonmanifold_edges == 0

    @property
    def is_manifold(self) -> bool:
        """Edge-manifold and every vertex has a disk or half-disk neighbourhood."""
        return self.is_edge_manifold and self.n_nonmanifold_vertices == 0

    @property
    def is_watertight(self) -> bool:
        """Edge-manifold with no boundary edge (every edge has exactly two faces)."""
        return self.is_edge_manifold and self.n_boundary_edges == 0

    @property
    def is_oriented(self) -> bool:
        """Every two-face edge is traversed in opposite directions by its faces."""
        return len(self.inconsistent_edges) == 0

    @property
    def is_connected(self) -> bool:
        return self.n_components == 1

    @property
    def is_clean(self) -> bool:
        """Manifold, with no degenerate faces, duplicate faces or unreferenced vertices."""
        return (
            self.is_manifold
            and self.n_degenerate_faces == 0
            and self.n_duplicate_faces == 0
            and self.n_unreferenced_vertices == 0
        )

    # -- text -----------------------------------------------------------------
    def _problems(self) -> list[str]:
        out = []
        if self.n_degenerate_faces:
            out.append(f"{self.n_degenerate_faces} degenerate face(s)")
        if self.n_duplicate_faces:
            out.append(f"{self.n_duplicate_faces} duplicate face(s)")
        if self.n_unreferenced_vertices:
            out.append(f"{self.n_unreferenced_vertices} unreferenced vertex(es)")
        if self.n_nonmanifold_edges:
            out.append(f"{self.n_nonmanifold_edges} non-manifold edge(s)")
        if self.n_nonmanifold_vertices:
            out.append(f"{self.n_nonmanifold_vertices} non-manifold vertex(es)")
        if len(self.inconsistent_edges):
            out.append(f"{len(self.inconsistent_edges)} inconsistently oriented edge(s)")
        return out

    def summary(self) -> str:
        """One line: sizes, components, boundary, and every problem found."""
        who = f"{self.name}: " if self.name else ""
        parts = [
            f"{self.n_vertices} vertices, {self.n_faces} faces",
            f"{self.n_components} component(s)",
        ]
        if self.n_boundary_edges:
            parts.append(
                f"{self.n_boundary_loops} boundary loop(s) ({self.n_boundary_edges} boundary edges)"
            )
        elif self.is_edge_manifold:
            parts.append("watertight")
        parts.append(f"Euler characteristic {self.euler_characteristic}")
        probs = self._problems()
        parts.append("problems: " + ", ".join(probs) if probs else "clean")
        return who + "; ".join(parts)

    def __str__(self) -> str:
        return self.summary()

    def to_dict(self) -> dict:
        """Counts and flags as plain Python values (JSON-serialisable; the index arrays left out)."""
        keys = ("n_vertices", "n_faces", "n_edges", "n_boundary_loops", "n_components", "euler_characteristic",
                "n_nonmanifold_edges", "n_nonmanifold_vertices", "n_boundary_edges", "n_degenerate_faces",
                "n_duplicate_faces", "n_unreferenced_vertices", "is_edge_manifold", "is_manifold",
                "is_watertight", "is_oriented", "is_connected", "is_clean")
        out = {"name": self.name, "summary": self.summary()}
        for k in keys:
            v = getattr(self, k)
            out[k] = bool(v) if isinstance(v, (bool, np.bool_)) else int(v)
        return out

    # -- enforcement ----------------------------------------------------------
    def require(
        self,
        *,
        edge_manifold: bool = False,
        manifold: bool = False,
        watertight: bool = False,
        connected: bool = False,
        oriented: bool = False,
        no_degenerate: bool = False,
        no_duplicates: bool = False,
        no_unreferenced: bool = False,
        what: str = "",
    ) -> "MeshReport":
        """Raise if the mesh lacks a requested property; return ``self`` otherwise.

        Parameters
        ----------
        edge_manifold, manifold, watertight, connected, oriented,
        no_degenerate, no_duplicates, no_unreferenced : bool
            Each ``True`` demands that property.
        what : str
            Who needs it (a method name), put at the front of the message.

        Raises
        ------
        NonManifoldError
            ``edge_manifold``/``manifold`` demanded and violated (also
            ``watertight`` when the cause is a non-manifold edge).
        MeshError
            Any other demanded property violated.
        """
        who = (what + " needs ") if what else "needs "
        mesh = self.name or "mesh"
        if (edge_manifold or manifold or watertight) and not self.is_edge_manifold:
            e = self.nonmanifold_edges[0]
            raise NonManifoldError(
                f"{who}an edge-manifold mesh; {mesh} has {self.n_nonmanifold_edges}"
                f" non-manifold edge(s), first ({int(e[0])}, {int(e[1])})"
            )
        if manifold and not self.is_manifold:
            raise NonManifoldError(
                f"{who}a manifold mesh; {mesh} has {self.n_nonmanifold_vertices}"
                f" non-manifold vertex(es), first {int(self.nonmanifold_vertices[0])}"
            )
        if watertight and not self.is_watertight:
            raise MeshError(
                f"{who}a watertight mesh; {mesh} has {self.n_boundary_loops} boundary"
                f" loop(s) ({self.n_boundary_edges} boundary edges)"
            )
        if connected and not self.is_connected:
            raise MeshError(f"{who}a connected mesh; {mesh} has {self.n_components} components")
        if oriented and not self.is_oriented:
            raise MeshError(
                f"{who}consistently oriented faces; {mesh} has"
                f" {len(self.inconsistent_edges)} edge(s) whose two faces agree in direction"
            )
        if no_degenerate and self.n_degenerate_faces:
            raise MeshError(
                f"{who}no degenerate faces; {mesh} has {self.n_degenerate_faces},"
                f" first face {int(self.degenerate_faces[0])}"
            )
        if no_duplicates and self.n_duplicate_faces:
            raise MeshError(
                f"{who}no duplicate faces; {mesh} has {self.n_duplicate_faces},"
                f" first face {int(self.duplicate_faces[0])}"
            )
        if no_unreferenced and self.n_unreferenced_vertices:
            raise MeshError(
                f"{who}no unreferenced vertices; {mesh} has {self.n_unreferenced_vertices},"
                f" first vertex {int(self.unreferenced_vertices[0])}"
            )
        return self


def vertex_components(F: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    """Connected components of the vertices used by ``F``.

    Parameters
    ----------
    F : (m, 3) int64
    n_vertices : int

    Returns
    -------
    n_components : int
    labels : (n,) int64
        ``0 .. n_components-1`` in order of each component's lowest vertex
        index; ``-1`` for vertices no face uses (they form no component).
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    F = np.asarray(F, dtype=np.int64)
    n = int(n_vertices)
    # a face joins its three vertices: two edges per face are enough
    rows = np.concatenate([F[:, 0], F[:, 1]])
    cols = np.concatenate([F[:, 1], F[:, 2]])
    A = coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(n, n)).tocsr()
    _, raw = connected_components(A, directed=False)
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    labels = np.full(n, -1, dtype=np.int64)
    if used.any():
        # renumber densely over used vertices, in order of first (lowest) vertex
        _, first, inv = np.unique(raw[used], return_index=True, return_inverse=True)
        order = np.argsort(first, kind="stable")
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        labels[used] = rank[inv.ravel()]
        return int(order.size), labels
    return 0, labels


def _coerce(mesh_or_V, F) -> tuple[np.ndarray, np.ndarray, str]:
    if isinstance(mesh_or_V, Mesh):
        if F is not None:
            raise TypeError("validate_mesh: pass either a Mesh or (V, F), not both")
        return mesh_or_V.vertices, mesh_or_V.faces, mesh_or_V.name
    if F is None:
        raise TypeError(
            "validate_mesh needs a Mesh or two arrays (V, F);"
            f" got {type(mesh_or_V).__name__} and no faces"
        )
    V, Fa = as_mesh_arrays(mesh_or_V, F)
    return V, Fa, ""


def validate_mesh(mesh_or_V, F=None, *, tol: Tolerances = TOL) -> MeshReport:
    """Check a mesh and report its topology.

    Parameters
    ----------
    mesh_or_V : Mesh or (n, 3) array_like of float
    F : (m, 3) array_like of int, optional
        Required when ``mesh_or_V`` is an array, forbidden with a ``Mesh``.
    tol : Tolerances
        ``tol.degenerate_area`` sets the area threshold of a degenerate face.

    Returns
    -------
    MeshReport

    Raises
    ------
    ValueError
        Empty mesh, wrong shapes or dtypes, NaN/inf vertices, face indices
        out of range (negative or ``>= n``).
    TypeError
        Neither a Mesh nor two arrays.

    Notes
    -----
    Cost is a few sorts of the ``3m`` half-edges and three sparse
    connected-component passes: O(m log m).  Orientation is checked on
    two-face edges only.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    V, F, name = _coerce(mesh_or_V, F)
    n, m = V.shape[0], F.shape[0]
    fid = np.repeat(np.arange(m, dtype=np.int64), 3)

    # -- degenerate faces: repeated index or (relative) zero area ----------
    repeated = (F[:, 0] == F[:, 1]) | (F[:, 1] == F[:, 2]) | (F[:, 2] == F[:, 0])
    d = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area = 0.5 * np.linalg.norm(d, axis=1)

    # directed half-edges (a -> b) of every face.  Self edges of faces with
    # a repeated index are dropped, and a face (a, a, b) keeps only one of its
    # two (a, b) half-edges, so each (edge, face) incidence appears once.
    nxt = np.roll(F, -1, axis=1)
    keep = F != nxt  # (m, 3)
    twice = keep.sum(axis=1) == 2
    last = 2 - np.argmax(keep[:, ::-1], axis=1)  # last kept column of each row
    keep[np.flatnonzero(twice), last[twice]] = False
    keep = keep.ravel()
    Hdir = np.stack([F.ravel(), nxt.ravel()], axis=1)[keep]  # (h, 2)
    ef = fid[keep]
    E_all = np.sort(Hdir, axis=1)
    ekey = E_all[:, 0] * n + E_all[:, 1]
    _, e_first, e_inv, e_count = np.unique(
        ekey, return_index=True, return_inverse=True, return_counts=True
    )
    e_inv = e_inv.ravel()
    E = E_all[e_first].reshape(-1, 2)
    n_edges = int(len(E))

    lengths = np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1) if n_edges else np.zeros(0)
    mel = float(lengths.mean()) if n_edges else 0.0
    degenerate = repeated | (area <= tol.degenerate_area * mel * mel)
    degenerate_faces = np.flatnonzero(degenerate)

    # -- duplicate faces (same vertex set, any orientation) ----------------
    Fs = np.sort(F, axis=1)
    order_f = np.lexsort((Fs[:, 2], Fs[:, 1], Fs[:, 0]))
    same_f = np.all(Fs[order_f[1:]] == Fs[order_f[:-1]], axis=1)
    # lexsort is stable, so within a run of equal faces the first is the earliest
    duplicate_faces = np.sort(order_f[1:][same_f])

    # -- unreferenced vertices -----------------------------------------------
    used = np.zeros(n, dtype=bool)
    used[F.ravel()] = True
    unreferenced = np.flatnonzero(~used)

    # -- edge classes ------------------------------------------------------------
    nonmanifold_edges = E[e_count > 2]
    boundary_edges = E[e_count == 1]

    # orientation: on a two-face edge the faces must traverse it oppositely
    forward = (Hdir[:, 0] < Hdir[:, 1]).astype(np.int64)
    fwd_per_edge = np.bincount(e_inv, weights=forward, minlength=n_edges)
    two = e_count == 2
    inconsistent_edges = E[two & (fwd_per_edge != 1)]

    # -- non-manifold vertices: fans around a vertex ----------------------------
    # nodes are (face, vertex) corners; two corners of one vertex are joined
    # when their faces share an edge at that vertex.  More than one component
    # among a vertex's corners means the faces around it form several fans.
    corner_key = fid * n + F.ravel()
    ckeys = sorted_unique(corner_key)
    corner_vertex = ckeys % n
    nc = ckeys.size
    # for each edge incidence (edge e, face f) find corners (f, a) and (f, b)
    ca = np.searchsorted(ckeys, ef * n + E_all[:, 0])
    cb = np.searchsorted(ckeys, ef * n + E_all[:, 1])
    # chain consecutive incidences of the same edge: corners at a and at b
    order = np.argsort(e_inv, kind="stable")
    es = e_inv[order]
    same = es[1:] == es[:-1]
    p, q = order[:-1][same], order[1:][same]
    rows = np.concatenate([ca[p], cb[p]])
    cols = np.concatenate([ca[q], cb[q]])
    G = coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(nc, nc)).tocsr()
    _, clab = connected_components(G, directed=False)
    fans = sorted_unique(corner_vertex * nc + clab) // nc
    fans_per_vertex = np.bincount(fans, minlength=n)
    bad_v = fans_per_vertex > 1
    bad_v[nonmanifold_edges.ravel()] = True
    nonmanifold_vertices = np.flatnonzero(bad_v)

    # -- boundary loops ---------------------------------------------------------
    # a boundary edge meets, at each end, the fan of its face's corner; a
    # half-disk fan holds exactly two boundary edges, which follow each other
    # on one loop.  Loops are the components of the (boundary edge - fan)
    # graph, so two loops through one bow-tie vertex (two fans) stay apart,
    # whatever the faces' orientation.
    bmask = e_count[e_inv] == 1
    nb = int(bmask.sum())
    if nb:
        fa, fb = clab[ca[bmask]], clab[cb[bmask]]
        fans_b, finv_b = np.unique(np.concatenate([fa, fb]), return_inverse=True)
        ids = np.arange(nb)
        B = coo_matrix(
            (np.ones(2 * nb, dtype=np.int8), (np.concatenate([ids, ids]), nb + finv_b.ravel())),
            shape=(nb + fans_b.size, nb + fans_b.size),
        )
        n_loops, _ = connected_components(B, directed=False)
        # every fan node here touches a boundary edge, so no component is fan-only
    else:
        n_loops = 0

    n_comp, labels = vertex_components(F, n)
    chi = int(used.sum()) - n_edges + m

    return MeshReport(
        n_vertices=int(n),
        n_faces=int(m),
        n_edges=n_edges,
        degenerate_faces=_ro(degenerate_faces.astype(np.int64)),
        duplicate_faces=_ro(duplicate_faces.astype(np.int64)),
        unreferenced_vertices=_ro(unreferenced.astype(np.int64)),
        nonmanifold_edges=_ro(nonmanifold_edges.astype(np.int64).reshape(-1, 2)),
        nonmanifold_vertices=_ro(nonmanifold_vertices.astype(np.int64)),
        boundary_edges=_ro(boundary_edges.astype(np.int64).reshape(-1, 2)),
        n_boundary_loops=int(n_loops),
        n_components=n_comp,
        component_labels=_ro(labels),
        inconsistent_edges=_ro(inconsistent_edges.astype(np.int64).reshape(-1, 2)),
        euler_characteristic=chi,
        name=name,
    )
