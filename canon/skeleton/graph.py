"""Skeleton graph clean-up after surgery: embedding refinement, junction merging, joining pieces.

All functions take and return plain arrays: ``nodes (k, 3)`` positions,
``edges (e, 2)`` node pairs and ``vertex_to_node (n,)`` (which node every
mesh vertex belongs to).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, shortest_path

__all__ = ["recentre", "merge_junctions", "join_pieces", "skeleton_distances", "compact", "smooth_chains",
           "straighten"]


def recentre(V: np.ndarray, vertex_to_node: np.ndarray, k: int) -> np.ndarray:
    """``(k, 3)``: each node at the mean of the original positions of the vertices mapped to it.

    On a tube a node owns a band of surface vertices around it, whose mean
    lies on the tube's axis; this undoes the drift the contraction and the
    collapses leave.  A node that owns no vertex gets NaN (callers remove
    such nodes with :func:`compact` first).
    """
    cnt = np.bincount(vertex_to_node, minlength=k).astype(np.float64)
    out = np.full((k, 3), np.nan)
    for c in range(3):
        s = np.bincount(vertex_to_node, weights=V[:, c], minlength=k)
        np.divide(s, cnt, out=out[:, c], where=cnt > 0)
    return out


def compact(nodes, edges, vertex_to_node):
    """Drop nodes that own no vertex, re-linking their neighbours to each other (a path through them).

    A node of degree 2 that owns nothing is replaced by an edge between its
    two neighbours; one of any other degree links all its neighbours to the
    first of them.  Removes self-loops and duplicate edges.
    """
    k = len(nodes)
    owned = np.bincount(vertex_to_node, minlength=k) > 0
    adj = [set() for _ in range(k)]
    for a, b in edges.tolist():
        if a != b:
            adj[a].add(b)
            adj[b].add(a)
    for v in np.flatnonzero(~owned).tolist():
        nb = sorted(adj[v])
        for u in nb:
            adj[u].discard(v)
        if nb:
            hub = nb[0]
            for u in nb[1:]:
                adj[hub].add(u)
                adj[u].add(hub)
        adj[v] = set()
    keep = np.flatnonzero(owned)
    index = np.full(k, -1, dtype=np.int64)
    index[keep] = np.arange(len(keep))
    pairs = sorted({(min(index[a], index[b]), max(index[a], index[b]))
                    for a in keep.tolist() for b in adj[a]})
    E = np.array(pairs, dtype=np.int64).reshape(-1, 2)
    return nodes[keep], E, index[vertex_to_node]


def _spread(V, members):
    """Centredness of a node owning ``members``: std of their distances to their mean, relative to the mean."""
    P = V[members]
    r = np.linalg.norm(P - P.mean(axis=0), axis=1)
    m = r.mean()
    return float(r.std() / m) if m > 0 else 0.0


def merge_junctions(V, nodes, edges, vertex_to_node, *, ratio: float = 0.9, max_rounds: int = 100):
    """Merge a junction (degree >= 3) with a neighbour when that makes it more centred.

    The centredness of a node is the standard deviation of the distances
    from its owned surface vertices to their mean, relative to the mean
    distance (0 for a perfect ring).  A junction ``a`` absorbs its neighbour
    ``b`` (``b``'s vertices and edges pass to ``a``, ``a`` moves to the mean
    of the union) when the merged value falls below ``ratio`` times ``a``'s
    (the MATLAB code's 0.9).  Repeats until no merge happens.
    """
    v2n = vertex_to_node.copy()
    k = len(nodes)
    adj = [set() for _ in range(k)]
    for a, b in edges.tolist():
        adj[a].add(b)
        adj[b].add(a)
    members = [[] for _ in range(k)]
    for v, nd in enumerate(v2n.tolist()):
        members[nd].append(v)
    pos = nodes.copy()
    for _ in range(max_rounds):
        merged = False
        for a in range(k):
            if len(adj[a]) < 3 or not members[a]:
                continue
            base = _spread(V, members[a])
            best, best_val = -1, ratio * base
            for b in adj[a]:
                val = _spread(V, members[a] + members[b])
                if val < best_val:
                    best, best_val = b, val
            if best < 0:
                continue
            b = best
            members[a] = members[a] + members[b]
            members[b] = []
            for u in adj[b]:
                adj[u].discard(b)
                if u != a:
                    adj[u].add(a)
                    adj[a].add(u)
            adj[b] = set()
            pos[a] = V[members[a]].mean(axis=0)
            merged = True
        if not merged:
            break
    for nd, mem in enumerate(members):
        v2n[mem] = nd
    E = np.array(sorted({(min(a, b), max(a, b)) for a in range(k) for b in adj[a]}), dtype=np.int64).reshape(-1, 2)
    return compact(pos, E, v2n)


def join_pieces(nodes, edges):
    """Add the shortest Euclidean edge between pieces until the skeleton graph is connected."""
    k = len(nodes)
    E = [tuple(e) for e in edges.tolist()]
    while True:
        A = _adjacency(nodes, np.array(E, dtype=np.int64).reshape(-1, 2), k)
        n_comp, lab = connected_components(A, directed=False)
        if n_comp <= 1:
            break
        a_idx = np.flatnonzero(lab == lab[0])
        b_idx = np.flatnonzero(lab != lab[0])
        d = np.linalg.norm(nodes[a_idx][:, None, :] - nodes[b_idx][None, :, :], axis=2)
        ia, ib = np.unravel_index(int(np.argmin(d)), d.shape)
        E.append((int(a_idx[ia]), int(b_idx[ib])))
    return np.array(sorted({(min(a, b), max(a, b)) for a, b in E}), dtype=np.int64).reshape(-1, 2)


def _adjacency(nodes, edges, k):
    if len(edges) == 0:
        return sp.csr_matrix((k, k))
    w = np.linalg.norm(nodes[edges[:, 0]] - nodes[edges[:, 1]], axis=1)
    w = np.maximum(w, 1e-12 * max(float(np.ptp(nodes, axis=0).max()), 1e-300))
    return sp.csr_matrix((np.r_[w, w], (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
                         shape=(k, k))


def skeleton_distances(nodes, edges) -> np.ndarray:
    """``(k, k)`` shortest-path lengths along the skeleton edges (Euclidean edge lengths); inf between pieces."""
    return shortest_path(_adjacency(nodes, edges, len(nodes)), method="D", directed=False)


def smooth_chains(nodes, edges, *, iterations: int = 10, step: float = 0.5) -> np.ndarray:
    """Laplacian smoothing of the chain nodes (degree 2); leaves and junctions stay.

    ``p <- (1 - step) p + step * mean(neighbours)``, ``iterations`` times.
    Removes the zig-zag that re-centring on irregular vertex patches leaves
    along a limb, so that bone directions (and the SMACOF distances along
    the bones) follow the limb rather than the noise.
    """
    if not (0.0 <= step <= 1.0) or iterations < 0:
        raise ValueError(f"step must be in [0, 1] and iterations >= 0, got {step}, {iterations}")
    P = np.asarray(nodes, dtype=np.float64).copy()
    k = len(P)
    if len(edges) == 0 or iterations == 0:
        return P
    A = sp.csr_matrix((np.ones(2 * len(edges)), (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
                      shape=(k, k))
    deg = np.asarray(A.sum(axis=1)).ravel()
    chain = deg == 2
    for _ in range(iterations):
        M = (A @ P) / np.maximum(deg, 1)[:, None]
        P[chain] = (1.0 - step) * P[chain] + step * M[chain]
    return P


def straighten(nodes, edges, vertex_to_node) -> np.ndarray:
    """``(k, 3)``: the skeleton with every branch straightened along its first bone.

    A breadth-first tree is grown from the root, the junction (degree >= 3)
    that owns the most vertices (the node owning the most if there is no
    junction).  Leaving the root or a junction, a branch keeps the direction
    of its first bone; every later bone of the branch continues in that
    direction with its own length, so a bent limb becomes a straight one
    pointing where the limb leaves the body.  Bone lengths along the tree are
    kept exactly, the root does not move.  Non-tree bones (loops of a
    higher-genus skeleton) are not enforced.  A node of another piece than
    the root's keeps its position.
    """
    from collections import deque

    N = np.asarray(nodes, dtype=np.float64)
    k = len(N)
    E = np.asarray(edges, dtype=np.int64).reshape(-1, 2)
    P = N.copy()
    if k == 0 or len(E) == 0:
        return P
    deg = np.bincount(E.ravel(), minlength=k)
    owned = np.bincount(np.asarray(vertex_to_node, dtype=np.int64), minlength=k)
    cand = np.flatnonzero(deg >= 3)
    if len(cand) == 0:
        cand = np.arange(k)
    root = int(cand[np.argmax(owned[cand])])
    adj = [[] for _ in range(k)]
    for a, b in E.tolist():
        adj[a].append(b)
        adj[b].append(a)
    direction = np.zeros((k, 3))
    seen = np.zeros(k, dtype=bool)
    seen[root] = True
    queue = deque([root])
    while queue:
        p = queue.popleft()
        for c in adj[p]:
            if seen[c]:
                continue
            seen[c] = True
            bone = N[c] - N[p]
            length = float(np.linalg.norm(bone))
            if p == root or deg[p] >= 3:
                direction[c] = bone / length if length > 0 else direction[p]
            else:
                direction[c] = direction[p]
            P[c] = P[p] + length * direction[c]
            queue.append(c)
    return P
