"""Connectivity surgery: collapse a contracted mesh into a 1-D skeleton (Au et al. 2008, section 4.1).

The contracted mesh is treated as a simplicial complex (vertices, edges,
faces).  Half-edge collapses ``i -> j`` (vertex ``i`` disappears into ``j``,
``j`` keeps its position) are applied greedily by increasing cost until no
face remains; an edge is a candidate only while it is a side of some face,
so edges whose faces have all gone survive as skeleton edges.

Cost of ``i -> j``: ``w_shape F_a + w_sample F_b``.

* Shape cost ``F_a = F_i(p_j) + F_j(p_j)`` with ``F_v(p) = p~^T Q_v p~`` the
  sum of squared distances from ``p`` to the lines of the edges ``v`` had
  in the contracted mesh (``Q_v = sum_k K_vk^T K_vk``, ``K_vk = [[a]_x | -a x
  p_v]`` for the unit edge direction ``a``); after a collapse
  ``Q_j <- Q_j + Q_i``, so a node carries the line quadrics of everything
  it absorbed and resists moving off their common line.
* Sampling cost ``F_b = |p_i - p_j| sum_{k in N(i)} |p_i - p_k|``: penalises
  long collapses, keeping the nodes evenly spaced.

The public MATLAB code of Pickup et al. weighs both by 1 (Au et al. and
other re-implementations use ``w_sample = 0.1``).

Data structures: adjacency and vertex-face incidence as Python sets, the
quadrics as 10-tuples of floats, the candidate half-edges in one binary heap
with lazy invalidation (an entry is live while its cost equals the edge's
current cost in a dictionary).  A collapse re-prices only the half-edges
whose cost it changed: all out of ``j``, all out of ``i``'s former
neighbours (their sampling sums changed) and ``k -> j`` for ``j``'s other
neighbours (``Q_j`` changed).  Cost ``O(n log n)`` for ``n`` vertices of
bounded valence.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

__all__ = ["collapse_to_skeleton", "edge_line_quadrics"]


def edge_line_quadrics(P: np.ndarray, E: np.ndarray) -> np.ndarray:
    """``(n, 4, 4)`` sum over the edges at each vertex of the line quadrics ``K^T K``.

    ``P`` (n, 3) positions, ``E`` (e, 2) undirected edges; zero-length edges
    contribute nothing.
    """
    n = len(P)
    Q = np.zeros((n, 4, 4))
    for a_end, b_end in ((0, 1), (1, 0)):
        i, j = E[:, a_end], E[:, b_end]
        d = P[j] - P[i]
        ln = np.linalg.norm(d, axis=1)
        ok = ln > 0
        a = np.zeros_like(d)
        a[ok] = d[ok] / ln[ok, None]
        b = np.cross(a, P[i])
        K = np.zeros((len(E), 3, 4))
        K[:, 0, 1], K[:, 0, 2] = -a[:, 2], a[:, 1]
        K[:, 1, 0], K[:, 1, 2] = a[:, 2], -a[:, 0]
        K[:, 2, 0], K[:, 2, 1] = -a[:, 1], a[:, 0]
        K[:, :, 3] = -b
        np.add.at(Q, i, np.einsum("eki,ekj->eij", K, K))
    return Q


_IDX = [(0, 0), (0, 1), (0, 2), (0, 3), (1, 1), (1, 2), (1, 3), (2, 2), (2, 3), (3, 3)]


def collapse_to_skeleton(P, F, *, w_shape: float = 1.0, w_sample: float = 1.0):
    """Collapse the complex ``(P, F)`` until no face remains.

    Parameters
    ----------
    P : (n, 3) float array
        Contracted vertex positions.
    F : (m, 3) int array
        Faces (the input mesh's connectivity).
    w_shape, w_sample : float
        Weights of the shape and sampling costs (non-negative, not both 0).

    Returns
    -------
    nodes : (k,) int64
        The surviving vertices (skeleton nodes, in increasing order).
    edges : (e, 2) int64
        Skeleton edges, as pairs of indices into ``nodes``; no duplicates or self-loops.
    vertex_to_node : (n,) int64
        For every input vertex, the index (into ``nodes``) of the node it was collapsed into.
    """
    if w_shape < 0 or w_sample < 0 or (w_shape == 0 and w_sample == 0):
        raise ValueError(f"w_shape and w_sample must be >= 0 and not both 0, got {w_shape}, {w_sample}")
    P = np.asarray(P, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = len(P)
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    E.sort(axis=1)
    E = np.unique(E, axis=0)
    E = E[E[:, 0] != E[:, 1]]
    Qa = edge_line_quadrics(P, E)
    Q = [tuple(float(q[r, c]) for r, c in _IDX) for q in Qa]
    pos = [tuple(p) for p in P.tolist()]
    nbr = [set() for _ in range(n)]
    for a, b in E.tolist():
        nbr[a].add(b)
        nbr[b].add(a)
    faces = [tuple(f) for f in F.tolist()]
    vfaces = [set() for _ in range(n)]
    n_faces = 0
    for fi, f in enumerate(faces):
        if f[0] == f[1] or f[1] == f[2] or f[0] == f[2]:
            faces[fi] = None
            continue
        n_faces += 1
        for v in f:
            vfaces[v].add(fi)

    sqrt = math.sqrt
    push = heapq.heappush

    def dist(a, b):
        pa, pb = pos[a], pos[b]
        dx, dy, dz = pa[0] - pb[0], pa[1] - pb[1], pa[2] - pb[2]
        return sqrt(dx * dx + dy * dy + dz * dz)

    def quad(q, p):
        q0, q1, q2, q3, q4, q5, q6, q7, q8, q9 = q
        x, y, z = p
        return (q0 * x * x + q4 * y * y + q7 * z * z + q9
                + 2.0 * (q1 * x * y + q2 * x * z + q5 * y * z + q3 * x + q6 * y + q8 * z))

    S = [sum(dist(v, k) for k in nbr[v]) for v in range(n)]
    # G[v] = F_v(p_v): the second half of every shape cost into v, refreshed when Q_v changes
    G = [quad(Q[v], pos[v]) for v in range(n)]
    cost = {}
    heap = []

    def price(i, j):
        if vfaces[i].isdisjoint(vfaces[j]):
            cost.pop((i, j), None)
            return
        pj = pos[j]
        fa = quad(Q[i], pj) + G[j]
        c = w_shape * (fa if fa > 0.0 else 0.0) + w_sample * dist(i, j) * S[i]
        cost[(i, j)] = c
        push(heap, (c, i, j))

    for a, b in E.tolist():
        price(a, b)
        price(b, a)

    owner = np.arange(n)
    alive = [True] * n
    while n_faces > 0 and heap:
        c, i, j = heapq.heappop(heap)
        if cost.get((i, j)) != c or not alive[i] or not alive[j]:
            continue
        # collapse i -> j
        for fi in list(vfaces[i]):
            f = faces[fi]
            if j in f:
                for v in f:
                    vfaces[v].discard(fi)
                faces[fi] = None
                n_faces -= 1
            else:
                faces[fi] = tuple(j if v == i else v for v in f)
                vfaces[j].add(fi)
        vfaces[i].clear()
        d_ij = dist(i, j)
        former = nbr[i] - {j}
        new_for_j = former - nbr[j]
        for k in nbr[i]:
            nbr[k].discard(i)
            cost.pop((k, i), None)
            cost.pop((i, k), None)
        for k in former:
            S[k] -= dist(k, i)
            if k in new_for_j:
                nbr[k].add(j)
                S[k] += dist(k, j)
        nbr[j].discard(i)
        S[j] -= d_ij
        for k in new_for_j:
            nbr[j].add(k)
            S[j] += dist(j, k)
        nbr[i] = set()
        Q[j] = tuple(a + b for a, b in zip(Q[j], Q[i]))
        G[j] = quad(Q[j], pos[j])
        owner[i] = j
        alive[i] = False
        for k in nbr[j]:
            price(j, k)
            if k in former:
                for l in nbr[k]:
                    price(k, l)
            else:
                price(k, j)

    # follow the collapse chains to the surviving vertex
    while True:
        nxt = owner[owner]
        if np.array_equal(nxt, owner):
            break
        owner = nxt
    nodes = np.flatnonzero(np.asarray(alive))
    index = np.full(n, -1, dtype=np.int64)
    index[nodes] = np.arange(len(nodes))
    pairs = {(min(a, b), max(a, b)) for a in nodes.tolist() for b in nbr[a]}
    edges = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
    edges = index[edges] if len(edges) else edges
    return nodes, edges, index[owner]
