"""The immutable triangle mesh every canonforms function takes and returns.

``Mesh(vertices, faces)``: ``V (n, 3) float64`` positions and ``F (m, 3)
int64`` vertex indices (counter-clockwise seen from outside).  Arrays are
copied in and made read-only, so a ``Mesh`` can be hashed into caches and
shared between threads.  Canonical forms are ``mesh.with_vertices(X)``: same
faces, new positions.

Construction checks only shapes, dtypes and finiteness (the cheap invariants
every kernel relies on); :func:`canonforms.canon.validate_mesh` reports the
topological facts (degenerate faces, non-manifold edges, components, ...).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

__all__ = ["Mesh", "as_vertices", "as_faces", "as_mesh_arrays", "sorted_unique", "unique_edges"]


def as_vertices(V, *, name: str = "vertices") -> np.ndarray:
    """Return ``V`` as a C-contiguous ``(n, 3) float64`` array, or raise ``ValueError``.

    Rejects non-numeric dtypes, wrong shapes and NaN/inf values, naming what it got.
    """
    arr = np.asarray(V)
    if arr.dtype.kind not in "fiu" or arr.dtype == np.bool_:
        raise ValueError(f"{name} must be a real (n, 3) array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must be (n, 3), got shape {arr.shape}")
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    bad = ~np.isfinite(arr)
    if bad.any():
        rows = np.unique(np.nonzero(bad)[0])
        raise ValueError(
            f"{name} contain {int(bad.sum())} NaN/inf value(s) in {rows.size} row(s),"
            f" first at index {int(rows[0])}"
        )
    return arr


def as_faces(F, n_vertices: int | None = None, *, name: str = "faces") -> np.ndarray:
    """Return ``F`` as a C-contiguous ``(m, 3) int64`` array, or raise ``ValueError``.

    Float arrays are accepted only if every entry is integral (some loaders
    produce them); indices must lie in ``[0, n_vertices)`` when that is given.
    """
    arr = np.asarray(F)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must be (m, 3) int, got shape {arr.shape} {arr.dtype}")
    if arr.dtype.kind == "f":
        if not np.all(np.isfinite(arr)) or not np.all(arr == np.round(arr)):
            raise ValueError(f"{name} must be (m, 3) int, got non-integral {arr.dtype} values")
    elif arr.dtype.kind not in "iu" or arr.dtype == np.bool_:
        raise ValueError(f"{name} must be (m, 3) int, got dtype {arr.dtype}")
    arr = np.ascontiguousarray(arr, dtype=np.int64)
    if arr.size and n_vertices is not None:
        lo, hi = int(arr.min()), int(arr.max())
        if lo < 0 or hi >= n_vertices:
            bad = int(np.count_nonzero((arr < 0) | (arr >= n_vertices)))
            raise ValueError(
                f"{name} index out of range: {bad} index(es) outside [0, {n_vertices}),"
                f" min {lo}, max {hi}"
            )
    return arr


def as_mesh_arrays(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Checked ``(V (n, 3) float64, F (m, 3) int64)`` of a non-empty mesh, or ``ValueError``.

    The one place that says what a usable pair of arrays is: :func:`as_vertices`,
    :func:`as_faces` with the index bound, and neither may be empty.
    """
    Va = as_vertices(V)
    if Va.shape[0] == 0:
        raise ValueError("mesh is empty: it has no vertices")
    Fa = as_faces(F, Va.shape[0])
    if Fa.shape[0] == 0:
        raise ValueError("mesh is empty: it has no faces")
    return Va, Fa


def sorted_unique(values) -> np.ndarray:
    """``numpy.unique(values)`` of a 1-D integer array, by one sort and a neighbour comparison.

    The same result as ``numpy.unique`` (sorted, distinct values), which in
    numpy >= 2.3 finds the distinct values with a hash table before sorting
    them, 8-40x slower than a plain sort on the 10^5-10^6 keys of a mesh.
    """
    a = np.sort(np.asarray(values).ravel())
    if a.size == 0:
        return a
    keep = np.empty(a.size, dtype=bool)
    keep[0] = True
    np.not_equal(a[1:], a[:-1], out=keep[1:])
    return a[keep]


