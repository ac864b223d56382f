"""Procrustes / Kabsch and the canonical-form quality measures (analytic cases)."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from canonforms.canon import Mesh
from canonforms.canon.meshops import icosphere
from canonforms.canon.procrustes import procrustes, procrustes_residual
from canonforms.canon.quality import edge_length_distortion, laplacian_detail_error, pose_residual


def _points(n=50, seed=0):
    return np.random.default_rng(seed).normal(size=(n, 3)) * [3.0, 2.0, 1.0]


def test_recovers_known_rotation_translation_and_scale():
    B = _points()
    R = Rotation.from_rotvec([0.3, -1.2, 0.7]).as_matrix()
    A = 2.5 * B @ R.T + [1.0, -2.0, 0.5]
    T = procrustes(A, B, scale=True)
    np.testing.assert_allclose(T.R, R, atol=1e-12)
    np.testing.assert_allclose(T.scale, 2.5, rtol=1e-12)
    np.testing.assert_allclose(T.apply(B), A, atol=1e-12)
    assert not T.is_reflection
    assert procrustes_residual(A, B, scale=True) < 1e-12


def test_reflection_only_when_allowed():
    B = _points(seed=1)
    M = np.diag([1.0, 1.0, -1.0]) @ Rotation.from_rotvec([0.1, 0.4, -0.2]).as_matrix()
    A = B @ M.T
    T = procrustes(A, B, reflection=True)
    assert T.is_reflection
    np.testing.assert_allclose(T.R, M, atol=1e-12)
    rigid = procrustes(A, B, reflection=False)
    assert abs(np.linalg.det(rigid.R) - 1.0) < 1e-12
    assert procrustes_residual(A, B) > 0.1  # a mirror image is not a rotation of an asymmetric set


def test_weights_and_bad_input():
    B = _points(seed=2)
    A = B.copy()
    A[:5] += 100.0  # outliers with zero weight do not move the fit
    w = np.ones(len(B))
    w[:5] = 0.0
    T = procrustes(A, B, weights=w)
    np.testing.assert_allclose(T.R, np.eye(3), atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        procrustes(A, B[:-1])
    with pytest.raises(ValueError, match="non-finite"):
        procrustes(np.full((3, 3), np.nan), B[:3])
    with pytest.raises(ValueError, match="weights"):
        procrustes(A, B, weights=-w)


def test_quality_measures_zero_for_similar_copies_and_positive_for_smoothing():
    V, F = icosphere(2)
    V = V * (1.0 + 0.1 * np.sin(5 * V[:, [0]]))  # some detail
    mesh = Mesh(V, F)
    R = Rotation.from_rotvec([0.5, 0.2, -0.3]).as_matrix()
    moved = 3.0 * V @ R.T + 1.0
    assert edge_length_distortion(mesh, moved)["mean"] < 1e-12
    assert laplacian_detail_error(mesh, moved) < 1e-12
    assert pose_residual(V, moved) < 1e-12
    smooth = V / np.linalg.norm(V, axis=1, keepdims=True)  # detail removed
    assert laplacian_detail_error(mesh, smooth) > 0.05
    assert edge_length_distortion(mesh, smooth)["mean"] > 0.01
    assert pose_residual(V, smooth) > 0.01
    with pytest.raises(ValueError, match="connectivity"):
        edge_length_distortion(mesh, V[:-1])
