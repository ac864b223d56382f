"""Geodesic propagation kernels and the geodesic API, on every backend.

Oracles: Euclidean distance on flat meshes (exact for the point-source update),
great-circle distance on a sphere, scipy's Dijkstra for the edge-graph mode,
invariants (symmetry, zero diagonal, triangle inequality, minimum over sources),
and Warp against OpenCL.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.csgraph as csgraph

from canonforms.canon import GeodesicSolver, Mesh, TOL, finite_distances, geodesic_distances
from canonforms.canon.operators import edge_adjacency
from conftest import BACKENDS  # the run's backends (CANONFORMS_TEST_BACKENDS)
from meshes import flat_mesh, grid, icosphere, jittered_grid, obtuse_strip_mesh



def assert_same(a, b, deterministic, msg=""):
    """Bit-identical where the schedule is deterministic (``march``); else within the stated
    float32 tolerance: GPU sweep schedules race on block halos, so two runs of the same rows
    reach the fixed point by different relaxation orders (``rtol``-sized differences)."""
    if deterministic:
        np.testing.assert_array_equal(a, b, err_msg=msg)
    else:
        np.testing.assert_allclose(a, b, rtol=TOL.float32_rel, atol=TOL.float32_rel, err_msg=msg)


def max_angles(V, F):
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]

    def ang(p, q, r):
        u, w = q - p, r - p
        c = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        return np.degrees(np.arccos(np.clip(c, -1, 1)))

    return np.max(np.stack([ang(A, B, C), ang(B, C, A), ang(C, A, B)]), axis=0)


def euclid(V, src):
    return np.linalg.norm(V[src][:, None, :] - V[None, :, :], axis=2)


# ----------------------------------------------------------------------------- flat and sphere

def test_flat_grid_is_euclidean(device, rng):
    V, F = flat_mesh(jittered_grid(17, 15, rng))  # 255 vertices
    src = rng.choice(len(V), 9, replace=False)
    D = geodesic_distances(V, F, src, device=device)
    ref = euclid(V, src)
    # exact in flat regions: only float32 rounding remains
    np.testing.assert_allclose(D, ref, rtol=TOL.float32_rel, atol=TOL.float32_rel,
                               err_msg="point-source update must be exact on a flat mesh")


def test_obtuse_flat_mesh_is_euclidean(device):
    V, F = obtuse_strip_mesh(16, 20)  # 330 vertices, mostly obtuse triangles
    assert np.mean(max_angles(V, F) > 100.0) > 0.5, "the test mesh must be mostly obtuse"
    src = np.array([0, 7, 150, 329])
    D = geodesic_distances(V, F, src, device=device)
    ref = euclid(V, src)
    np.testing.assert_allclose(D, ref, rtol=TOL.float32_rel, atol=TOL.float32_rel,
                               err_msg="obtuse triangles must not degrade the flat-mesh result")
    # the edge-graph metric is far from Euclidean here: the test can tell the two apart
    G = geodesic_distances(V, F, src, method="graph", device=device)
    assert np.mean(np.abs(G - ref)[ref > 0] / ref[ref > 0]) > 0.02


def test_sphere_great_circle(device):
    V, F = icosphere(3)  # 642 vertices
    src = np.arange(0, 642, 37)
    D = geodesic_distances(V, F, src, device=device)
    gc = np.arccos(np.clip(V[src] @ V.T, -1.0, 1.0))
    mask = gc > 0
    err = float(np.mean(np.abs(D - gc)[mask] / gc[mask]))
    print(f"sphere (n=642, {device}): mean relative error vs great circle {100 * err:.3f}%")
    # the inscribed polyhedron is shorter than the sphere: part of this is the mesh, not the solver
    assert err < 0.01, f"mean relative error {err:.4f} vs great-circle distance"
    assert np.all(D[np.arange(len(src)), src] == 0.0)


# ----------------------------------------------------------------------------- graph mode

def test_graph_mode_equals_dijkstra(device, rng):
    V, F = flat_mesh(jittered_grid(13, 11, rng))
    V[:, 2] = rng.normal(0, 0.3, len(V))  # not flat: edge lengths are 3D
    src = rng.choice(len(V), 6, replace=False)
    D = geodesic_distances(V, F, src, method="graph", device=device)
    ref = csgraph.dijkstra(edge_adjacency(V, F), indices=src)
    np.testing.assert_allclose(D, ref, rtol=1e-5, atol=1e-6, err_msg="edge graph vs scipy Dijkstra")


# ----------------------------------------------------------------------------- invariants

def test_all_pairs_symmetric_zero_diagonal_triangle_inequality(device, rng):
    V, F = icosphere(2)  # 162 vertices: 5 sweep blocks and 2 spare
    V = V * (1.0 + 0.1 * rng.uniform(-1, 1, (len(V), 1)))  # bumpy: not a sphere any more
    solver = GeodesicSolver(V, F, device=device)
    D = solver.all_pairs()
    assert D.shape == (162, 162) and D.dtype == np.float64
    assert np.array_equal(D, D.T), "all pairs symmetrised by the minimum must be exactly symmetric"
    assert np.all(np.diag(D) == 0.0)
    raw = solver.all_pairs(symmetrize=False)
    assert_same(D, np.minimum(raw, raw.T), solver.deterministic, "minimum-symmetrised vs raw rows")
    assert np.max(np.abs(raw - raw.T)) < 0.02 * D.max(), "unsymmetrised rows disagree too much"
    i, j, k = rng.integers(0, 162, (3, 2000))
    # exact geodesics satisfy it; the approximation may break it by at most its own error
    # (0.5% mean on this coarse bumpy mesh): 1% of the diameter
    assert np.all(D[i, k] <= D[i, j] + D[j, k] + 0.01 * D.max())
    # geodesic at least the Euclidean chord, at most the edge-graph path
    G = geodesic_distances(V, F, method="graph", device=device)
    assert np.all(D <= G * (1 + 1e-5) + 1e-6)
    assert np.all(D >= euclid(V, np.arange(162)) * (1 - 1e-5) - 1e-6)


def test_multi_source_is_minimum(device):
    V, F = icosphere(2)
    groups = [[0, 40, 100], [5], [7, 8]]
    solver = GeodesicSolver(V, F, device=device)
    Dm = solver.distances(groups)
    single = solver.distances([0, 40, 100, 5, 7, 8])
    ref = np.stack([single[:3].min(0), single[3], single[4:6].min(0)])
    assert_same(Dm, ref, solver.deterministic, "group = minimum over its members")
    # the edge graph marches a group at once (exact for min-plus): same as the minimum
    Gm = geodesic_distances(V, F, groups, method="graph", device=device)
    Gs = geodesic_distances(V, F, [0, 40, 100, 5, 7, 8], method="graph", device=device)
    np.testing.assert_allclose(Gm, np.stack([Gs[:3].min(0), Gs[3], Gs[4:6].min(0)]), rtol=1e-6)
    # a (k, g) array means k groups of g
    Da = geodesic_distances(V, F, np.array([[0, 40], [100, 5]]), device=device)
    assert_same(Da, np.stack([single[:2].min(0), single[2:4].min(0)]), solver.deterministic, "(k, g) groups")


def test_disconnected_mesh_is_infinite_across(device):
    V1, F1 = icosphere(1)
    V = np.concatenate([V1, V1 + [5.0, 0.0, 0.0]])
    F = np.concatenate([F1, F1 + len(V1)])
    n1 = len(V1)
    for method in ("fmm", "graph"):
        D = geodesic_distances(V, F, method=method, device=device)
        assert np.all(np.isinf(D[:n1, n1:])) and np.all(np.isinf(D[n1:, :n1]))
        assert np.all(np.isfinite(D[:n1, :n1])) and np.all(np.isfinite(D[n1:, n1:]))
        np.testing.assert_allclose(D[:n1, :n1], D[n1:, n1:], rtol=1e-5, atol=1e-6)
    Fm = finite_distances(D)
    assert np.all(np.isfinite(Fm)) and np.all(Fm[:n1, n1:] == D[:n1, :n1].max())
    Fn = finite_distances(D, fill="nan")
    assert np.all(np.isnan(Fn[:n1, n1:])) and not np.isnan(Fn[:n1, :n1]).any()
    assert np.isinf(D).any(), "finite_distances must not change its input"


# ----------------------------------------------------------------------------- backends, schedules, batches

@pytest.mark.skipif(not any(d.startswith("opencl") for d in BACKENDS) or "cpu" not in BACKENDS,
                    reason="needs the Warp CPU and an OpenCL device")
def test_warp_equals_opencl(rng):
    V, F = icosphere(2)
    V = V * (1.0 + 0.1 * rng.uniform(-1, 1, (len(V), 1)))
    src = np.arange(0, 162, 5)
    for method in ("fmm", "graph"):
        Dw = geodesic_distances(V, F, src, method=method, device="cpu")
        Dc = geodesic_distances(V, F, src, method=method, device="opencl:0")
        np.testing.assert_allclose(Dc, Dw, rtol=1e-5, atol=1e-7, err_msg=f"{method}: Warp vs OpenCL")


def _bumpy_sphere_rows(device, rng, step):
    """A 162-vertex icosphere with perturbed radii, sources every ``step``-th vertex and their
    ``march`` rows (the reference of the GPU schedules, run on Warp devices only)."""
    if device.startswith("opencl"):
        pytest.skip("the OpenCL twin implements the march schedule only")
    V, F = icosphere(2)
    V = V * (1.0 + 0.1 * rng.uniform(-1, 1, (len(V), 1)))
    src = np.arange(0, 162, step)
    return V, F, src, GeodesicSolver(V, F, device=device, schedule="march").distances(src)


def test_gpu_schedules_match_march(device, rng):
    # the GPU schedules, run on every Warp device (on the Warp CPU too); n = 162 is not a
    # multiple of the block, 41 sources not a multiple of the lanes' group of 32
    V, F, src, Dm = _bumpy_sphere_rows(device, rng, 4)
    from canonforms.kernels.geodesic import GeodesicTuning, Propagator, build_topology, propagate

    topo = build_topology(V, F)
    for schedule in ("sweep", "lanes"):
        Ds = GeodesicSolver(V, F, device=device, schedule=schedule).distances(src)
        # all reach the fixed point; relaxation order moves values by rtol-sized steps only
        np.testing.assert_allclose(Ds, Dm, rtol=1e-4, atol=1e-6, err_msg=schedule)
        # the work-skipping logic (dirty stamps, threshold, pending blocks, early exit) under
        # other settings: one pass, a threshold below an edge, no threshold at all
        for inner, delta in [(1, 0.5), (2, 3.0), (3, 1e9)]:
            tuning = GeodesicTuning(inner=inner, delta_edges=delta, check_every=3)
            p = Propagator(topo, device, schedule=schedule, tuning=tuning)
            np.testing.assert_allclose(propagate(p, src), Dm, rtol=1e-4, atol=1e-6,
                                       err_msg=f"{schedule} inner={inner} delta={delta}")
        Gm = GeodesicSolver(V, F, method="graph", device=device, schedule="march").distances(src)
        Gs = GeodesicSolver(V, F, method="graph", device=device, schedule=schedule).distances(src)
        np.testing.assert_allclose(Gs, Gm, rtol=1e-5, atol=1e-6, err_msg=f"{schedule} graph")


@pytest.mark.parametrize("k", [31, 32, 33, 65])
def test_lanes_groups_and_all_pairs(device, k):
    # lanes: rows in groups of 32 (padded lanes idle), all pairs sourced in kernel order and
    # written back in caller order, in one batch (fused symmetrisation) and in several
    if device.startswith("opencl"):
        pytest.skip("the OpenCL twin implements the march schedule only")
    V, F = icosphere(2)
    src = np.arange(k) * 5 % 162
    ref = GeodesicSolver(V, F, device=device, schedule="march").distances(src)
    lanes = GeodesicSolver(V, F, device=device, schedule="lanes")
    np.testing.assert_allclose(lanes.distances(src), ref, rtol=1e-4, atol=1e-6)
    A = GeodesicSolver(V, F, device=device, schedule="march").all_pairs(symmetrize=False)
    for b in (None, k):
        s = GeodesicSolver(V, F, device=device, schedule="lanes", batch_size=b)
        np.testing.assert_allclose(s.all_pairs(symmetrize=False), A, rtol=1e-4, atol=1e-6,
                                   err_msg=f"lanes all pairs, batch {b}")
        S = s.all_pairs()
        assert np.array_equal(S, S.T) and np.all(np.diag(S) == 0.0)
        np.testing.assert_allclose(S, np.minimum(A, A.T), rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("k", [31, 32, 33])
def test_batch_boundaries(device, k):
    V, F = icosphere(2)
    src = np.arange(k) * 3 % 162
    s = GeodesicSolver(V, F, device=device, batch_size=64)
    whole = s.distances(src)
    for b in (1, 16, 32):
        part = GeodesicSolver(V, F, device=device, batch_size=b).distances(src)
        assert_same(part, whole, s.deterministic, f"batch_size={b}, {k} sources")


def test_batched_all_pairs_symmetrised_on_host(device):
    V, F = icosphere(2)
    s = GeodesicSolver(V, F, device=device)
    one = s.all_pairs()
    many = GeodesicSolver(V, F, device=device, batch_size=50).all_pairs()
    assert np.array_equal(many, many.T)
    assert_same(many, one, s.deterministic, "batched all pairs vs one batch")


def test_all_pairs_dtype_and_device_output(device):
    V, F = icosphere(2)
    s = GeodesicSolver(V, F, device=device)
    D64 = s.all_pairs()
    D32 = s.all_pairs(dtype=np.float32)
    assert D32.dtype == np.float32 and D32.shape == (162, 162)
    assert np.array_equal(D32, D32.T)
    # float32 is what the kernels compute: the float64 result is its exact widening
    assert_same(D32.astype(np.float64), D64, s.deterministic, "float32 vs float64 all pairs")
    buf = np.full((162, 162), -1.0, dtype=np.float32)
    assert s.all_pairs(dtype=np.float32, out=buf) is buf
    assert_same(buf, D32, s.deterministic, "all pairs written into a caller's array")
    with pytest.raises(ValueError, match="C-contiguous"):
        s.all_pairs(out=np.empty((162, 161)))
    with pytest.raises(ValueError, match="C-contiguous"):
        s.all_pairs(out=buf)  # float32 buffer, float64 result
    R = s.distances([3, 7], dtype=np.float32)
    assert R.dtype == np.float32
    assert_same(R, s.all_pairs(symmetrize=False, dtype=np.float32)[[3, 7]], s.deterministic,
                "float32 rows vs the same rows of the unsymmetrised matrix")
    if device.startswith("opencl"):
        with pytest.raises(ValueError, match="Warp device"):
            s.all_pairs(out="warp")
        return
    W = s.all_pairs(dtype=np.float32, out="warp")
    assert type(W).__name__ == "array" and tuple(W.shape) == (162, 162)
    assert_same(W.numpy(), D32, s.deterministic, "device output vs host output")
    G = GeodesicSolver(V, F, device=device, method="graph").all_pairs(out="warp")
    assert np.all(np.diag(G.numpy()) == 0.0)


# ----------------------------------------------------------------------------- API

def test_mesh_input_solver_reuse_and_shapes(device):
    V, F = icosphere(1)
    mesh = Mesh(V, F)
    s = GeodesicSolver(mesh, device=device)
    assert s.distances(3).shape == (1, 42)
    assert s.distances([]).shape == (0, 42)
    assert_same(s.distances([3, 4]), geodesic_distances(V, F, [3, 4], device=device), s.deterministic)
    assert_same(s.distances(np.array([3.0, 4.0])), s.distances([3, 4]), s.deterministic)


@pytest.mark.parametrize("method", ["fmm", "graph", "heat"])
def test_distances_into_out_rows(device, method):
    # out= fills rows of a caller's matrix in place (what farthest-point sampling does), for
    # single sources, groups and every method; a wrong out is refused
    V, F = icosphere(1)
    s = GeodesicSolver(V, F, method=method, device=device)
    for sources in (np.array([3, 17, 40]), [[3, 5], [17], [40, 0, 1]]):
        ref = s.distances(sources)
        big = np.full((5, len(V)), -1.0)
        got = s.distances(sources, out=big[1:4])
        assert np.shares_memory(got, big) and got.shape == (3, len(V))
        assert_same(big[1:4], ref, s.deterministic)
        assert np.all(big[[0, 4]] == -1.0), "rows outside out untouched"
    out32 = np.empty((2, len(V)), dtype=np.float32)
    assert s.distances(np.array([1, 2]), dtype=np.float32, out=out32) is out32
    wrong_dtype = np.empty((2, len(V)))  # float64 for a float32 result
    wrong_shape = np.empty((3, len(V)), dtype=np.float32)
    strided = np.empty((len(V), 2), dtype=np.float32).T  # (2, n), not C-contiguous
    for bad in (wrong_dtype, wrong_shape, strided):
        with pytest.raises(ValueError, match="out must be"):
            s.distances(np.array([1, 2]), dtype=np.float32, out=bad)


def test_heat_delegates_to_heat_solver():
    heat = pytest.importorskip("canonforms.canon.heat")
    V, F = icosphere(2)
    D = geodesic_distances(V, F, [0, 9], method="heat")
    np.testing.assert_allclose(D, heat.HeatSolver(V, F).distances(np.array([0, 9])))
    Dg = geodesic_distances(V, F, [[0, 9]], method="heat")
    np.testing.assert_allclose(Dg[0], D.min(axis=0))
    A = geodesic_distances(V, F, method="heat")
    np.testing.assert_allclose(A, A.T)


@pytest.mark.parametrize("sources, msg", [
    ([0, 42], "out of range"),
    ([-1], "out of range"),
    ([0.5], "integer"),
    (True, "bool"),
    ([[0, 1], []], "empty"),
    (np.zeros((2, 0), dtype=int), "empty"),
    ("abc", "sources"),
    (np.zeros((1, 1, 1), dtype=int), "ndim"),
])
def test_bad_sources(sources, msg):
    V, F = icosphere(1)
    with pytest.raises(ValueError, match=msg):
        geodesic_distances(V, F, sources)


def test_bad_inputs():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match="method"):
        geodesic_distances(V, F, [0], method="exact")
    with pytest.raises(ValueError, match="F"):
        geodesic_distances(V, None, [0])
    with pytest.raises(ValueError, match="Mesh"):
        geodesic_distances(Mesh(V, F), F, [0])
    with pytest.raises(ValueError, match="range"):
        geodesic_distances(V, F + 1, [0])
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        geodesic_distances(V[:, :2], F, [0])
    with pytest.raises(ValueError, match="batch_size"):
        GeodesicSolver(V, F, batch_size=0)
    with pytest.raises(ValueError, match="schedule"):
        GeodesicSolver(V, F, schedule="fast")
    with pytest.raises(ValueError, match="dtype"):
        geodesic_distances(V, F, dtype=np.int32)
    with pytest.raises(ValueError, match="dtype"):
        GeodesicSolver(V, F).distances([0], dtype=np.float16)
    with pytest.raises(ValueError, match="out"):
        geodesic_distances(V, F, out="torch")
    with pytest.raises(ValueError, match="all pairs"):
        geodesic_distances(V, F, [0], out="warp")
    with pytest.raises(ValueError, match="heat"):
        GeodesicSolver(V, F, method="heat").all_pairs(out="warp")
    with pytest.raises(ValueError, match="inner"):
        from canonforms.kernels.geodesic import GeodesicTuning, Propagator, build_topology

        Propagator(build_topology(V, F), "cpu", schedule="lanes", tuning=GeodesicTuning(inner=64))
    with pytest.raises(ValueError, match="schedule"):
        from canonforms.kernels.geodesic import Propagator, build_topology

        Propagator(build_topology(V, F), "cpu", schedule="block")
    with pytest.raises(ValueError, match="cuda_schedule"):
        from canonforms.kernels.geodesic import GeodesicTuning

        GeodesicTuning(cuda_schedule="block")
    with pytest.raises(ValueError, match="check_every"):
        GeodesicTuning(check_every=0)
    with pytest.raises(ValueError, match="tuning"):
        Propagator(build_topology(V, F), "cpu", tuning={"inner": 2})
    if any(d.startswith("opencl") for d in BACKENDS):
        with pytest.raises(ValueError, match="march"):
            GeodesicSolver(V, F, device="opencl:0", schedule="sweep")
    with pytest.raises(ValueError, match="fill"):
        finite_distances(np.zeros((2, 2)), fill="zero")
    with pytest.raises(ValueError, match="NaN"):
        finite_distances(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match="no finite"):
        finite_distances(np.full((1, 2), np.inf))


def test_degenerate_faces_give_finite_values(device):
    # a zero-area face (collinear) and a face with a repeated vertex: edge updates only, no NaN
    V = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0], [0, 2, 0]], float)
    F = np.array([[0, 1, 3], [1, 2, 3], [0, 1, 2], [0, 3, 4], [3, 3, 4]])
    D = geodesic_distances(V, F, device=device)
    assert np.all(np.isfinite(D))
    np.testing.assert_allclose(D[0], euclid(V, [0])[0], rtol=1e-5, atol=1e-6)


def test_auto_schedule_small_batches_run_sweep(device):
    # schedule="auto" on a GPU with tuning.cuda_schedule = "lanes": small batches run the row-major sweep, large ones the lanes
    # layout; the same Propagator must hand both layouts to the output kernels correctly
    if device.startswith("opencl"):
        pytest.skip("the OpenCL twin implements the march schedule only")
    from canonforms.kernels import geodesic as geo

    V, F = icosphere(2)
    topo = geo.build_topology(V, F)
    ref = geo.propagate(geo.Propagator(topo, device, schedule="march"), np.arange(162))
    p = geo.Propagator(topo, device, schedule="lanes", tuning=geo.GeodesicTuning(lanes_min_rows=40))
    p.auto_small = True  # what "auto" sets on CUDA when tuning.cuda_schedule = "lanes"
    for rows, sched in ((5, "sweep"), (39, "sweep"), (40, "lanes"), (162, "lanes")):
        D = geo.propagate(p, np.arange(rows))
        assert p.schedule_for(rows) == sched and p.transposed == (sched == "lanes")
        np.testing.assert_allclose(D, ref[:rows], rtol=1e-4, atol=1e-6, err_msg=f"{rows} rows ({sched})")
    A = geo.propagate_all_pairs(p, batch_size=30, symmetric=False)  # batches of 30, then 12
    np.testing.assert_allclose(A, ref, rtol=1e-4, atol=1e-6)


def test_prefault_touches_every_page():
    # the GPU path touches a fresh result's pages from threads while the sweeps run: every
    # 4 KiB page (1024 float32) must get a write, whatever the thread cuts and slice length
    from canonforms.kernels.geodesic import Prefault

    buf = np.full((1001, 999), 7.0, dtype=np.float32)
    Prefault(buf, threads=3, slice_bytes=4096 * 5 + 12).join()
    flat = buf.reshape(-1)
    windows = flat[: flat.size // 1024 * 1024].reshape(-1, 1024)
    assert np.all((windows == 0).any(axis=1)) and (flat[-(flat.size % 1024):] == 0).any()
    assert np.count_nonzero(flat == 0) < flat.size // 500, "one write a page, not a fill"


def test_reuse_all_pairs_computes_once_and_returns_private_copies(monkeypatch):
    from canonforms.canon import geodesics as G

    V, F = grid(6, 5)
    calls = []
    real = G.GeodesicSolver.all_pairs

    def counting(self, *a, **k):
        calls.append(1)
        return real(self, *a, **k)

    monkeypatch.setattr(G.GeodesicSolver, "all_pairs", counting)
    with G.reuse_all_pairs() as memo:
        A = G.geodesic_distances(V, F, device=BACKENDS[0])
        A[0, 1] = -1.0  # a caller writing into its matrix must not change the memo
        B = G.geodesic_distances(V, F, device=BACKENDS[0])
        C = G.geodesic_distances(V, F, device=BACKENDS[0], method="graph")
    assert len(calls) == 2 and memo.hits == 1
    assert B[0, 1] > 0 and np.array_equal(B, B.T)
    assert not np.array_equal(B, C)
    G.geodesic_distances(V, F, device=BACKENDS[0])  # outside the block: computed again
    assert len(calls) == 3


def test_fast_math_and_graph_replay_match_march(device, rng):
    # the CUDA forms of the sweep schedules: update kernels compiled with fast math (CUDA only;
    # the Warp CPU runs the precise build whatever the tuning) and the sweeps replayed as one
    # captured graph, or not: all must reach the march's fixed point.
    from canonforms.kernels import geodesic as geo

    V, F, src, Dm = _bumpy_sphere_rows(device, rng, 5)
    topo = geo.build_topology(V, F)
    for schedule in ("sweep", "lanes"):
        for check_every, fast in ((1, True), (5, False)):
            tuning = geo.GeodesicTuning(check_every=check_every, fast_math=fast, graph_sweeps=fast)
            p = geo.Propagator(topo, device, schedule=schedule, tuning=tuning)
            np.testing.assert_allclose(geo.propagate(p, src), Dm, rtol=1e-4, atol=1e-6,
                                       err_msg=f"{schedule} check_every={check_every} fast={fast}")
            # sweep numbers advanced on the device: the last sweep that did work is the count
            assert p.last_sweeps > 2
            # small batches keep their workspace (and graph): a second run of the same shape
            # starts from a clean state, and the first result is a private copy
            a = p.run(np.array([topo.inv[3]]))  # kernel-order source ids
            a_host = a.numpy().copy()
            b = p.run(np.array([topo.inv[100]]))
            assert p._ws is not None and a is not b
            np.testing.assert_array_equal(a.numpy(), a_host)
            for row, s in ((a_host, 3), (b.numpy(), 100)):
                ref = Dm[list(src).index(s)] if s in src else GeodesicSolver(
                    V, F, device=device, schedule="march").distances([s])[0]
                got = row.reshape(-1)[: len(V)] if schedule == "sweep" else row[:, 0]
                np.testing.assert_allclose(got[topo.inv], ref, rtol=1e-4, atol=1e-6)


# ----------------------------------------------------------------------------- host topology

def _topology_meshes(rng):
    """Small meshes with what build_topology must handle: closed, boundary plus an isolated
    vertex, faces with repeated vertices and zero area plus coincident vertices, a
    non-manifold fan, shuffled vertex and face order."""
    V, F = icosphere(2)
    out = {"sphere": (V, F)}
    n = len(V)
    Vd = np.vstack([V, V[:3], (V[0] + V[1]) / 2])
    Fd = np.vstack([F, [[0, 0, 1], [2, 3, 3], [0, 1, n + 3], [n, n + 1, n + 2], [5, 5, 5]]])
    out["degenerate"] = (Vd, Fd)
    Vg, Fg = grid(7, 5)
    out["boundary"] = (np.vstack([Vg, [[3.0, 3.0, 3.0]]]), Fg)
    Vn = rng.normal(size=(30, 3))
    Fn = [[0, 1, 2], [0, 1, 3], [0, 1, 4], [1, 0, 5]] + [list(rng.choice(30, 3, replace=False))
                                                         for _ in range(40)]
    out["nonmanifold"] = (Vn, np.asarray(Fn, dtype=np.int64))
    p = rng.permutation(len(V))
    out["shuffled"] = (V[p], np.argsort(p)[F][rng.permutation(len(F))])
    return out


def _reference_topology(V, F, clamp):
    """The topology built the plain way: a bit-by-bit Morton code, stable argsorts, (L, 3)
    corner vectors, python loops for the relax lists, their distinct vertices and the blocks."""
    from canonforms.kernels.geodesic import BLOCK_VERTICES as BLOCK

    n = len(V)
    lo = V.min(axis=0)
    span = max(float((V.max(axis=0) - lo).max()), 1e-300)
    q = np.clip(((V - lo) / span * 1023.0).astype(np.int64), 0, 1023)
    code = np.zeros(n, dtype=np.int64)
    for bit in range(10):
        for axis in range(3):
            code |= ((q[:, axis] >> bit) & 1) << (3 * bit + axis)
    perm = np.argsort(code, kind="stable")
    inv = np.empty(n, dtype=np.int64)
    inv[perm] = np.arange(n)
    Fp = inv[F]
    Fp = Fp[(Fp[:, 0] != Fp[:, 1]) & (Fp[:, 1] != Fp[:, 2]) & (Fp[:, 0] != Fp[:, 2])]
    tv, ta, tb = (np.concatenate([Fp[:, i % 3], Fp[:, (i + 1) % 3], Fp[:, (i + 2) % 3]]) for i in range(3))
    o = np.argsort(tv, kind="stable")
    tv, ta, tb = tv[o], ta[o], tb[o]
    Vp = V[perm]
    ab, av = Vp[tb] - Vp[ta], Vp[tv] - Vp[ta]
    c = np.linalg.norm(ab, axis=1)
    mean_len = c.mean()
    x = np.sum(av * ab, axis=1) / np.where(c > 0, c, 1)
    y = np.linalg.norm(np.cross(av, ab), axis=1) / np.where(c > 0, c, 1)
    c = np.where((c <= clamp * mean_len) | (y <= clamp * mean_len), 0.0, c)
    geo = dict(geo=np.c_[c, x, y, np.linalg.norm(av, axis=1)], lb=np.linalg.norm(Vp[tv] - Vp[tb], axis=1))
    ptr = np.searchsorted(tv, np.arange(n + 1))
    rel = [[k for k in range(len(tv)) if ta[k] == u] + [k for k in range(len(tv)) if tb[k] == u] for u in range(n)]
    relv = [sorted({int(tv[k]) for k in r}) for r in rel]
    nblk = (n + BLOCK - 1) // BLOCK
    badj = [sorted({b} | {int(ta[k]) // BLOCK for k in range(len(tv)) if tv[k] // BLOCK == b}) for b in range(nblk)]
    csr = lambda lists: (np.cumsum([0] + [len(r) for r in lists]), np.array([v for r in lists for v in r], dtype=np.int64))  # noqa: E731
    rel_ptr, rel_k = csr(rel)
    relv_ptr, relv_ = csr(relv)
    bptr, badj_ = csr(badj)
    ints = dict(perm=perm, inv=inv, ptr=ptr, cv=tv, cab=np.c_[ta, tb], rel_ptr=rel_ptr, rel_k=rel_k,
                bptr=bptr, badj=badj_, relv_ptr=relv_ptr, relv=relv_)
    return ints, geo, nblk


@pytest.mark.parametrize("clamp", [1e-8, 0.3])
def test_topology_equals_plain_construction(rng, clamp):
    # build_topology uses composite-key sorts, bit-spread Morton codes and per-face geometry:
    # it must give exactly the stable orders of the plain construction, and relv the sorted
    # distinct vertices of each relax list
    from canonforms.kernels.geodesic import build_topology

    for name, (V, F) in _topology_meshes(rng).items():
        t = build_topology(V, F, clamp=clamp)
        ints, geo, nblk = _reference_topology(V, F, clamp)
        assert t.nblk == nblk and t.n == len(V), name
        for f, ref in ints.items():
            got = getattr(t, f)
            assert got.dtype == (np.int64 if f in ("perm", "inv") else np.int32), (name, f)
            np.testing.assert_array_equal(got, ref, err_msg=f"{name}: {f}")
        for f, ref in geo.items():
            got = getattr(t, f)
            assert got.dtype == np.float32, (name, f)
            np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-7, err_msg=f"{name}: {f}")
        # each distinct relax vertex stands for at least one corner of the relax list
        assert np.all(np.diff(t.relv_ptr) <= np.diff(t.rel_ptr)), name
        assert t.nbytes == sum(getattr(t, f).nbytes for f in (
            "ptr", "cv", "cab", "geo", "lb", "rel_ptr", "rel_k", "bptr", "badj", "relv_ptr", "relv"))


def test_kept_workspace_is_safe_across_threads(device):
    # small batches reuse one workspace per Propagator: runs from several threads take turns
    if device.startswith("opencl"):
        pytest.skip("the OpenCL twin implements the march schedule only")
    from concurrent.futures import ThreadPoolExecutor

    from canonforms.kernels import geodesic as geo

    V, F = icosphere(2)
    topo = geo.build_topology(V, F)
    ref = GeodesicSolver(V, F, device=device, schedule="march").distances(np.arange(12))
    p = geo.Propagator(topo, device, schedule="sweep")
    with ThreadPoolExecutor(4) as ex:
        rows = list(ex.map(lambda s: geo.propagate(p, np.array([s]))[0], range(12)))
    np.testing.assert_allclose(np.stack(rows), ref, rtol=1e-4, atol=1e-6)


# ----------------------------------------------------------------------------- exact references

_DATA = __import__("pathlib").Path(__file__).resolve().parent / "data"


@pytest.mark.parametrize("name", ["sphere_2562", "tube_dec_2000"])
def test_error_against_exact_geodesics(device, name):
    # exact (MMP, pygeodesic) distances from 20 sources, stored with the benchmark: the regular
    # icosphere and the decimated, irregular tube (its mesh is stored too).  The point-source
    # update stays within 0.3% mean relative error there (first-order fast marching: 1.3% / 3.3%)
    z = np.load(_DATA / f"ref_geodesic_{name}.npz")
    if "V" in z:
        V, F = z["V"].astype(np.float64), z["F"].astype(np.int64)
    else:
        V, F = icosphere(4)
    src, R = z["sources"], z["D"].astype(np.float64)
    D = GeodesicSolver(V, F, device=device).distances(src)
    far = R > 0
    rel = np.abs(D - R)[far] / R[far]
    assert rel.mean() < 3e-3, rel.mean()
    assert np.abs(D - R).max() < 0.02 * R.max()
