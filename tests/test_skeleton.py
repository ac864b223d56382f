"""Curve skeleton by mesh contraction (canonforms.canon.skeleton): shapes with known skeletons, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import Mesh
from canonforms.canon.meshops import icosphere
from canonforms.canon.skeleton import collapse_to_skeleton, contract_mesh, curve_skeleton
from canonforms.canon.skeleton.graph import join_pieces, recentre, skeleton_distances, smooth_chains, straighten

from skeleton_shapes import capsule, star, star_directions


def _is_path(edges, k):
    deg = np.bincount(edges.ravel(), minlength=k)
    return len(edges) == k - 1 and deg.max() <= 2 and int((deg == 1).sum()) == 2


def test_capsule_skeleton_is_a_segment_along_its_axis():
    m = capsule(radius=1.0, half_length=3.0)
    sk = curve_skeleton(m)
    k = len(sk.nodes)
    assert k >= 5
    assert _is_path(sk.edges, k)
    # every node on the z axis (to 2% of the radius), the two ends near the poles' caps
    assert np.abs(sk.nodes[:, :2]).max() < 0.02
    assert sk.nodes[:, 2].min() < -3.0 and sk.nodes[:, 2].max() > 3.0
    # the vertex-to-node map covers every vertex and every node owns some
    assert sk.vertex_to_node.shape == (m.n_vertices,)
    assert np.all(np.bincount(sk.vertex_to_node, minlength=k) > 0)
    # consecutive nodes along the path are ordered in z: no back-tracking
    D = sk.distances()
    a = int(np.argmin(sk.nodes[:, 2]))
    order = np.argsort(D[a])
    assert np.all(np.diff(sk.nodes[order, 2]) > 0)


@pytest.mark.parametrize("n_arms", [3, 5])
def test_star_skeleton_has_one_junction_and_an_arm_per_branch(n_arms):
    m = star(n_arms, n_vertices=1200, grid=56)
    sk = curve_skeleton(m)
    deg = sk.degrees
    J = np.flatnonzero(deg >= 3)
    L = np.flatnonzero(deg == 1)
    assert len(J) == 1 and deg[J[0]] == n_arms
    assert len(L) == n_arms
    j = J[0]
    assert np.linalg.norm(sk.nodes[j]) < 0.2  # the junction at the ball's centre
    dirs = star_directions(n_arms)
    tips = sk.nodes[L] - sk.nodes[j]
    cos = (tips / np.linalg.norm(tips, axis=1, keepdims=True)) @ dirs.T
    # each branch is one arm: its leaf lies along exactly one arm direction, all arms covered
    assert np.all(cos.max(axis=1) > np.cos(np.radians(8)))
    assert sorted(np.argmax(cos, axis=1).tolist()) == list(range(n_arms))
    # the branch runs out to the arm's end (arm tip at 2.6 + 0.35 from the centre)
    assert np.all(np.linalg.norm(tips, axis=1) > 2.2)
    # the nodes of a branch lie inside its arm (radius 0.35), closer to its axis than to its surface
    D = sk.distances()
    for leaf, arm in zip(L, np.argmax(cos, axis=1)):
        branch = np.flatnonzero(D[leaf] < D[leaf, j] - 1.2)  # beyond the ball (radius 1) and its blend
        assert len(branch) >= 2
        p = sk.nodes[branch]
        off_axis = np.linalg.norm(p - np.outer(p @ dirs[arm], dirs[arm]), axis=1)
        assert off_axis.max() < 0.25 and np.median(off_axis) < 0.15


def test_contraction_shrinks_area_and_keeps_shape():
    V, F = icosphere(3)
    V = V * np.array([4.0, 1.0, 1.0])  # a cigar
    res = contract_mesh(V, F)
    assert res.vertices.shape == V.shape and np.all(np.isfinite(res.vertices))
    assert res.n_iter >= 1 and res.area_ratio < 0.05
    assert res.stop in ("area", "max_iter", "area_increase", "nonfinite")
    # contracted towards the long axis: small y/z spread, x extent kept for the most part
    assert np.abs(res.vertices[:, 1:]).max() < 0.25
    assert np.ptp(res.vertices[:, 0]) > 4.0


def test_contraction_rejects_bad_input():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="no face"):
        contract_mesh(np.vstack([V, [[5.0, 5.0, 5.0]]]), F)
    with pytest.raises(ValueError, match="NaN"):
        bad = V.copy()
        bad[0, 0] = np.nan
        contract_mesh(bad, F)
    with pytest.raises(ValueError, match="coincide"):
        contract_mesh(np.zeros_like(V), F)
    with pytest.raises(ValueError):
        contract_mesh(V, F[:, :2])


def test_curve_skeleton_rejects_bad_input():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="no face"):
        curve_skeleton(Mesh(np.vstack([V, [[3.0, 0.0, 0.0]]]), F))
    with pytest.raises(ValueError, match="simplify_to"):
        curve_skeleton(Mesh(V, F), simplify_to=2)
    with pytest.raises(TypeError):
        curve_skeleton((V, F))


def test_surgery_leaves_no_triangle_and_a_consistent_map():
    V, F = icosphere(2)
    V = V * np.array([3.0, 1.0, 1.0])
    P = contract_mesh(V, F).vertices
    nodes, edges, v2n = collapse_to_skeleton(P, F)
    k = len(nodes)
    assert v2n.shape == (len(V),) and v2n.min() >= 0 and v2n.max() < k
    # each surviving vertex maps to itself
    assert np.array_equal(v2n[nodes], np.arange(k))
    # no three nodes pairwise joined (no triangle left)
    adj = [set() for _ in range(k)]
    for a, b in edges.tolist():
        adj[a].add(b)
        adj[b].add(a)
    for a, b in edges.tolist():
        assert not (adj[a] & adj[b])
    with pytest.raises(ValueError):
        collapse_to_skeleton(P, F, w_shape=0.0, w_sample=0.0)


def test_two_pieces_are_joined_by_their_shortest_edge():
    a = capsule(half_length=1.5, n_around=16)
    b_v = a.vertices + np.array([6.0, 0.0, 0.0])
    m = Mesh(np.vstack([a.vertices, b_v]), np.vstack([a.faces, a.faces + a.n_vertices]))
    sk = curve_skeleton(m)
    D = sk.distances()
    assert np.all(np.isfinite(D))
    # one edge crosses between the two axes (x = 0 and x = 6), the rest stay on their axis
    side = sk.nodes[:, 0] > 3.0
    crossing = side[sk.edges[:, 0]] != side[sk.edges[:, 1]]
    assert crossing.sum() == 1


def test_graph_helpers():
    V = np.array([[0.0, 0, 0], [2.0, 0, 0], [10.0, 0, 0], [12.0, 0, 0]])
    assert np.allclose(recentre(V, np.array([0, 0, 1, 1]), 2), [[1.0, 0, 0], [11.0, 0, 0]])
    nodes = np.array([[0.0, 0, 0], [1.0, 1.0, 0], [2.0, 0, 0]])
    E = np.array([[0, 1], [1, 2]])
    sm = smooth_chains(nodes, E, iterations=50)
    assert np.allclose(sm[[0, 2]], nodes[[0, 2]]) and abs(sm[1, 1]) < 1e-6
    Ej = join_pieces(np.array([[0.0, 0, 0], [1.0, 0, 0], [5.0, 0, 0]]), np.array([[0, 1]]))
    assert Ej.tolist() == [[0, 1], [1, 2]]
    D = skeleton_distances(np.array([[0.0, 0, 0], [3.0, 4.0, 0], [3.0, 4.0, 2.0]]), np.array([[0, 1], [1, 2]]))
    assert np.isclose(D[0, 2], 7.0)


def test_straighten_keeps_bone_lengths_and_first_bone_directions():
    # a junction (0, owning the most vertices) with a bent arm 0-1-2-3 and a straight arm 0-4 and a leg 0-5
    nodes = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0], [0.0, 1.0, 0], [0.0, 0, 2.0], [0.0, -1.0, 0]])
    E = np.array([[0, 1], [1, 2], [2, 3], [0, 4], [0, 5]])
    v2n = np.array([0, 0, 0, 1, 2, 3, 4, 5])
    P = straighten(nodes, E, v2n)
    assert np.allclose(P[0], nodes[0]) and np.allclose(P[[4, 5]], nodes[[4, 5]])
    assert np.allclose(P[1:4], [[1.0, 0, 0], [2.0, 0, 0], [3.0, 0, 0]])
    L = lambda X: np.linalg.norm(X[E[:, 0]] - X[E[:, 1]], axis=1)  # noqa: E731
    assert np.allclose(L(P), L(nodes))
