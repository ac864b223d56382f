"""Memory plans of all-pairs jobs, and the disk-backed (memory-mapped) geodesic matrix."""

import subprocess
import time
import sys
import textwrap

import numpy as np
import pytest

from canonforms.canon import GeodesicSolver, Mesh, canonical_form, geodesic_distances
from canonforms.canon.memory import MemoryPlanError, plan_all_pairs
from canonforms.canon.meshops import icosphere

from conftest import needs_warp_cpu

GIB = 2 ** 30


def test_plan_refuses_what_cannot_fit_and_names_need_free_and_options():
    plan = plan_all_pairs(60_000, device="cpu", consumer="classical", host_free=24 * GIB)
    assert not plan.fits
    with pytest.raises(MemoryPlanError) as err:
        plan.check()
    msg = str(err.value)
    assert "n = 60,000" in msg and "24.0 GiB free" in msg
    assert "simplify_to=" in msg and "accelerated_mds_10" in msg and "open_memmap" in msg
    # the largest n it offers does fit, one a little larger does not
    m = plan.largest_n()
    assert plan_all_pairs(m, device="cpu", consumer="classical", host_free=24 * GIB).fits
    assert not plan_all_pairs(int(m * 1.05), device="cpu", consumer="classical", host_free=24 * GIB).fits


def test_plan_accepts_what_fits_and_phases_do_not_add():
    ok = plan_all_pairs(20_000, device="cpu", consumer="classical", host_free=24 * GIB).check()
    # the Warp CPU propagation holds two float64 matrices; classical scaling the matrix and D^2
    n2 = 20_000.0 ** 2
    assert 16 * n2 <= ok.host_bytes < 16 * n2 + 300 * 2 ** 20
    disk = plan_all_pairs(60_000, device="cpu", to_disk=True, host_free=24 * GIB).check()
    assert disk.host_bytes < 300 * 2 ** 20  # one batch of rows
    gpu = plan_all_pairs(50_000, device="cpu", consumer="smacof", dtype=np.float32, host_free=64 * GIB)
    assert gpu.fits


def test_bad_arguments():
    with pytest.raises(ValueError, match="consumer"):
        plan_all_pairs(10, device="cpu", consumer="tsne")
    with pytest.raises(ValueError, match="positive integer"):
        plan_all_pairs(0, device="cpu")
    with pytest.raises(ValueError, match="float32 or float64"):
        plan_all_pairs(10, device="cpu", dtype=np.int16)


def test_solver_plan():
    V, F = icosphere(2)
    solver = GeodesicSolver(V, F, device="cpu")
    with pytest.raises(MemoryPlanError, match="all-pairs geodesics"):
        solver.memory_plan(host_free=1024).check()
    assert solver.memory_plan().fits  # 162 vertices fit anywhere


def test_rows_fail_fast_on_a_mesh_this_machine_cannot_hold():
    V, F = icosphere(6)  # 40,962 vertices: 25 GiB for the Warp CPU's two float64 matrices
    if plan_all_pairs(len(V), device="cpu", consumer="classical").fits:
        pytest.skip("this machine could hold the job")
    t = time.perf_counter()
    with pytest.raises(MemoryPlanError, match="n = 40,962"):
        canonical_form(Mesh(V, F), "classic_mds", device="cpu")
    assert time.perf_counter() - t < 20.0  # refused before the propagation, not after hours
    with pytest.raises(MemoryPlanError):
        geodesic_distances(V, F, device="cpu")


@needs_warp_cpu
def test_memmap_matrix_equals_in_memory(tmp_path):
    V, F = icosphere(3)  # 642 vertices, several batches of 100 rows
    D = geodesic_distances(V, F, device="cpu", batch_size=100)
    mm = np.lib.format.open_memmap(tmp_path / "D.npy", mode="w+", dtype=np.float64, shape=D.shape)
    out = geodesic_distances(V, F, device="cpu", batch_size=100, out=mm)
    assert out is mm
    np.testing.assert_array_equal(np.load(tmp_path / "D.npy"), D)
    Dh = geodesic_distances(V, F, method="heat")
    mh = np.lib.format.open_memmap(tmp_path / "H.npy", mode="w+", dtype=np.float64, shape=Dh.shape)
    np.testing.assert_allclose(geodesic_distances(V, F, method="heat", out=mh), Dh, rtol=1e-12, atol=1e-12)


@needs_warp_cpu
def test_classical_scaling_streams_a_memmap(tmp_path):
    from canonforms.canon.mds import classical_scaling

    V, F = icosphere(3)
    D = geodesic_distances(V, F, device="cpu")
    mm = np.lib.format.open_memmap(tmp_path / "D.npy", mode="w+", dtype=np.float64, shape=D.shape)
    mm[...] = D
    mm.flush()
    ro = np.load(tmp_path / "D.npy", mmap_mode="r")
    X = classical_scaling(D, 3)
    Xm = classical_scaling(ro, 3)
    np.testing.assert_allclose(np.abs(Xm), np.abs(X), rtol=1e-8, atol=1e-8 * np.abs(X).max())


@needs_warp_cpu
def test_plan_bounds_the_measured_peak():
    """The plan is an upper bound of the peak resident memory of classic MDS (Warp CPU)."""
    code = textwrap.dedent("""
        import numpy as np
        from canonforms.canon import Mesh, canonical_form
        from canonforms.canon.meshops import icosphere

        def status(key):
            for line in open("/proc/self/status"):
                if line.startswith(key):
                    return int(line.split()[1]) * 1024

        V, F = icosphere(4)   # 2,562 vertices
        canonical_form(Mesh(V, F), "accelerated_mds_10", device="cpu")  # imports and kernel builds
        open("/proc/self/clear_refs", "w").write("5")  # reset the peak (VmHWM) to the current RSS
        base = status("VmRSS:")
        canonical_form(Mesh(V, F), "classic_mds", device="cpu")
        print(base, status("VmHWM:"))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    base, peak = map(int, out.split()[-2:])
    plan = plan_all_pairs(2562, device="cpu", consumer="classical", host_free=64 * GIB)
    grew = peak - base
    print(f"classic MDS n=2562: measured peak growth {grew / 2**20:.0f} MiB, plan {plan.host_bytes / 2**20:.0f} MiB")
    n2 = 2562.0 ** 2
    assert grew >= 8 * n2, "the measurement did not see the matrix: it checks nothing"
    assert grew <= plan.host_bytes * 1.1, (grew, plan.host_bytes)
