"""Normalisation and pose normalisation (PCA, rectilinearity, the CM-BOF choice between them)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from canonforms.canon import Mesh
from canonforms.retrieval.pose import (
    Pose,
    normalise,
    pca_rotation,
    pose_normalise,
    projected_area,
    rectilinearity,
    rectilinearity_rotation,
    surface_centroid,
    surface_moments,
    view_coverage,
)
from meshes import bumpy


def _ico(sub=3):
    ico = trimesh.creation.icosphere(sub)
    return np.asarray(ico.vertices), np.asarray(ico.faces)


def _box(dims=(1.0, 0.6, 0.3)):
    b = trimesh.creation.box(dims)
    # subdivide so that the box is not 12 triangles only (still exactly a box)
    V, F = trimesh.remesh.subdivide(b.vertices, b.faces)
    V, F = trimesh.remesh.subdivide(V, F)
    return np.asarray(V), np.asarray(F)


def _monte_carlo_surface(V, F, n, rng):
    A = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    f = rng.choice(len(F), size=n, p=A / A.sum())
    u = rng.random((n, 2))
    flip = u.sum(1) > 1
    u[flip] = 1 - u[flip]
    a, b, c = V[F[f, 0]], V[F[f, 1]], V[F[f, 2]]
    return a + u[:, :1] * (b - a) + u[:, 1:] * (c - a)


def test_surface_moments_match_monte_carlo(rng):
    m = bumpy(3, sub=2)
    V = m.V + [0.3, -0.2, 0.1]
    X = _monte_carlo_surface(V, m.F, 400_000, rng)
    np.testing.assert_allclose(surface_centroid(V, m.F), X.mean(0), atol=3e-3)
    C, m3 = surface_moments(V, m.F)
    np.testing.assert_allclose(C, X.T @ X / len(X), atol=5e-3)
    e = np.array([[0.6, 0.8, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(m3(e), ((X @ e.T) ** 3).mean(0), rtol=2e-2, atol=5e-3)


def test_unit_sphere_moments_analytic():
    V, F = _ico(5)  # inscribed polyhedron: second moment slightly below 1/3
    C, _ = surface_moments(V, F)
    np.testing.assert_allclose(C, np.eye(3) / 3, atol=2e-3)
    np.testing.assert_allclose(surface_centroid(V, F), 0, atol=1e-12)


def test_normalise_centroid_and_radius():
    m = bumpy(1)
    moved = Mesh(3.7 * m.V + [5, -2, 1], m.F)
    out, c, s = normalise(moved)
    np.testing.assert_allclose(surface_centroid(out.V, out.F), 0, atol=1e-12)
    assert abs(np.linalg.norm(out.V, axis=1).max() - 1) < 1e-12
    np.testing.assert_allclose(out.V, s * (moved.V - c))
    # area-weighted, not the vertex mean: refine one half of a sphere only
    V, F = _ico(2)
    keep = V[F].mean(1)[:, 0] > 0
    Vs, Fs = trimesh.remesh.subdivide(V, F, face_index=np.nonzero(keep)[0])
    np.testing.assert_allclose(surface_centroid(Vs, Fs), 0, atol=1e-12)
    assert Vs.mean(0)[0] > 0.05


def test_pca_axes_of_ellipsoid(rng):
    V, F = _ico(4)
    R0 = Rotation.random(random_state=11).as_matrix()
    X = (V * [3.0, 2.0, 1.0]) @ R0.T  # principal axes are the rows of R0... columns in world
    R = pca_rotation(X, F)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    # the new x, y, z axes are the ellipsoid's 3-, 2-, 1-axes (up to sign)
    np.testing.assert_allclose(np.abs(R @ R0), np.eye(3), atol=1e-6)


def test_pca_signs_from_third_moment():
    m = bumpy(4)
    X = normalise(m)[0].V
    R = pca_rotation(X, m.F)
    _, m3 = surface_moments(X, m.F)
    assert np.all(m3(R[:2]) > 0), "first two axes point to the heavier third moment"
    np.testing.assert_allclose(R[2], np.cross(R[0], R[1]), atol=1e-12)


@pytest.mark.parametrize("method", ["pca", "rectilinearity", "auto"])
def test_pose_is_invariant_to_rigid_motion_and_scale(method):
    m = bumpy(2)
    Q = Rotation.random(random_state=5).as_matrix()
    moved = Mesh(2.5 * m.V @ Q.T + [3, -1, 2], m.F)
    a, pa = pose_normalise(m, method=method, resolution=48)
    b, pb = pose_normalise(moved, method=method, resolution=48)
    assert isinstance(pa, Pose) and pa.method == pb.method
    np.testing.assert_allclose(a.V, b.V, atol=1e-6)
    np.testing.assert_allclose(pb.apply(moved.V), b.V, atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(pb.rotation), 1.0, atol=1e-12)
    assert abs(np.linalg.norm(b.V, axis=1).max() - 1) < 1e-12


def test_rectilinearity_pose_moves_by_rounding_when_the_shape_does():
    # an insect-like synthetic model whose smoothed polish meets indefinite, near-singular Hessians:
    # plain Newton steps there made a 1e-13 change of the vertices move the pose by about 1e-2
    from canonforms.retrieval.synthetic import generate_model

    m = generate_model("insect", 1, 0, remesh=True, cache=False)
    R = []
    for d in range(3):
        rng = np.random.default_rng(d)
        X = normalise(m.with_vertices(m.V * (1 + 1e-13 * rng.standard_normal(m.V.shape))))[0]
        R.append(rectilinearity_rotation(X.V, X.F, start=pca_rotation(X.V, X.F), scorer="numpy"))
    assert max(np.abs(R[0] - r).max() for r in R[1:]) < 1e-8


@pytest.mark.parametrize("method, atol", [("pca", 1e-9), ("rectilinearity", 1e-5)])
def test_pose_of_mirror_is_mirrored(method, atol):
    m = bumpy(6)
    mir = Mesh(m.V * [-1, 1, 1], m.F[:, ::-1])
    a, _ = pose_normalise(m, method=method)
    b, _ = pose_normalise(mir, method=method)
    np.testing.assert_allclose(b.V, a.V * [1, 1, -1], atol=atol)


def test_rectilinearity_aligns_a_rotated_box():
    V, F = _box()
    R0 = Rotation.random(random_state=3).as_matrix()
    X = V @ R0.T
    assert rectilinearity(X, F) < 0.9
    R = rectilinearity_rotation(X, F, random_state=0)
    M = R @ R0  # maps box frame to result frame: must be a signed permutation
    np.testing.assert_allclose(np.abs(M).max(axis=1), 1.0, atol=1e-5)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    assert rectilinearity(X, F, R) == pytest.approx(1.0, abs=1e-6)
    area = 0.5 * np.linalg.norm(np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]), axis=1).sum()
    assert projected_area(X, F, R) == pytest.approx(area, rel=1e-6)
    # global stage on a subset of the faces, polished on all: the same optimum
    R_sub = rectilinearity_rotation(X, F, random_state=0, max_faces=50)
    np.testing.assert_allclose(R_sub, R, atol=1e-5)
    # already aligned: left as it is (closest equivalent minimiser to the identity)
    np.testing.assert_allclose(rectilinearity_rotation(V, F), np.eye(3), atol=1e-5)


def test_projected_area_batch_and_bounds(rng):
    m = bumpy(0, sub=2)
    Rs = Rotation.random(7, random_state=1).as_matrix()
    batch = projected_area(m.V, m.F, Rs)
    np.testing.assert_allclose(batch, [projected_area(m.V, m.F, R) for R in Rs], rtol=1e-12)
    assert np.all((batch >= m.area) & (batch <= np.sqrt(3) * m.area))
    assert 0 <= rectilinearity(m.V, m.F) <= 1


def test_auto_keeps_lower_coverage():
    m = bumpy(8)
    posed, pose = pose_normalise(m, method="auto", resolution=48)
    assert set(pose.coverage) == {"pca", "rectilinearity"}
    best = min(pose.coverage.values())
    assert pose.coverage[pose.method] == best
    assert view_coverage(posed.V, posed.F, resolution=48) == best


def test_view_coverage_of_a_box_counts_pixels():
    V, F = _box((1.0, 1.0, 1.0))
    V = V * 2 / np.sqrt(3)  # half-side 1/sqrt(3): corners on the unit sphere
    res = 60
    # each principal view shows the square |x|, |y| < 1/sqrt(3): count the pixel centres inside
    x = -1 + (np.arange(res) + 0.5) * 2 / res
    n = int(np.count_nonzero(np.abs(x) < 1 / np.sqrt(3)))
    assert view_coverage(V, F, resolution=res) == 3 * n * n


def test_bad_input():
    with pytest.raises(ValueError, match="Mesh"):
        normalise(np.zeros((3, 3)))
    m = Mesh(np.zeros((3, 3)), [[0, 1, 2]])
    with pytest.raises(ValueError, match="one point"):
        normalise(m)
    with pytest.raises(ValueError, match="pose method"):
        pose_normalise(bumpy(0, sub=1), method="svd")
    with pytest.raises(ValueError, match="faces"):
        pca_rotation(np.zeros((4, 3)), np.zeros((0, 3), int))
    with pytest.raises(ValueError, match="rotation"):
        V, F = _box()
        rectilinearity_rotation(V, F, start=np.diag([1.0, 1.0, -1.0]))


def test_batched_view_coverage_matches_single_renders():
    m = bumpy(9)
    X = normalise(m)[0].V
    Rs = Rotation.random(4, random_state=2).as_matrix()
    batch = view_coverage(X, m.F, resolution=48, rotations=Rs)
    single = np.array([view_coverage(X @ R.T, m.F, resolution=48) for R in Rs])
    assert batch.shape == (4,) and batch.dtype == np.int64
    # the same images up to float32 rounding of the projection (silhouette pixels)
    np.testing.assert_allclose(batch, single, rtol=5e-3, atol=2)
    with pytest.raises(ValueError, match="rotations"):
        view_coverage(X, m.F, rotations=np.eye(3))


def test_rectilinearity_search_is_not_worse_than_dense_sampling():
    """The coarse-to-fine search reaches a lower projected area than 20k random rotations."""
    m = bumpy(10, sub=2)
    X = normalise(m)[0].V
    R = rectilinearity_rotation(X, m.F, start=pca_rotation(X, m.F))
    dense = projected_area(X, m.F, Rotation.random(20000, random_state=0).as_matrix())
    assert projected_area(X, m.F, R) <= dense.min()
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
