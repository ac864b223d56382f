"""Yan et al. skeleton-driven simplex deformation (canonforms.canon.skeleton_deform)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from canonforms.canon.meshops import icosphere
from canonforms.canon.quality import edge_length_distortion, pose_residual
from canonforms.canon.skeleton import curve_skeleton
from canonforms.canon.skeleton_deform import (assign_faces_to_bones, bone_rotations, minimal_rotation,
                                              simplex_deform, skeleton_deform)

from skeleton_shapes import capsule


def test_identity_bone_rotations_return_the_input():
    m = capsule(half_length=2.0, n_around=16)
    sk = curve_skeleton(m)
    X = skeleton_deform(m.vertices, m.faces, sk.nodes, sk.nodes, sk.edges, sk.vertex_to_node)
    assert np.abs(X - m.vertices).max() < 1e-9
    R = np.broadcast_to(np.eye(3), (m.n_faces, 3, 3))
    assert np.abs(simplex_deform(m.vertices, m.faces, R) - m.vertices).max() < 1e-9


def test_one_rotation_for_all_faces_is_a_rigid_motion():
    V, F = icosphere(2)
    V = V * np.array([2.0, 1.0, 0.5])
    R = Rotation.from_euler("xyz", [0.4, -0.7, 1.1]).as_matrix()
    anchors = V @ R.T + np.array([1.0, 2.0, 3.0])
    X = simplex_deform(V, F, np.broadcast_to(R, (len(F), 3, 3)), anchors=anchors)
    assert np.abs(X - anchors).max() < 1e-9


def test_bending_a_capsule_keeps_its_triangles():
    m = capsule(half_length=3.0, n_around=16)
    sk = curve_skeleton(m)
    # bend the skeleton 60 degrees about the x axis at z = 0
    Q = sk.nodes.copy()
    top = Q[:, 2] > 0
    R = Rotation.from_euler("x", 60, degrees=True).as_matrix()
    Q[top] = Q[top] @ R.T
    X = skeleton_deform(m.vertices, m.faces, sk.nodes, Q, sk.edges, sk.vertex_to_node)
    assert np.all(np.isfinite(X))
    # the far end turned with its bones, the near end stayed (up to the least-squares spread)
    tip = m.vertices[:, 2] > 3.0
    base = m.vertices[:, 2] < -3.0
    carried = m.vertices[tip] @ R.T
    ref = pose_residual(m.vertices[tip], X[tip])  # the tip itself moves rigidly
    assert ref < 0.02
    d_tip = X[tip].mean(axis=0) - X[base].mean(axis=0)
    d_want = carried.mean(axis=0) - m.vertices[base].mean(axis=0)
    cosang = d_tip @ d_want / np.linalg.norm(d_tip) / np.linalg.norm(d_want)
    assert cosang > np.cos(np.radians(5))
    # away from the bend, edge lengths change little
    assert edge_length_distortion(m, X)["mean"] < 0.05


def test_minimal_rotation():
    rng = np.random.default_rng(3)
    for _ in range(5):
        u, v = rng.normal(size=3), rng.normal(size=3)
        R = minimal_rotation(u, v)
        assert np.allclose(R @ R.T, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
        assert np.allclose(R @ (u / np.linalg.norm(u)), v / np.linalg.norm(v))
        # no twist: the axis u x v is fixed
        w = np.cross(u, v)
        assert np.allclose(R @ w, w)
    u = np.array([0.0, 0.0, 2.0])
    R = minimal_rotation(u, -u)
    assert np.allclose(R @ u, -u) and np.isclose(np.linalg.det(R), 1.0)
    assert np.allclose(minimal_rotation(u, np.zeros(3)), np.eye(3))
    assert np.allclose(bone_rotations(np.eye(3), np.eye(3), [[0, 1], [1, 2]]), np.eye(3))


def test_faces_go_to_the_bone_on_their_side_of_the_bisecting_plane():
    # a node at the origin with bones along +x and +y; faces near each bone get that bone
    nodes = np.array([[0.0, 0, 0], [1.0, 0, 0], [0.0, 1.0, 0]])
    edges = np.array([[0, 1], [0, 2]])
    V = np.array([[0.9, 0.1, 0], [0.8, -0.1, 0], [0.9, 0.0, 0.1], [0.1, 0.9, 0], [-0.1, 0.8, 0], [0.0, 0.9, 0.1]])
    F = np.array([[0, 1, 2], [3, 4, 5]])
    fb = assign_faces_to_bones(V, F, nodes, edges, np.zeros(6, dtype=np.int64))
    assert fb.tolist() == [0, 1]
    with pytest.raises(ValueError, match="vertex_to_node"):
        assign_faces_to_bones(V, F, nodes, edges, np.zeros(5, dtype=np.int64))


def test_two_pieces_each_keep_their_place():
    V, F = icosphere(1)
    V2 = np.vstack([V, V + 5.0])
    F2 = np.vstack([F, F + len(V)])
    X = simplex_deform(V2, F2, np.broadcast_to(np.eye(3), (len(F2), 3, 3)))
    assert np.abs(X - V2).max() < 1e-9


def test_bad_input():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="face_rotations"):
        simplex_deform(V, F, np.eye(3)[None])
    with pytest.raises(ValueError, match="anchors"):
        simplex_deform(V, F, np.broadcast_to(np.eye(3), (len(F), 3, 3)), anchors=V[:3])
    with pytest.raises(ValueError, match="NaN"):
        nodes = np.array([[0.0, 0, 0], [1.0, 0, 0]])
        bad = nodes.copy()
        bad[1, 0] = np.nan
        skeleton_deform(V, F, nodes, bad, [[0, 1]], np.zeros(len(V), dtype=np.int64))