def unique_edges(F) -> np.ndarray:
    """Sorted unique undirected edges of the triangles ``F (m, 3)``: ``(e, 2) int64``, ``E[:, 0] < E[:, 1]``.

    Rows are in lexicographic order; self edges (a face with a repeated index)
    are dropped.  Each edge is encoded as one int64 key ``i * n + j`` so that
    a 1-D unique does the work (:func:`sorted_unique`; ``numpy.unique(axis=0)``
    sorts structured rows, some hundred times slower on large meshes).
    """
    F = np.asarray(F, dtype=np.int64)
    if F.size == 0:
        return np.empty((0, 2), dtype=np.int64)
    a, b = F.ravel(order="F"), F[:, [1, 2, 0]].ravel(order="F")   # the three edges of every face
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    n = int(F.max()) + 1
    key = sorted_unique((lo * n + hi)[lo != hi])
    return np.stack([key // n, key % n], axis=1)


@dataclass(frozen=True, eq=False)
class Mesh:
    """An immutable triangle mesh.

    Parameters
    ----------
    vertices : (n, 3) array_like of float
    faces : (m, 3) array_like of int
    name : str, optional
    metadata : mapping, optional
        Free-form tags (class, subject, pose, source file, vertex map, ...).

    Raises
    ------
    ValueError
        Empty mesh, wrong shapes or dtypes, NaN/inf vertices, face indices out of range.
    """

    vertices: np.ndarray
    faces: np.ndarray
    name: str = ""
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        V, F = as_mesh_arrays(self.vertices, self.faces)
        V.setflags(write=False)
        F.setflags(write=False)
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "faces", F)
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))

    # -- shape facts ---------------------------------------------------------
    @property
    def V(self) -> np.ndarray:
        return self.vertices

    @property
    def F(self) -> np.ndarray:
        return self.faces

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    @property
    def n_faces(self) -> int:
        return int(self.faces.shape[0])

    @cached_property
    def edges(self) -> np.ndarray:
        """Unique undirected edges, ``(e, 2) int64`` with ``edges[:, 0] < edges[:, 1]``."""
        E = unique_edges(self.faces)
        E.setflags(write=False)
        return E

    @cached_property
    def face_areas(self) -> np.ndarray:
        """``(m,) float64`` triangle areas."""
        V, F = self.vertices, self.faces
        c = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        return 0.5 * np.linalg.norm(c, axis=1)

    @property
    def area(self) -> float:
        return float(self.face_areas.sum())

    @cached_property
    def mean_edge_length(self) -> float:
        E = self.edges
        if len(E) == 0:
            return 0.0
        return float(np.linalg.norm(self.vertices[E[:, 0]] - self.vertices[E[:, 1]], axis=1).mean())

    @cached_property
    def bbox_diagonal(self) -> float:
        return float(np.linalg.norm(self.vertices.max(0) - self.vertices.min(0)))

    @cached_property
    def fingerprint(self) -> str:
        """SHA-1 of vertices and faces: the cache key of this geometry."""
        h = hashlib.sha1()
        h.update(np.asarray(self.vertices.shape, dtype=np.int64).tobytes())
        h.update(self.vertices.tobytes())
        h.update(self.faces.tobytes())
        return h.hexdigest()

    # -- derived meshes ------------------------------------------------------
    def with_vertices(self, vertices, **metadata) -> "Mesh":
        """Same faces, new positions (how every canonical form is returned)."""
        V = as_vertices(vertices)
        if V.shape[0] != self.n_vertices:
            raise ValueError(
                f"with_vertices needs {self.n_vertices} rows, got {V.shape[0]}"
            )
        meta = dict(self.metadata)
        meta.update(metadata)
        return Mesh(V, self.faces, self.name, meta)

    def with_metadata(self, **metadata) -> "Mesh":
        meta = dict(self.metadata)
        meta.update(metadata)
        return Mesh(self.vertices, self.faces, self.name, meta)

    def to_trimesh(self):
        """A ``trimesh.Trimesh`` view with the topology untouched (``process=False``)."""
        import trimesh

        return trimesh.Trimesh(self.vertices.copy(), self.faces.copy(), process=False)

    def __repr__(self) -> str:
        nm = f"{self.name!r}, " if self.name else ""
        return f"Mesh({nm}n_vertices={self.n_vertices}, n_faces={self.n_faces})"
