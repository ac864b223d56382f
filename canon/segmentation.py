"""Random-walk segmentation of a triangle mesh into near-rigid parts (Lai et al. 2008).

Works on a triangle mesh ``V (n, 3) float64``, ``F (m, 3) int64`` through
its **face dual graph**: one node a face, one edge for every mesh edge shared
by exactly two faces (non-manifold edges join every pair of their faces).
Lai, Hu, Martin, Rosin, "Fast mesh segmentation using random walks" (SPM
2008):

* for adjacent faces ``f, g`` with unit normals ``n_f, n_g``,
  ``d_fg = eta / 2 * |n_f - n_g|^2`` with ``eta = eta_concave`` (1.0) on a
  concave edge and ``eta_convex`` (0.2) on a convex one, so creases that
  fold inward (joints, necks) cost five times more to cross;
* the dual-edge weight is ``l_fg * exp(-d_fg / (sigma * mean d))`` with
  ``l_fg`` the shared edge's length and ``sigma = 1``, floored at ``1e-6``
  times the mean shared length (the exponential underflows across a sharp
  crease of an otherwise flat mesh and would cut the graph);
* with the seed faces fixed (probability 1 for their own label, 0 for the
  others) the probability that a random walk from face ``f`` first reaches a
  seed of label ``k`` is harmonic on the other faces: ``L_uu X = -L_us I``
  with ``L`` the dual graph Laplacian (the row normalisation of Lai et al.
  cancels in this harmonic system).  ``L_uu`` is factorised **once** (sparse
  LU) and the solve takes all labels as right-hand sides at once;
* each face takes its most probable label.

Seeds: the faces at the ``n_seeds`` farthest-point samples of the geodesic
metric (:func:`canonforms.canon.sampling.farthest_point_sampling`), which
puts the first seeds at the shape's extremities (limb tips) and the later
ones over its body.  Segments smaller than ``min_area`` (a fraction of the
total area) are merged into the neighbour with which they share the longest
boundary, repeatedly, smallest first.

Parameters of Lai et al. kept as published: ``eta`` 0.2 / 1.0 and ``sigma``
1.  *Unverified* (chosen here, documented as such): the seed placement (Lai
et al. seed from a curvature-based feature pass and merge iteratively), the
default ``n_seeds`` and the tiny-segment merge rule.

Convexity of a dual edge: with ``c_f, c_g`` the face centroids, the edge is
concave when ``(c_g - c_f) . n_f > 0`` (the neighbour rises above the face's
plane), convex otherwise; outward-oriented faces are assumed (a consistently
inward-oriented mesh swaps the two ``eta``).

Disconnected dual graphs: every connected component of the dual graph that
holds no seed gets one (its first face) before the solve, so every face is
reached by some label.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .mesh import as_mesh_arrays
from .operators import face_normals

__all__ = ["Segmentation", "face_dual_graph", "random_walk_segmentation"]


@dataclass(frozen=True)
class Segmentation:
    """What :func:`random_walk_segmentation` returns.

    Attributes
    ----------
    face_labels : (m,) int64
        Segment of each face, ``0 .. n_segments - 1`` (consecutive).
    seeds : (k,) int64
        The seed faces used (before merging; several may end in one segment).
    probabilities : (m, k) float64
        Random-walk probability of each face for each seed's label.
    n_segments : int
    """

    face_labels: np.ndarray
    seeds: np.ndarray
    probabilities: np.ndarray
    n_segments: int

    def vertex_labels(self, F: np.ndarray, n_vertices: int) -> np.ndarray:
        """``(n,)`` label of each vertex: the segment holding most of its incident faces.

        A vertex is labelled with the most frequent label of its incident
        faces (ties: the lowest label); a vertex in no face gets -1.
        """
        F = np.asarray(F)
        counts = np.zeros((n_vertices, self.n_segments), dtype=np.int64)
        np.add.at(counts, (F.ravel(), np.repeat(self.face_labels, 3)), 1)
        lab = counts.argmax(axis=1)
        lab[counts.sum(axis=1) == 0] = -1
        return lab


def face_dual_graph(V, F, *, eta_convex: float = 0.2, eta_concave: float = 1.0, sigma: float = 1.0,
                    weight_floor: float = 1e-6):
    """The weighted face dual graph of Lai et al. 2008 (see the module docstring).

    ``weight_floor`` (times the mean shared-edge length) is the smallest
    weight a dual edge gets: the exponential underflows to 0 across a sharp
    crease of an otherwise flat mesh, which would disconnect the graph.

    Returns
    -------
    W : (m, m) scipy.sparse.csr_matrix
        Symmetric, non-negative dual-edge weights.
    pairs : (p, 2) int64
        The adjacent face pairs (``f < g``).
    shared_length : (p,) float64
        Length of the mesh edge each pair shares.
    """
    V, F = as_mesh_arrays(V, F)
    for name, val in (("eta_convex", eta_convex), ("eta_concave", eta_concave), ("sigma", sigma)):
        if not (np.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be positive and finite, got {val!r}")
    m = len(F)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])  # (3m, 2): half-edges
    E.sort(axis=1)
    face = np.tile(np.arange(m), 3)
    ok = E[:, 0] != E[:, 1]
    E, face = E[ok], face[ok]
    key = E[:, 0] * len(V) + E[:, 1]
    order = np.argsort(key, kind="stable")
    key, face, E = key[order], face[order], E[order]
    # pair every two faces of one mesh edge (all pairs on a non-manifold edge)
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    count = np.diff(np.r_[start, len(key)])
    fs, gs, es = [], [], []
    for c in np.unique(count[count >= 2]):
        grp = start[count == c]
        for a in range(c):
            for b in range(a + 1, c):
                fs.append(face[grp + a])
                gs.append(face[grp + b])
                es.append(grp + a)
    if not fs:
        return sp.csr_matrix((m, m)), np.zeros((0, 2), dtype=np.int64), np.zeros(0)
    f, g, e = np.concatenate(fs), np.concatenate(gs), np.concatenate(es)
    keep = f != g
    f, g, e = f[keep], g[keep], e[keep]
    N = face_normals(V, F)
    C = V[F].mean(axis=1)
    length = np.linalg.norm(V[E[e, 0]] - V[E[e, 1]], axis=1)
    concave = np.einsum("ij,ij->i", C[g] - C[f], N[f]) > 0
    eta = np.where(concave, eta_concave, eta_convex)
    d = 0.5 * eta * ((N[f] - N[g]) ** 2).sum(axis=1)
    mean_d = d.mean()
    w = length * (np.exp(-d / (sigma * mean_d)) if mean_d > 0 else 1.0)
    # floor: across a sharp crease on an otherwise flat mesh d / mean d is huge and exp underflows to 0,
    # which would cut the dual graph (a singular walk system); a tiny floor keeps it connected
    w = np.maximum(w, weight_floor * length.mean())
    lo, hi = np.minimum(f, g), np.maximum(f, g)
    W = sp.csr_matrix((np.r_[w, w], (np.r_[lo, hi], np.r_[hi, lo])), shape=(m, m))
    return W, np.c_[lo, hi], length


def _seed_faces(V, F, n_seeds, seed, device, geodesic_method):
    from .sampling import farthest_point_sampling

    k = min(n_seeds, len(V))
    vidx, _ = farthest_point_sampling(V, F, k, seed=seed, method=geodesic_method, device=device)
    # the first face (lowest index) incident to each sample vertex; vertices in no face are skipped
    m = len(F)
    first = np.full(len(V), m, dtype=np.int64)
    np.minimum.at(first, F.ravel(), np.repeat(np.arange(m), 3))
    faces = first[vidx]
    faces = faces[faces < m]
    _, keep = np.unique(faces, return_index=True)
    return faces[np.sort(keep)]


def random_walk_segmentation(V, F, *, n_seeds: int = 12, seed_faces=None, eta_convex: float = 0.2,
                             eta_concave: float = 1.0, sigma: float = 1.0, min_area: float = 0.01,
                             seed: int = 0, geodesic_method: str = "fmm", device=None) -> Segmentation:
    """Segment a mesh by random walks on its face dual graph (Lai et al. 2008).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
        Outward-oriented triangles (the orientation decides which creases are concave).
    n_seeds : int
        Number of farthest-point seeds (*unverified* default 12: about one a
        limb segment of a humanoid or quadruped).  Unused when
        ``seed_faces`` is given.
    seed_faces : (k,) int array, optional
        Explicit seed faces, one label each.
    eta_convex, eta_concave, sigma : float
        Lai et al.'s weights (0.2, 1.0, 1).
    min_area : float
        Segments with less than this fraction of the total area are merged
        into a neighbour (0 disables merging).
    seed : int
        Seeds the first farthest-point sample.
    geodesic_method : {"fmm", "heat", "graph"}
        Geodesics for the farthest-point seeds.
    device : None or str
        Where the seed geodesics run.

    Returns
    -------
    Segmentation

    Raises
    ------
    ValueError
        Bad mesh arrays, fewer than one seed, out-of-range or repeated seed faces.
    """
    V, F = as_mesh_arrays(V, F)
    m = len(F)
    if not (np.isfinite(min_area) and 0 <= min_area < 1):
        raise ValueError(f"min_area must be in [0, 1), got {min_area!r}")
    if seed_faces is None:
        if isinstance(n_seeds, (bool, np.bool_)) or not isinstance(n_seeds, (int, np.integer)) or n_seeds < 1:
            raise ValueError(f"n_seeds must be a positive int, got {n_seeds!r}")
        seeds = _seed_faces(V, F, int(n_seeds), seed, device, geodesic_method)
    else:
        seeds = np.asarray(seed_faces)
        if seeds.ndim != 1 or seeds.size == 0 or seeds.dtype.kind not in "iu":
            raise ValueError(f"seed_faces must be a non-empty 1-D int array, got shape {seeds.shape}")
        seeds = seeds.astype(np.int64)
        if seeds.min() < 0 or seeds.max() >= m or np.unique(seeds).size != seeds.size:
            raise ValueError(f"seed_faces must be distinct face indices in [0, {m})")
    W, pairs, shared = face_dual_graph(V, F, eta_convex=eta_convex, eta_concave=eta_concave, sigma=sigma)
    from scipy.sparse.csgraph import connected_components

    n_comp, comp = connected_components(W, directed=False)
    has = np.zeros(n_comp, dtype=bool)
    has[comp[seeds]] = True
    extra = np.array([np.flatnonzero(comp == c)[0] for c in np.flatnonzero(~has)], dtype=np.int64)
    seeds = np.r_[seeds, extra].astype(np.int64)
    k = len(seeds)

    deg = np.asarray(W.sum(axis=1)).ravel()
    L = (sp.diags(deg) - W).tocsr()
    is_seed = np.zeros(m, dtype=bool)
    is_seed[seeds] = True
    free = np.flatnonzero(~is_seed)
    P = np.zeros((m, k))
    P[seeds, np.arange(k)] = 1.0
    if free.size:
        Luu = L[free][:, free].tocsc()
        Lus = L[free][:, seeds]  # (u, k): the seeds' identity block times -L_us
        lu = spla.splu(Luu, permc_spec="MMD_AT_PLUS_A")  # one factorisation for every label
        P[free] = lu.solve(np.asfortranarray(-Lus.toarray()))
    labels = P.argmax(axis=1)
    if min_area > 0:
        from .operators import face_areas

        labels = _merge_small(labels, face_areas(V, F), pairs, shared, min_area)
    _, labels = np.unique(labels, return_inverse=True)
    return Segmentation(face_labels=labels.astype(np.int64), seeds=seeds, probabilities=P,
                        n_segments=int(labels.max()) + 1)


def _merge_small(labels, area, pairs, shared, min_area):
    """Merge segments below ``min_area`` of the total area into their longest-boundary neighbour.

    Smallest first, one at a time (a merge changes the neighbours' areas); a
    small segment with no neighbour (an island of its own dual component)
    stays.
    """
    labels = labels.copy()
    total = area.sum()
    while True:
        seg_area = np.bincount(labels, weights=area)
        a, b = labels[pairs[:, 0]], labels[pairs[:, 1]]
        cut = a != b
        a, b, length = a[cut], b[cut], shared[cut]
        touching = np.zeros(len(seg_area), dtype=bool)
        touching[a] = True
        touching[b] = True
        small = np.flatnonzero((seg_area > 0) & (seg_area < min_area * total) & touching)
        if small.size == 0:
            return labels
        s = small[np.argmin(seg_area[small])]
        mine = (a == s) | (b == s)
        other = np.where(a[mine] == s, b[mine], a[mine])
        labels[labels == s] = np.argmax(np.bincount(other, weights=length[mine]))
