"""Skeleton-driven deformation by simplex transformations (Yan, Hu, Martin, Xu 2008).

Yan et al. deform a mesh from a moved skeleton: every bone gets a
transformation, every triangle follows the transformation of the bone it is
assigned to, and the new vertex positions are the least-squares fit of all
transformed triangles (a Poisson-type solve), which glues the triangles
back together and spreads the change smoothly across joints.

As in the public MATLAB code of Pickup et al. 2016:

* each bone ``(a, b)`` gets the *minimal* rotation taking the old direction
  ``p_b - p_a`` to the new one ``q_b - q_a`` (no twist about the bone);
  :func:`bone_rotations`;
* each triangle is assigned to one bone: the node its vertices belong to
  (the skeleton's vertex-to-node map, majority of its three corners) and,
  among that node's bones, the one on whose side of the bisecting planes
  the triangle's centroid lies (largest ``(c - p_s) . u_bone`` with ``u``
  the bone's unit direction away from the node; for two bones this is the
  bisecting plane of their angle); :func:`assign_faces_to_bones`;
* each triangle ``(u1, u2, u3)`` is made a simplex with a fourth vertex
  ``u4`` off its plane and the energy
  ``sum_t A_t || [x2 - x1, x3 - x1, x4 - x1] - R_t [u2 - u1, u3 - u1, u4 - u1] ||_F^2``
  is minimised over all vertex positions ``x`` and the fourth vertices
  (area-weighted least squares; one sparse factorisation, solved for the
  three coordinates at once); :func:`simplex_deform`.

Approximation: the fourth vertex is Sumner & Popovic's (2004)
``u4 = centroid + c / sqrt(|c|)`` with ``c = (u2 - u1) x (u3 - u2)``, at a
distance ``sqrt(|c|)`` (a triangle-size length) from the plane.  The MATLAB
code is reported to use ``centroid + c |c|``, a distance of ``|c|^2`` that
depends on the mesh's units; the solution of the least-squares problem
differs only in how strongly a triangle's normal direction is held.

Null space: the energy is invariant under a translation of each connected
piece of the mesh.  One vertex of every piece is pinned (its column is
removed from the system) and the piece is then translated so that its mean
matches the mean of the given ``anchors`` (by default the input positions),
so the result is unique.  With identity rotations the input is returned (up
to the solver's rounding).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .operators import face_areas, symmetric_factor

__all__ = ["minimal_rotation", "bone_rotations", "assign_faces_to_bones", "simplex_deform", "skeleton_deform"]


def minimal_rotation(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``(3, 3)`` rotation of smallest angle taking direction ``u`` to direction ``v``.

    Rodrigues' formula about ``u x v``; for opposite directions a half turn
    about an axis perpendicular to ``u``; the identity if either is zero.
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu == 0 or nv == 0:
        return np.eye(3)
    a, b = u / nu, v / nv
    w = np.cross(a, b)
    c = float(a @ b)
    if c < -1.0 + 1e-12:
        # half turn about any axis perpendicular to a
        e = np.eye(3)[int(np.argmin(np.abs(a)))]
        k = np.cross(a, e)
        k /= np.linalg.norm(k)
        return 2.0 * np.outer(k, k) - np.eye(3)
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    return np.eye(3) + W + (W @ W) / (1.0 + c)


def bone_rotations(old_nodes, new_nodes, edges) -> np.ndarray:
    """``(e, 3, 3)``: for each bone ``(a, b)`` the minimal rotation of ``old[b] - old[a]`` onto ``new[b] - new[a]``."""
    old_nodes = np.asarray(old_nodes, dtype=np.float64)
    new_nodes = np.asarray(new_nodes, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    R = np.empty((len(edges), 3, 3))
    for e, (a, b) in enumerate(edges.tolist()):
        R[e] = minimal_rotation(old_nodes[b] - old_nodes[a], new_nodes[b] - new_nodes[a])
    return R


def assign_faces_to_bones(V, F, nodes, edges, vertex_to_node) -> np.ndarray:
    """``(m,)`` bone index of every face, ``-1`` for faces of a node without bones (see the module docstring)."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    nodes = np.asarray(nodes, dtype=np.float64)
    edges = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    v2n = np.asarray(vertex_to_node, dtype=np.int64)
    if v2n.shape != (len(V),) or (len(v2n) and (v2n.min() < 0 or v2n.max() >= len(nodes))):
        raise ValueError(f"vertex_to_node must be ({len(V)},) indices into {len(nodes)} nodes")
    fn = v2n[F]
    # majority node of the three corners (corner 0's when all differ)
    face_node = np.where(fn[:, 1] == fn[:, 2], fn[:, 1], fn[:, 0])
    C = V[F].mean(axis=1)
    out = np.full(len(F), -1, dtype=np.int64)
    inc = [[] for _ in range(len(nodes))]
    for e, (a, b) in enumerate(edges.tolist()):
        inc[a].append((e, b))
        inc[b].append((e, a))
    order = np.argsort(face_node, kind="stable")
    bounds = np.searchsorted(face_node[order], np.arange(len(nodes) + 1))
    for s in range(len(nodes)):
        faces_s = order[bounds[s]:bounds[s + 1]]
        if len(faces_s) == 0 or not inc[s]:
            continue
        ids = np.array([e for e, _ in inc[s]])
        U = nodes[[o for _, o in inc[s]]] - nodes[s]
        nrm = np.linalg.norm(U, axis=1, keepdims=True)
        U = np.divide(U, nrm, out=np.zeros_like(U), where=nrm > 0)
        out[faces_s] = ids[np.argmax((C[faces_s] - nodes[s]) @ U.T, axis=1)]
    return out


