"""Farthest-point sampling on geodesics (canon/sampling.py), checked by brute force on the full distance matrix."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from canonforms.canon.heat import HeatSolver
from canonforms.canon.sampling import farthest_point_sampling

from meshes import grid, icosphere


class CountingSolver:
    """Wraps a solver; records every ``distances`` call."""

    def __init__(self, inner):
        self.inner = inner
        self.calls = []

    def distances(self, sources):
        self.calls.append(np.asarray(sources).copy())
        return self.inner.distances(sources)


def brute_force_fps(Dfull, start, k):
    """Reference: greedy max-min on the precomputed (n, n) matrix ``Dfull[source, vertex]``."""
    idx = [start]
    for _ in range(k - 1):
        nearest = Dfull[idx].min(axis=0)
        nearest[idx] = -np.inf
        idx.append(int(np.argmax(nearest)))
    return np.array(idx)


@pytest.fixture(scope="module")
def sphere():
    V, F = icosphere(2)  # 162 vertices
    # random radii break the icosahedral symmetry, so exact ties are rare
    V = V * (1 + 0.05 * np.random.default_rng(0).random((len(V), 1)))
    hs = HeatSolver(V, F)
    # one solve per row, as FPS does: batched solves may differ in the last bit
    Dfull = np.concatenate([hs.distances([v]) for v in range(len(V))])
    return V, F, hs, Dfull


def test_first_sample_is_seeded_start(sphere):
    V, F, hs, _ = sphere
    for seed in (0, 1, 7):
        idx, _ = farthest_point_sampling(V, F, 3, seed=seed, solver=hs)
        assert idx[0] == np.random.default_rng(seed).integers(len(V))
    idx, _ = farthest_point_sampling(V, F, 3, start=41, solver=hs)
    assert idx[0] == 41


def test_each_sample_maximises_min_distance(sphere):
    V, F, hs, Dfull = sphere
    k = 20
    idx, D = farthest_point_sampling(V, F, k, seed=3, solver=hs)
    assert idx.dtype == np.int64 and idx.shape == (k,) and D.shape == (k, len(V))
    assert len(set(idx.tolist())) == k
    np.testing.assert_array_equal(idx, brute_force_fps(Dfull, int(idx[0]), k))
    for i in range(1, k):
        nearest = Dfull[idx[:i]].min(axis=0)
        nearest[idx[:i]] = -np.inf
        assert nearest[idx[i]] == nearest.max(), f"sample {i} is not the farthest"


def test_rows_are_solver_distances(sphere):
    V, F, hs, _ = sphere
    idx, D = farthest_point_sampling(V, F, 6, seed=5, solver=hs)
    np.testing.assert_allclose(D, hs.distances(idx), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(D[np.arange(6), idx], 0.0)


def test_deterministic_and_reuses_solver(sphere):
    V, F, hs, _ = sphere
    a = farthest_point_sampling(V, F, 8, seed=11, solver=hs)
    b = farthest_point_sampling(V, F, 8, seed=11, method="heat")  # builds its own solver
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_allclose(a[1], b[1], rtol=0, atol=1e-12)
    c = farthest_point_sampling(V, F, 8, seed=12, solver=hs)
    assert c[0][0] != a[0][0]
    counter = CountingSolver(hs)
    farthest_point_sampling(V, F, 5, seed=0, solver=counter)
    assert len(counter.calls) == 5, "one single-source solve per sample"


def test_k_equals_n_visits_every_vertex():
    V, F = grid(4, 3)
    idx, D = farthest_point_sampling(V, F, len(V), start=0, method="heat")
    assert sorted(idx.tolist()) == list(range(len(V)))
    # on a flat grid the second sample from a corner is the opposite corner
    assert idx[1] == len(V) - 1


def test_disconnected_each_component_first():
    V, F = icosphere(1)
    n = len(V)
    V3 = np.r_[V, V + [4.0, 0, 0], V + [0, 4.0, 0]]
    F3 = np.r_[F, F + n, F + 2 * n]
    idx, D = farthest_point_sampling(V3, F3, 5, start=n + 7, method="heat")
    comps = idx // n
    assert set(comps[:3].tolist()) == {0, 1, 2}, f"components of the first samples: {comps}"
    # inf is the farthest and ties go to the lowest index: vertex 0 then vertex 2n
    assert idx[1] == 0 and idx[2] == 2 * n
    assert np.isinf(D[0, :n]).all() and np.isfinite(D[0, n:2 * n]).all()


def test_bad_input(sphere):
    V, F, hs, _ = sphere
    with pytest.raises(ValueError, match="k must be in"):
        farthest_point_sampling(V, F, 0, solver=hs)
    with pytest.raises(ValueError, match="k must be in"):
        farthest_point_sampling(V, F, len(V) + 1, solver=hs)
    with pytest.raises(ValueError, match="k must be an int"):
        farthest_point_sampling(V, F, 2.5, solver=hs)
    with pytest.raises(ValueError, match="start"):
        farthest_point_sampling(V, F, 2, start=len(V), solver=hs)
    with pytest.raises(ValueError, match="method"):
        farthest_point_sampling(V, F, 2, method="exact")
    with pytest.raises(ValueError, match="faces"):
        farthest_point_sampling(V, F[:, :2], 2, solver=hs)

    class Wrong:
        def distances(self, s):
            return np.zeros((2, 3))

    with pytest.raises(ValueError, match="must return"):
        farthest_point_sampling(V, F, 2, solver=Wrong())


_HAS_GEODESICS = importlib.util.find_spec("canonforms.canon.geodesics") is not None


@pytest.mark.skipif(not _HAS_GEODESICS, reason="canon/geodesics.py not present")
@pytest.mark.parametrize("method", ["fmm", "graph"])
def test_propagation_solver_path(method, device):
    from canonforms.canon.geodesics import GeodesicSolver

    V, F = icosphere(2)
    # random radii break the icosahedral symmetry (exact ties would be decided by rounding)
    V = V * (1 + 0.05 * np.random.default_rng(3).random((len(V), 1)))
    gs = GeodesicSolver(V, F, method=method, device=device)
    idx, D = farthest_point_sampling(V, F, 10, seed=2, method=method, device=device)
    Dfull = np.asarray(gs.distances(np.arange(len(V))), dtype=np.float64)
    # GPU schedules are not bit-reproducible (blocks race on their halos; each value is final
    # only to the propagation's 1e-6 relative replacement threshold, compounded along a path)
    tol = 1e-6 if not str(device).startswith("cuda") else 2e-5
    atol = 1e-12 + tol * np.abs(Dfull).max()
    np.testing.assert_allclose(D, Dfull[idx], rtol=0, atol=atol)
    if gs.deterministic:
        np.testing.assert_array_equal(idx, brute_force_fps(Dfull, int(idx[0]), 10))
    else:
        # the rows sampled one at a time and the all-pairs rows differ by up to atol: each sample
        # must be farthest within that, not necessarily the brute force's pick of a near tie
        for i in range(1, 10):
            nearest = Dfull[idx[:i]].min(axis=0)
            nearest[idx[:i]] = -np.inf
            assert nearest[idx[i]] >= nearest.max() - 2 * atol, f"sample {i}"


def _device_fps_solver(V, F, method, device):
    """A propagation solver whose one-row batches run ``sweep`` (the device sampling path):
    ``auto`` on CUDA, the ``sweep`` schedule asked for on the Warp CPU; None on OpenCL."""
    from canonforms.canon.geodesics import GeodesicSolver

    if str(device).startswith("opencl"):
        return None
    return GeodesicSolver(V, F, method=method, device=device,
                          schedule="auto" if str(device).startswith("cuda") else "sweep")


def _greedy_from_rows(D, start):
    """The samples greedy max-min picks from the rows it was given (numpy.argmax's ties)."""
    idx = [start]
    nearest = np.full(D.shape[1], np.inf)
    for i in range(D.shape[0] - 1):
        np.minimum(nearest, D[i], out=nearest)
        nearest[idx[-1]] = -np.inf
        idx.append(int(np.argmax(nearest)))
    return np.array(idx)


@pytest.mark.skipif(not _HAS_GEODESICS, reason="canon/geodesics.py not present")
@pytest.mark.parametrize("method", ["fmm", "graph"])
def test_device_sampling_matches_row_by_row(method, device):
    V, F = icosphere(3)  # 642 vertices: several sweep blocks
    V = V * (1 + 0.05 * np.random.default_rng(1).random((len(V), 1)))
    gs = _device_fps_solver(V, F, method, device)
    if gs is None:
        pytest.skip("OpenCL samples row by row (its twin runs the march schedule only)")
    got = gs.farthest(5, 12)
    assert got is not None, "a sweep solver must sample on the device"
    idx, D = farthest_point_sampling(V, F, 12, start=5, solver=gs)
    np.testing.assert_array_equal(idx, got[0])
    assert idx.dtype == np.int64 and D.shape == (12, len(V)) and D.dtype == np.float64
    # every sample is the arg max of the minimum over the rows returned with it
    np.testing.assert_array_equal(idx, _greedy_from_rows(D, 5))
    assert gs._prop.last_sweeps > 0
    # the same as sampling row by row through distances()
    rows = np.concatenate([gs.distances([v]) for v in idx])
    if gs.deterministic or str(device) == "cpu":
        np.testing.assert_array_equal(D, rows)
        gs.farthest = lambda *a: None  # the row-by-row loop, same solver
        idx2, D2 = farthest_point_sampling(V, F, 12, start=5, solver=gs)
        np.testing.assert_array_equal(idx2, idx)
        np.testing.assert_array_equal(D2, D)
    else:
        np.testing.assert_allclose(D, rows, rtol=0, atol=2e-5 * np.abs(rows).max())


@pytest.mark.skipif(not _HAS_GEODESICS, reason="canon/geodesics.py not present")
def test_device_sampling_disconnected_and_all_vertices(device):
    V, F = icosphere(1)
    n = len(V)
    V3 = np.r_[V, V + [4.0, 0, 0], V + [0, 4.0, 0]]
    F3 = np.r_[F, F + n, F + 2 * n]
    gs = _device_fps_solver(V3, F3, "fmm", device)
    if gs is None:
        pytest.skip("OpenCL samples row by row")
    idx, D = farthest_point_sampling(V3, F3, 5, start=n + 7, solver=gs)
    # inf is the farthest, ties go to the lowest index: vertex 0, then vertex 2n
    assert idx[0] == n + 7 and idx[1] == 0 and idx[2] == 2 * n
    assert np.isinf(D[0, :n]).all() and np.isfinite(D[0, n:2 * n]).all()
    np.testing.assert_array_equal(idx, _greedy_from_rows(D, n + 7))
    # k = n: every vertex once; a second call reuses the kept workspace
    for _ in range(2):
        idx, D = farthest_point_sampling(V3, F3, 3 * n, start=0, solver=gs)
        np.testing.assert_array_equal(np.sort(idx), np.arange(3 * n))
    with pytest.raises(ValueError, match="k <= n"):
        gs.farthest(0, 3 * n + 1)


@pytest.mark.skipif(not _HAS_GEODESICS, reason="canon/geodesics.py not present")
def test_graph_capture_failure_falls_back():
    # a driver without conditional graph nodes: the capture fails once, a warning says so, and
    # from then on this propagator runs the same launches uncaptured
    from canonforms.kernels import geodesic as geo

    V, F = icosphere(2)
    p = geo.Propagator(geo.build_topology(V, F), "cpu", schedule="sweep")
    assert not p.fps_graph_failed

    def body():
        raise RuntimeError("conditional nodes need CUDA 12.4")

    with pytest.warns(RuntimeWarning, match="uncaptured"):
        assert p._capture_or_none(body) is None
    assert p.fps_graph_failed
    assert not geo.Propagator(p.topo, "cpu", schedule="sweep").fps_graph_failed
