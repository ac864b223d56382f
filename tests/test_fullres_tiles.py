"""The device-resident all-pairs matrix in row tiles: same distances and canonical forms as one
matrix, tile boundaries, the device memory plan, the 32-bit limits."""

import numpy as np
import pytest

from canonforms.canon import GeodesicSolver
from canonforms.canon.mds import classical_scaling, smacof
from canonforms.canon.memory import MemoryPlanError, plan_device_tiles
from canonforms.kernels.geodesic import GeodesicTuning
from canonforms.kernels.tiles import MAX_TILE_ELEMENTS, DeviceDistances, tile_layout

from conftest import needs_warp_cpu
from meshes import bent_tube

GIB = 2 ** 30


@pytest.fixture(scope="module")
def tube():
    m = bent_tube(70, rings=30, seg=10)  # 302 vertices: tile_rows=7 leaves a last tile of one row
    V, F = m.vertices, m.faces
    assert len(V) == 302
    return V, F


def _tiles(V, F, device, tile_rows, **kw):
    s = GeodesicSolver(V, F, device=device, tuning=GeodesicTuning(tile_rows=tile_rows), **kw)
    return s.all_pairs(dtype=np.float32, out="device")


def _close(a, b, device, rtol=2e-6):
    """Bit-equal on the Warp CPU (``march`` is deterministic); on a GPU the sweep schedules race on
    their halos, so two propagations agree to float32-rounding-sized steps."""
    if device == "cpu":
        np.testing.assert_array_equal(a, b)
    else:
        np.testing.assert_allclose(a, b, rtol=0, atol=rtol * float(np.abs(b).max()) * 10)


def test_tiled_distances_equal_one_matrix(device, tube):
    V, F = tube
    if device.startswith("opencl"):
        with pytest.raises(ValueError, match="Warp device"):
            GeodesicSolver(V, F, device=device).all_pairs(dtype=np.float32, out="device")
        return
    D0 = GeodesicSolver(V, F, device=device).all_pairs(dtype=np.float32)
    for tr in (7, 64, None):
        T = _tiles(V, F, device, tr)
        assert isinstance(T, DeviceDistances) and T.n == 302 and T.nbytes == 4 * 302 * 302
        assert len(T.tiles) == {7: 44, 64: 5, None: 1}[tr]
        _close(T.to_numpy(), D0, device)
        assert T.to_numpy(np.float64).dtype == np.float64
    # batches smaller than a tile (the propagation scratch of one batch at a time)
    T = _tiles(V, F, device, 64, batch_size=10)
    _close(T.to_numpy(), D0, device)


def test_tile_boundaries(device, tube):
    if device.startswith("opencl"):
        pytest.skip("device tiles are Warp arrays")
    V, F = tube
    T = _tiles(V, F, device, 7)
    assert list(T.row_starts[:3]) == [0, 7, 14] and T.row_starts[-2] == 301 and T.row_starts[-1] == 302
    assert [t.shape[0] for t in T.tiles[-2:]] == [7, 1]
    D = T.to_numpy()
    # symmetrised across every tile pair, exactly, with a zero diagonal
    np.testing.assert_array_equal(D, D.T)
    np.testing.assert_array_equal(np.diag(D), 0.0)
    assert T.check() == (0, 0.0)
    # rows either side of a boundary and of the ragged last tile, read through the device gather
    i = np.array([6, 7, 300, 301, 301, 0, 294])
    j = np.array([7, 6, 301, 300, 0, 301, 293])
    np.testing.assert_array_equal(T.take(i, j), D[i, j].astype(np.float64))
    # the tiled product equals the one-matrix product row for row (the same kernel a tile)
    from canonforms.kernels.dense import DeviceMatrix

    X = np.random.default_rng(0).standard_normal((302, 5))
    for sq in (False, True):
        ref = DeviceMatrix(D, device=device).matmul(X, squared=sq)
        np.testing.assert_array_equal(T.matmul(X, squared=sq), ref)
    np.testing.assert_allclose(T.matmul(X, squared=True), (D.astype(np.float64) ** 2) @ X,
                               rtol=0, atol=2e-6 * float(((D.astype(np.float64) ** 2) @ np.abs(X)).max()))


def test_tile_layout_limits():
    np.testing.assert_array_equal(tile_layout(302, 7)[-3:], [294, 301, 302])
    starts = tile_layout(60_000)
    assert len(starts) == 3 and np.all(np.diff(starts) * 60_000 <= MAX_TILE_ELEMENTS)
    assert len(tile_layout(46_340)) == 2  # one tile up to n = 46,340
    with pytest.raises(ValueError, match="32-bit"):
        tile_layout(60_000, 40_000)
    with pytest.raises(ValueError, match="positive"):
        tile_layout(10, 0)


def test_classic_mds_tiled_equals_untiled(device, tube):
    if device.startswith("opencl"):
        pytest.skip("device tiles are Warp arrays")
    V, F = tube
    T = _tiles(V, F, device, 7)
    D = T.to_numpy()
    X1 = classical_scaling(T, 3)
    X0 = classical_scaling(D, 3, device=device, solver="subspace")
    np.testing.assert_allclose(X1, X0, rtol=0, atol=1e-9 * np.abs(X0).max())
    # and the host eigensolver agrees to the subspace tolerance (same canonical form)
    Xh = classical_scaling(D.astype(np.float64), 3)
    np.testing.assert_allclose(np.abs(X1), np.abs(Xh), rtol=0, atol=1e-3 * np.abs(Xh).max())
    if device == "cpu":
        # tiled geodesics + tiled scaling against one matrix end to end: bit for bit
        D1 = GeodesicSolver(V, F, device="cpu").all_pairs(dtype=np.float32)
        np.testing.assert_array_equal(classical_scaling(D1, 3, device="cpu", solver="subspace"), X1)