def simplex_deform(V, F, face_rotations, *, anchors=None) -> np.ndarray:
    """Least-squares fit of rotated triangles (see the module docstring).

    Parameters
    ----------
    V : (n, 3) float array
    F : (m, 3) int array
    face_rotations : (m, 3, 3) float array
        The linear map each triangle should undergo (rotations here, any 3x3 works).
    anchors : (n, 3) float array, optional
        Each connected piece is translated so that its vertex mean equals
        the mean of its anchors; default ``V``.

    Returns
    -------
    (n, 3) float64 vertex positions.  Vertices in no face take their anchor.
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    R = np.asarray(face_rotations, dtype=np.float64)
    n, m = len(V), len(F)
    if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3:
        raise ValueError(f"simplex_deform needs V (n, 3) and F (m, 3), got {V.shape}, {F.shape}")
    if R.shape != (m, 3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"face_rotations must be finite ({m}, 3, 3), got {R.shape}")
    A_in = V if anchors is None else np.asarray(anchors, dtype=np.float64)
    if A_in.shape != V.shape or not np.all(np.isfinite(A_in)):
        raise ValueError(f"anchors must be finite {V.shape}")
    if m == 0:
        return A_in.copy()
    u1, u2, u3 = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    c = np.cross(u2 - u1, u3 - u2)
    cn = np.sqrt(np.linalg.norm(c, axis=1, keepdims=True))
    u4 = (u1 + u2 + u3) / 3.0 + np.divide(c, cn, out=np.zeros_like(c), where=cn > 0)
    area = face_areas(V, F)
    area = np.maximum(area, 1e-8 * max(float(area.mean()), np.finfo(float).tiny))
    w = np.sqrt(area)
    # rows 3t + k: difference k of simplex t; unknowns 0..n-1 vertices, n + t fourth vertex of t
    t = np.arange(m)
    heads = np.stack([F[:, 1], F[:, 2], n + t], axis=1)
    rows = np.repeat(np.arange(3 * m), 2)
    cols = np.stack([heads.ravel(), np.repeat(F[:, 0], 3)], axis=1).ravel()
    vals = np.tile([1.0, -1.0], 3 * m) * np.repeat(w, 6)
    D = sp.csr_matrix((vals, (rows, cols)), shape=(3 * m, n + m))
    E0 = np.stack([u2 - u1, u3 - u1, u4 - u1], axis=1)  # (m, 3 differences, 3 coords)
    T = np.einsum("tij,tkj->tki", R, E0).reshape(3 * m, 3) * np.repeat(w, 3)[:, None]
    # connected pieces of the vertex-face graph; pin one vertex of each
    used = np.bincount(F.ravel(), minlength=n) > 0
    adj = sp.csr_matrix((np.ones(3 * m), (np.repeat(t, 3), F.ravel())), shape=(m, n))
    n_comp, lab = connected_components(sp.bmat([[None, adj], [adj.T, None]]).tocsr(), directed=False)
    vlab = lab[m:]
    pinned = np.zeros(n + m, dtype=bool)
    for comp in np.unique(vlab[used]):
        pinned[np.flatnonzero((vlab == comp) & used)[0]] = True
    pinned[:n] |= ~used
    free = np.flatnonzero(~pinned)
    K = (D.T @ D).tocsc()
    b = D.T @ T
    x_all = np.zeros((n + m, 3))
    x_all[:n] = V  # pinned vertices at their input position (translation fixed below)
    Kff = K[free][:, free]
    rhs = b[free] - K[free][:, pinned] @ x_all[pinned]
    lu = symmetric_factor(Kff, ordering="MMD_AT_PLUS_A")
    x_all[free] = lu.solve(np.ascontiguousarray(rhs))
    X = x_all[:n]
    if not np.all(np.isfinite(X)):
        raise ValueError("simplex_deform: the least-squares solve is not finite (degenerate mesh)")
    for comp in np.unique(vlab[used]):
        sel = (vlab == comp) & used
        X[sel] += A_in[sel].mean(axis=0) - X[sel].mean(axis=0)
    X[~used] = A_in[~used]
    return X


def skeleton_deform(V, F, old_nodes, new_nodes, edges, vertex_to_node) -> np.ndarray:
    """Deform a mesh so that its skeleton goes from ``old_nodes`` to ``new_nodes`` (Yan et al. 2008).

    Parameters
    ----------
    V : (n, 3), F : (m, 3)
        The mesh.
    old_nodes, new_nodes : (k, 3)
        Skeleton node positions before and after.
    edges : (e, 2) int
        Bones.
    vertex_to_node : (n,) int
        The node of every vertex.

    Returns
    -------
    (n, 3) float64.  Each piece of the mesh is placed so that its mean
    matches the mean of its vertices carried rigidly by their nodes
    (``q_s + R (v - p_s)`` with ``R`` the rotation of the vertex's first
    face's bone).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    old_nodes = np.asarray(old_nodes, dtype=np.float64)
    new_nodes = np.asarray(new_nodes, dtype=np.float64)
    if old_nodes.shape != new_nodes.shape or old_nodes.ndim != 2 or old_nodes.shape[1] != 3:
        raise ValueError(f"old_nodes and new_nodes must both be (k, 3), got {old_nodes.shape}, {new_nodes.shape}")
    if not (np.all(np.isfinite(old_nodes)) and np.all(np.isfinite(new_nodes))):
        raise ValueError("skeleton node positions contain NaN/inf")
    Rb = bone_rotations(old_nodes, new_nodes, edges)
    fb = assign_faces_to_bones(V, F, old_nodes, edges, vertex_to_node)
    Rf = np.broadcast_to(np.eye(3), (len(F), 3, 3)).copy()
    Rf[fb >= 0] = Rb[fb[fb >= 0]]
    # rigid carry of each vertex by its node and the bone of one of its faces
    v2n = np.asarray(vertex_to_node, dtype=np.int64)
    Rv = np.broadcast_to(np.eye(3), (len(V), 3, 3)).copy()
    Rv[F.ravel()] = Rf[np.repeat(np.arange(len(F)), 3)]
    anchors = new_nodes[v2n] + np.einsum("nij,nj->ni", Rv, V - old_nodes[v2n])
    return simplex_deform(V, F, Rf, anchors=anchors)
