"""Device projected-area scorer (kernels/pose.py, kernels/cl/pose.cl) against numpy ``_scores``."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from canonforms.canon import Mesh
from canonforms.retrieval import rectilinearity as pose_mod
from canonforms.retrieval.pose import pose_normalise
from canonforms.retrieval.rectilinearity import _scores, rectilinearity_rotation
from conftest import BACKENDS, needs_opencl

kp = pytest.importorskip("canonforms.kernels.pose")


def _normals(m, seed):
    """Area-weighted-normal-like vectors: random directions, lengths spread over two decades."""
    rng = np.random.default_rng(seed)
    N = rng.normal(size=(m, 3))
    N *= (10.0 ** rng.uniform(-2, 0, m))[:, None] / np.linalg.norm(N, axis=1, keepdims=True)
    return N.astype(np.float32)


def _rotations(k, seed):
    return Rotation.random(k, random_state=seed).as_matrix().reshape(k, 3, 3)


@pytest.mark.parametrize("m", [1, 255, 256, 257, 10_000])
@pytest.mark.parametrize("k", [1, 3, 512])
def test_scorer_matches_numpy(device, m, k):
    N = _normals(m, seed=m)
    R = _rotations(k, seed=k)
    got = kp.ProjectedAreaScorer(N, device).scores(R)
    assert got.shape == (k,) and got.dtype == np.float64
    ref = _scores(N, R)
    # numpy's broadcast branch (3 k > 48) rounds exactly like the kernel: only the float64 sum order differs;
    # its BLAS branch (few rotations) may fuse the three products: float32 rounding of each projection
    np.testing.assert_allclose(got, ref, rtol=1e-12 if 3 * k > 48 else 1e-6, atol=0)
    # and against float64 arithmetic on the same float32 vectors and float32-rounded rotations
    ref64 = _scores(N.astype(np.float64), R.astype(np.float32).astype(np.float64))
    np.testing.assert_allclose(got, ref64, rtol=1e-6, atol=0)


@pytest.mark.parametrize("start,stop", [(0, 512), (0, 1024), (1024, 3047), (700, 701)])
def test_face_ranges(device, start, stop):
    N = _normals(3047, seed=7)
    R = _rotations(130, seed=3)
    sc = kp.ProjectedAreaScorer(N, device)
    np.testing.assert_allclose(sc.scores(R, start, stop), _scores(N[start:stop], R), rtol=1e-12)
    # a single (3, 3) rotation is one row
    np.testing.assert_allclose(sc.scores(R[5], start, stop), _scores(N[start:stop].astype(np.float64),
                                                                     R[5:6].astype(np.float32).astype(float)),
                               rtol=1e-6)


@needs_opencl
def test_opencl_double_float_accumulation():
    """The no-fp64 path (double-float pairs of floats), forced on an OpenCL device that has fp64."""
    ocl = [b for b in BACKENDS if b.startswith("opencl")]
    for m, k in ((1, 1), (257, 512), (100_000, 3)):
        N = _normals(m, seed=11)
        R = _rotations(k, seed=5)
        got = kp.ProjectedAreaScorer(N, ocl[0], fp64=False).scores(R)
        ref64 = _scores(N.astype(np.float64), R.astype(np.float32).astype(np.float64))
        np.testing.assert_allclose(got, ref64, rtol=1e-6)
        # same float32 projections as the fp64 kernel: the sums agree far below float32 rounding
        np.testing.assert_allclose(got, kp.ProjectedAreaScorer(N, ocl[0]).scores(R), rtol=1e-12)


def test_bad_input(device):
    N = _normals(10, seed=0)
    R = _rotations(4, seed=0)
    bad_N = N.copy()
    bad_N[3, 1] = np.nan
    for arg in (bad_N, N[:, :2], N[:0], N.ravel(), np.full((4, 3), 1e39), N.astype(complex)):
        with pytest.raises(ValueError, match="N "):  # 1e39 overflows float32
            kp.ProjectedAreaScorer(arg, device)
    sc = kp.ProjectedAreaScorer(N, device)
    bad_R = R.copy()
    bad_R[1, 2, 2] = np.inf
    for arg in (bad_R, R[:, :, :2], R[:0], R.ravel()):
        with pytest.raises(ValueError, match="R "):
            sc.scores(arg)
    for a, b in ((0, 0), (5, 3), (-1, 4), (0, 11)):
        with pytest.raises(ValueError, match="face range"):
            sc.scores(R, a, b)


def _uv_sphere(n_lat, n_lon):
    """A closed uv sphere in numpy (no trimesh: the GPU box lacks it), ``2 n_lon (n_lat - 1)`` faces."""
    th = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    V = np.c_[np.sin(T).ravel() * np.cos(P).ravel(), np.sin(T).ravel() * np.sin(P).ravel(), np.cos(T).ravel()]
    V = np.concatenate([[[0.0, 0.0, 1.0]], V, [[0.0, 0.0, -1.0]]])
    i, j = np.meshgrid(np.arange(n_lat - 2), np.arange(n_lon), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a, b = 1 + i * n_lon + j, 1 + i * n_lon + (j + 1) % n_lon
    c, d = a + n_lon, b + n_lon
    top = np.c_[np.zeros(n_lon, int), 1 + np.arange(n_lon), 1 + (np.arange(n_lon) + 1) % n_lon]
    ring = 1 + (n_lat - 2) * n_lon  # first vertex of the last ring
    bot = np.c_[np.full(n_lon, len(V) - 1), ring + (np.arange(n_lon) + 1) % n_lon, ring + np.arange(n_lon)]
    F = np.concatenate([top, np.c_[a, c, b], np.c_[b, c, d], bot])
    return V, F


def _blob(seed) -> Mesh:
    """An asymmetric bumpy ellipsoid (no symmetry, so no near-tied minimisers of the projected area)."""
    V, F = _uv_sphere(20, 32)
    rng = np.random.default_rng(seed)
    C = rng.normal(size=(5, 3))
    C /= np.linalg.norm(C, axis=1, keepdims=True)
    a = rng.uniform(0.25, 0.6, 5)
    r = 1 + (a * np.exp(-((V[:, None] - C[None]) ** 2).sum(-1) / (2 * 0.3**2))).sum(1)
    M = Rotation.random(random_state=seed).as_matrix()
    return Mesh((V * r[:, None] * [1.0, 0.8, 0.6]) @ M.T + rng.normal(size=3), F, name=f"blob{seed}")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pose_normalise_device_path_equals_numpy(device, seed):
    mesh = _blob(seed)  # 1216 faces (uv sphere 20 x 32): the 1024-face subset and the all-face ranking both run
    a, pa = pose_normalise(mesh, method="rectilinearity", scorer="numpy")
    b, pb = pose_normalise(mesh, method="rectilinearity", device=device, scorer="device")
    np.testing.assert_allclose(pb.rotation, pa.rotation, atol=1e-5)
    np.testing.assert_allclose(b.V, a.V, atol=1e-5)


def test_rectilinearity_all_faces_device_path(device):
    mesh = _blob(4)
    X = mesh.V - mesh.V.mean(0)
    Ra = rectilinearity_rotation(X, mesh.F, max_faces=None, n_samples=256, scorer="numpy")
    Rb = rectilinearity_rotation(X, mesh.F, max_faces=None, n_samples=256, device=device, scorer="device")
    np.testing.assert_allclose(Rb, Ra, atol=1e-5)


def test_scorer_choice():
    with pytest.raises(ValueError, match="scorer"):
        pose_normalise(_blob(0), scorer="gpu")
    with pytest.raises(ValueError, match="scorer"):
        rectilinearity_rotation(_blob(0).V, _blob(0).F, scorer="cuda")
    # the Warp CPU uses the kernel under "auto" (measured faster than numpy's broadcast products)
    assert pose_mod._use_device_scorer("cpu", "auto") is True
    assert pose_mod._use_device_scorer("cpu", "device") is True
    assert pose_mod._use_device_scorer("cuda:0" if _has_cuda() else "cpu", "numpy") is False
    # CUDA follows the tuning (the kernel by default)
    if _has_cuda():
        assert pose_mod._use_device_scorer("cuda:0", "auto") is True
        off = pose_mod.PoseTuning(device_scorer_on_cuda=False)
        assert pose_mod._use_device_scorer("cuda:0", "auto", off) is False
        assert pose_mod._use_device_scorer("cuda:0", "device", off) is True
    assert pose_mod._use_device_scorer("cpu", "auto", pose_mod.PoseTuning(device_scorer_on_cuda=False)) is True
    from canonforms.kernels.device import available_backends

    if any(b.startswith("opencl") for b in available_backends()):
        assert pose_mod._use_device_scorer("opencl:0", "auto") is True


def _has_cuda():
    from canonforms.kernels import available_backends

    return any(b.startswith("cuda") for b in available_backends())