def test_ls_mds_tiled_equals_untiled(device, tube):
    if device.startswith("opencl"):
        pytest.skip("device tiles are Warp arrays")
    V, F = tube
    T = _tiles(V, F, device, 7)
    D = T.to_numpy()
    X0 = classical_scaling(T, 3)
    r1 = smacof(T, init=X0, max_iter=25, rtol=0.0)
    r0 = smacof(D, init=X0, max_iter=25, rtol=0.0, device=device)
    assert r1.n_iter_ == r0.n_iter_ == 25
    np.testing.assert_allclose(r1.embedding_, r0.embedding_, rtol=0, atol=1e-6 * np.abs(r0.embedding_).max())
    np.testing.assert_allclose(r1.history_, r0.history_, rtol=1e-6)
    # the classical start runs on the tiles when init="classical"
    r2 = smacof(T, init="classical", max_iter=5)
    np.testing.assert_allclose(r2.history_[0], smacof(T, init=X0, max_iter=0).history_[0], rtol=1e-6)


@needs_warp_cpu
def test_nonmetric_tiled_equals_untiled(tube):
    V, F = tube
    T = _tiles(V, F, "cpu", 7)
    D = T.to_numpy()
    X0 = classical_scaling(T, 3)
    r1 = smacof(T, metric=False, init=X0, max_iter=5)
    r0 = smacof(D, metric=False, init=X0, max_iter=5, device="cpu")
    np.testing.assert_array_equal(r1.embedding_, r0.embedding_)


def test_nonmetric_refuses_pairs_beyond_32_bits():
    from canonforms.kernels.smacof import SortedPairs

    big = np.broadcast_to(np.float32(1.0), (70_000, 70_000))  # a view: nothing allocated
    with pytest.raises(ValueError, match=r"65,536.*simplify.*ls_mds.*accelerated_mds"):
        SortedPairs(big)


def test_device_plan_refuses_and_accepts(tube):
    # a fake free-memory figure, passed in: 60k needs 13.4 GiB of float32 tiles
    no = plan_device_tiles(60_000, device="cpu", consumer="classical", host_free=8 * GIB)
    assert not no.fits and no.batch_rows == 0
    with pytest.raises(MemoryPlanError, match=r"n = 60,000.*simplify_to="):
        no.check()
    ok = plan_device_tiles(20_000, device="cpu", consumer="smacof", host_free=8 * GIB).check()
    assert ok.tile_rows == 20_000 and ok.batch_rows >= 1
    assert 4 * 20_000 ** 2 < ok.host_bytes <= 0.9 * 8 * GIB
    # just above the matrix: a small batch, sized from what is left
    n = 20_000
    free = int((4 * n * n + 12 * 100 * n) / 0.9) + 1
    tight = plan_device_tiles(n, device="cpu", host_free=free, scratch_budget=1 << 40)
    assert tight.fits and tight.batch_rows == 100
    # the largest n offered fits
    m = no.largest_n()
    assert plan_device_tiles(m, device="cpu", host_free=8 * GIB).fits
    nm = plan_device_tiles(20_000, device="cpu", consumer="smacof_nonmetric", host_free=8 * GIB)
    assert not nm.fits and "sorted pairs" in str(nm.explain())


def test_solver_checks_the_tile_plan_first(device, tube):
    """A fake free-memory figure (host on the Warp CPU, device on a GPU), passed in."""
    if device.startswith("opencl"):
        pytest.skip("device tiles are Warp arrays")
    V, F = tube
    s = GeodesicSolver(V, F, device=device)
    small = 302 * 302 * 4  # the matrix alone: no room for a batch
    with pytest.raises(MemoryPlanError, match="no room for a propagation batch"):
        s.all_pairs(dtype=np.float32, out="device", plan={"host_free": small, "device_free": small})
    T = s.all_pairs(dtype=np.float32, out="device", plan={"host_free": 64 * 2 ** 20, "device_free": 64 * 2 ** 20})
    assert T.n == 302 and T.device.name == s.device.name
    with pytest.raises(ValueError, match="float32"):
        s.all_pairs(out="device")


def test_mds_rows_on_cuda_read_the_tiles(device, tube):
    """On CUDA the LS and non-metric rows keep D on the device as tiles: the same forms as SMACOF
    of the host matrix (up to the GPU geodesics' rounding and a rigid motion)."""
    if not device.startswith("cuda"):
        pytest.skip("the MDS rows keep D on the device as tiles only on CUDA")
    from canonforms.canon import Mesh, canonical_form, geodesic_distances
    from test_mds import _procrustes_residual

    V, F = tube
    m = Mesh(V, F)
    Dh = geodesic_distances(V, F, device=device)
    X0 = classical_scaling(Dh, 3, device=device, solver="subspace")
    ref = smacof(Dh, init=X0, max_iter=20, rtol=0.0, device=device).embedding_
    X = canonical_form(m, "ls_mds", device=device, max_iter=20, rtol=0.0).vertices
    assert _procrustes_residual(ref, X) < 1e-3 * np.abs(ref).max()
    Xn = canonical_form(m, "nonmetric_mds", device=device, max_iter=10).vertices
    assert np.isfinite(Xn).all() and Xn.std(axis=0).min() > 0
