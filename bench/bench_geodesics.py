"""Micro-benchmark: all-pairs geodesic distances, canonforms against its CPU peers.

Meshes (numpy-built, see ``common.py``): icospheres (2,562 / 10,242
vertices), an evenly meshed bent tube at each ``--sizes`` n, and the tube
decimated to 2,000 vertices with fast-simplification (irregular triangles).

For each mesh, in one run: canonforms ``fmm`` on each ``--device`` (all pairs,
through the public API, symmetrised by the minimum), scipy Dijkstra on the edge graph (all
pairs), potpourri3d heat and fast marching (all pairs up to ``--peer-all-max``
vertices, else ``--peer-sources`` sampled sources and the time scaled to all
pairs: said in the table), pygeodesic exact (the accuracy reference, on
``--n-ref`` sampled sources; time scaled to all pairs).  Error = mean relative
error against exact over the sampled sources' rows (zero distances excluded).
Peak memory = growth of the process's resident set during the call (sampled
every 2 ms, so native allocations count); for CUDA the device arrays' bytes.

On a GPU (``--device cuda``) also, per mesh: the API's output options
(float64 / float32 to numpy, float32 without touching the host pages during the
sweeps, float32 / float64 left on the device), the copy costs alone (fresh,
reused and pinned host memory), every ``--variants`` kernel schedule alone (all
n rows, result on the device: time, sweeps, corner evaluations, error of the
raw rows), and small batches (1 to 2,048 random rows) with ``sweep`` and
``lanes``.  A compact summary (variants x meshes) is printed at the end and
appended to the Markdown.  Each variant is guarded: one failing is recorded,
the rest still run; variants still to run after ``--budget-s`` are skipped.

Peers that are not installed are skipped with a note.  Exact references and
the decimated mesh are saved to ``tests/data/ref_geodesic_<mesh>.npz`` by a
run that has pygeodesic/fast-simplification, and loaded by one that has not
(the GPU machine).

    python bench/bench_geodesics.py --device cpu opencl --sizes 2000 5000 10000
    python bench/bench_geodesics.py --device cuda --sizes 2000 5000 10000   # GPU box
    python bench/bench_geodesics.py --device cuda --sizes 2000 5000 10000 --repeat 3 \
        --no-peers --cuda-march --tag cuda_variants                          # variants only
    python bench/bench_geodesics.py --device cpu --as-gpu --sizes 700 --repeat 1 \
        --no-peers --out /tmp/b   # the GPU-only code paths on the Warp CPU (script check)
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
#: exact-geodesic references (pygeodesic), shared with the tests
REFS = HERE.parent / "tests" / "data"

import common  # noqa: E402
from common import bent_tube, decimate, device_name, have, icosphere, versions  # noqa: E402


def timed(fn, repeat, sync=None, cpu=None):
    """:func:`common.timed` as this script reports it: (last result, wall times, peak RSS growth);
    the process's CPU times are appended to ``cpu`` (the fairer number for single-threaded peers
    on a shared box)."""
    t = common.timed(fn, repeat, sync=sync, memory=True)
    if cpu is not None:
        cpu.extend(t.cpu_times)
    return t.out, t.times, t.peak_rss


def rel_err(D, ref):
    mask = ref > 0
    return float(np.mean(np.abs(D - ref)[mask] / ref[mask]))


# ----------------------------------------------------------------------------- meshes and references

def build_meshes(sizes, out_dir):
    meshes = []
    for s in (4, 5):
        V, F = icosphere(s)
        n = len(V)
        if any(0.5 * n <= k <= 1.5 * n for k in sizes):
            meshes.append((f"sphere_{n}", V, F))
    for k in sizes:
        V, F = bent_tube(k)
        meshes.append((f"tube_{len(V)}", V, F))
    if 2000 in sizes:
        ref = REFS / "ref_geodesic_tube_dec_2000.npz"
        if have("fast_simplification"):
            V, F = decimate(*bent_tube(8000), 2000)
        elif ref.is_file():
            z = np.load(ref)
            V, F = z["V"].astype(np.float64), z["F"].astype(np.int64)
        else:
            V = None
            print("note: tube_dec_2000 skipped (no fast-simplification and no saved mesh)")
        if V is not None:
            meshes.append(("tube_dec_2000", V, F))
    return meshes


def fingerprint(V, F) -> str:
    import hashlib

    h = hashlib.sha1(np.round(V, 6).astype(np.float64).tobytes())
    h.update(np.asarray(F, dtype=np.int64).tobytes())
    return h.hexdigest()


def reference(name, V, F, n_ref, out_dir, seed=0):
    """Exact distances from ``n_ref`` sampled sources (pygeodesic), cached in an npz.

    The npz holds the sources, the distances as float32 and the mesh's
    fingerprint; only a mesh that cannot be rebuilt without fast-simplification
    (``tube_dec``) stores its vertices and faces too.
    """
    path = REFS / f"ref_geodesic_{name}.npz"
    rng = np.random.default_rng(seed)
    src = np.sort(rng.choice(len(V), size=min(n_ref, len(V)), replace=False))
    fp = fingerprint(V, F)
    if path.is_file():
        z = np.load(path)
        if str(z["fingerprint"]) == fp and np.array_equal(z["sources"], src):
            return src, z["D"].astype(np.float64), float(z["time_per_source"]), "loaded"
    if not have("pygeodesic"):
        return src, None, None, "missing (pygeodesic not installed, no saved reference)"
    import pygeodesic.geodesic as geo

    t0 = time.perf_counter()
    g = geo.PyGeodesicAlgorithmExact(V, F)
    D = np.stack([g.geodesicDistances(np.array([s]), None)[0] for s in src])
    tps = (time.perf_counter() - t0) / len(src)
    extra = {"V": V, "F": F.astype(np.int32)} if name.startswith("tube_dec") else {}
    np.savez_compressed(path, fingerprint=fp, sources=src, D=D.astype(np.float32),
                        time_per_source=tps, **extra)
    return src, D, tps, "computed"


# ----------------------------------------------------------------------------- peers

def _sync(solver):
    from canonforms.kernels.device import warp

    if solver.device.is_cuda:
        warp().synchronize_device(solver.device.name)


def run_ours(V, F, device, src, ref, repeat, variants=(), copy_costs=False, budget=None, as_gpu=False):
    """canonforms ``fmm`` all pairs through the public API; on CUDA also the output variants
    (float32, device array), the copy costs and the kernel variants alone."""
    from canonforms.canon import GeodesicSolver

    t0 = time.perf_counter()
    solver = GeodesicSolver(V, F, device=device)
    setup = time.perf_counter() - t0
    solver.distances([0])  # compile and warm up outside the timed region
    t0 = time.perf_counter()
    solver.all_pairs(dtype=np.float32)
    # a GPU run far slower than predicted must not eat the whole run: fewer API repeats then
    slow = time.perf_counter() - t0 > 1.0 and not solver.device.is_cpu
    if slow:
        print(f"    note: one all-pairs call took {time.perf_counter() - t0:.1f} s: API variants timed once",
              flush=True)
        repeat = 1
    cpu = []
    D, times, mem = timed(solver.all_pairs, repeat, cpu=cpu)
    rows = {
        "time": times, "cpu_time": cpu, "setup_s": setup, "mem": mem, "schedule": solver.schedule,
        "err": rel_err(D[src], ref) if ref is not None else None,
        "asym_max": None,
    }
    raw = solver.distances(src)
    rows["err_raw_rows"] = rel_err(raw, ref) if ref is not None else None
    rows["err_mean_sym"] = rel_err(0.5 * (raw + D[:, src].T), ref) if ref is not None else None
    del D
    if solver.device.is_warp and (solver.device.name != "cpu" or as_gpu):
        # the API's output options: float32 on the host, float32 left on the device
        D32, t32, _ = timed(lambda: solver.all_pairs(dtype=np.float32), repeat)
        rows["time_f32"] = t32
        rows["err_f32"] = rel_err(D32[src].astype(np.float64), ref) if ref is not None else None
        del D32
        from canonforms.kernels.geodesic import propagate_all_pairs

        _, tnp, _ = timed(lambda: propagate_all_pairs(solver._prop, dtype=np.float32, prefault=False), repeat)
        rows["time_f32_noprefault"] = tnp
        _, tw, _ = timed(lambda: solver.all_pairs(dtype=np.float32, out="warp"), repeat,
                         sync=lambda: _sync(solver))
        rows["time_f32_warp"] = tw
        _, tw64, _ = timed(lambda: solver.all_pairs(out="warp"), repeat, sync=lambda: _sync(solver))
        rows["time_f64_warp"] = tw64
        if copy_costs:
            rows["copy"] = copy_cost(solver, repeat)
        rows.update(kernel_alone(solver, V, src, ref, repeat, variants, budget))
    return rows


def copy_cost(solver, repeat):
    """CUDA: what leaving the device costs at this n, each piece alone (ms, medians)."""
    from canonforms.kernels.device import warp
    from canonforms.kernels.geodesic import to_host

    wp = warp()
    d = solver.device.name
    n = solver.n
    out = {}
    for name, dt in (("f32", wp.float32), ("f64", wp.float64)):
        A = wp.zeros((n, n), dtype=dt, device=d)
        npdt = np.float32 if dt == wp.float32 else np.float64
        _, t, _ = timed(lambda: to_host(A), repeat)  # fresh pageable numpy array each time
        out[f"d2h_{name}_fresh"] = statistics.median(t) * 1e3
        buf = np.empty((n, n), dtype=npdt)
        buf.fill(0)  # pages touched once: what a caller reusing a buffer pays
        _, t, _ = timed(lambda: to_host(A, buf), repeat)
        out[f"d2h_{name}_reused"] = statistics.median(t) * 1e3
        if name == "f32":
            try:
                t0 = time.perf_counter()
                P = wp.empty((n, n), dtype=dt, device="cpu", pinned=True)
                out["pinned_alloc_f32"] = (time.perf_counter() - t0) * 1e3

                def pinned_copy():
                    wp.copy(P, A)
                    wp.synchronize_device(d)

                _, t, _ = timed(pinned_copy, repeat)
                out["d2h_f32_pinned"] = statistics.median(t) * 1e3
                del P
            except Exception as exc:  # pinned memory not available: say so, keep going
                out["pinned_error"] = repr(exc)[:200]
        del A, buf
    print("    copy (ms): " + ", ".join(f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}"
                                         for k, v in out.items()), flush=True)
    return out


def _rows_of(K, prop, topo, src):
    """Rows ``src`` (caller ids) of an all-pairs kernel result (sources in kernel order)."""
    A = K.numpy()
    ks = topo.inv[np.asarray(src)]
    R = A[:, ks].T if prop.transposed else A[ks]
    R = R[:, topo.inv].astype(np.float64)
    R[R >= 0.5e30] = np.inf
    return R


def parse_variant(text):
    """``SCHEDULE[:INNER[:DELTA_EDGES[:CHECK_EVERY]]][+precise][+nograph]`` -> dict.

    ``+precise``: the update kernels without fast math; ``+nograph``: sweeps launched one by
    one instead of replayed as a captured CUDA graph (both through :func:`variant_tuning`)."""
    text, *flags = text.split("+")
    bad = set(flags) - {"precise", "nograph"}
    if bad:
        raise ValueError(f"unknown variant flags {sorted(bad)} in {text!r}")
    parts = text.split(":")
    v = {"schedule": parts[0], "inner": None, "delta_edges": None, "check_every": 8, "flags": sorted(flags)}
    if len(parts) > 1 and parts[1]:
        v["inner"] = int(parts[1])
    if len(parts) > 2 and parts[2]:
        v["delta_edges"] = float(parts[2])
    if len(parts) > 3 and parts[3]:
        v["check_every"] = int(parts[3])
    return v


def variant_label(v):
    inner = v["inner"] if v.get("inner") is not None else "d"
    delta = f"{v['delta_edges']:g}" if v.get("delta_edges") is not None else "d"
    return f"{v['schedule']} {inner}/{delta}" + (
        f"/c{v['check_every']}" if v.get("check_every", 8) != 8 else "") + "".join(
        f" +{f}" for f in v.get("flags", []))


def variant_tuning(v):
    """The :class:`GeodesicTuning` of a parsed variant (None fields: the tuning's defaults)."""
    from canonforms.kernels.geodesic import GeodesicTuning

    flags = v.get("flags", [])
    return GeodesicTuning(inner=v.get("inner"), delta_edges=v.get("delta_edges"),
                          check_every=v.get("check_every", 8), fast_math="precise" not in flags,
                          graph_sweeps="nograph" not in flags)


def kernel_alone(solver, V, src, ref, repeat, variants=(), budget=None):
    """Warp GPU: the propagation kernels alone, all n rows sourced in kernel order as the API
    does, result left on the device; one row of numbers per schedule variant."""
    from canonforms.kernels.device import warp
    from canonforms.kernels.geodesic import GeodesicTuning, Propagator

    wp = warp()
    dname = solver.device.name
    topo = solver.topology
    n = len(V)
    ks = np.arange(n, dtype=np.int64)  # kernel-order sources, as propagate_all_pairs feeds them
    rows = {"variants": []}
    rows["device_bytes"] = int(n * n * solver._prop.bytes_per_cell + n * n * 8 + topo.nbytes)
    for v in variants:
        rec = dict(v)
        if budget is not None and time.perf_counter() > budget:
            rec["skipped"] = "time budget"
            rows["variants"].append(rec)
            continue
        try:
            pv = Propagator(topo, solver.device, schedule=v["schedule"], tuning=variant_tuning(v),
                            rtol=solver.tol.geodesic_rtol)
            rec["inner"], rec["delta_edges"] = pv.inner, pv.delta_edges
            pv.run(ks[:64])  # compile outside the timed region
            wp.synchronize_device(dname)
            K = None

            def go():
                nonlocal K
                K = None
                K = pv.run(ks)

            _, vt, _ = timed(go, repeat, sync=lambda: wp.synchronize_device(dname))
            rec["kernel_time"] = vt
            rec["sweeps"] = pv.last_sweeps
            rec["block_visits"] = pv.last_block_visits
            rec["evals"] = pv.last_evals
            R = _rows_of(K, pv, topo, src)
            del K
            rec["err"] = rel_err(R, ref) if ref is not None else None
        except Exception as exc:  # one broken variant must not cost the rest of the run
            rec["error"] = repr(exc)[:300]
            print(f"    {variant_label(v)}: FAILED {rec['error']}", flush=True)
            rows["variants"].append(rec)
            continue
        ev = f", {rec['evals']:.1f} evals/corner" if rec["evals"] is not None else ""
        err = f"{100 * rec['err']:.3f}%" if rec["err"] is not None else "-"
        print(f"    {variant_label(rec)}: {statistics.median(vt) * 1e3:.1f} ms "
              f"[{min(vt) * 1e3:.1f}-{max(vt) * 1e3:.1f}], {rec['sweeps']} sweeps, "
              f"{rec['block_visits']:.1f} visits/block{ev}, err {err}", flush=True)
        rows["variants"].append(rec)
    # small batches (farthest-point sampling runs one row at a time, FastMap a few): which
    # schedule schedule="auto" should pick below GeodesicTuning.lanes_min_rows
    rows["small"] = []
    for k in SMALL_BATCHES:
        if k > n or (budget is not None and time.perf_counter() > budget):
            continue
        rng = np.random.default_rng(k)
        kk = np.sort(rng.choice(n, k, replace=False))
        for sched in SMALL_SCHEDULES:
            tuning = GeodesicTuning(graph_sweeps=not sched.endswith("+nograph"))
            try:
                pv = Propagator(topo, solver.device, schedule=sched.split("+")[0], rtol=solver.tol.geodesic_rtol,
                                tuning=tuning)
                pv.run(kk)
                _, st, _ = timed(lambda: pv.run(kk), repeat, sync=lambda: wp.synchronize_device(dname))
                rows["small"].append({"rows": k, "schedule": sched, "time": st, "sweeps": pv.last_sweeps})
            except Exception as exc:
                rows["small"].append({"rows": k, "schedule": sched, "error": repr(exc)[:300]})
    print("    small batches (ms): " + ", ".join(
        f"{x['rows']} {x['schedule']} {_ms(x['time'])}" if "time" in x else f"{x['rows']} {x['schedule']} failed"
        for x in rows["small"]), flush=True)
    return rows


def run_dijkstra(V, F, src, ref, repeat):
    import scipy.sparse.csgraph as csgraph
    from canonforms.canon.operators import edge_adjacency

    A = edge_adjacency(V, F)
    cpu = []
    D, times, mem = timed(lambda: csgraph.dijkstra(A, directed=False), repeat, cpu=cpu)
    return {"time": times, "cpu_time": cpu, "mem": mem, "err": rel_err(D[src], ref) if ref is not None else None,
            "scope": "all pairs"}


def run_pp(V, F, kind, src, ref, repeat, all_max, n_sample, seed=1):
    import potpourri3d as pp

    n = len(V)
    if kind == "heat":
        solver = pp.MeshHeatMethodDistanceSolver(V, F)
        one = lambda i: solver.compute_distance(int(i))  # noqa: E731
    else:
        solver = pp.MeshFastMarchingDistanceSolver(V, F)
        one = lambda i: solver.compute_distance([[(int(i), [])]])  # noqa: E731
    if n <= all_max:
        srcs, scope, scale = np.arange(n), "all pairs", 1.0
    else:
        rng = np.random.default_rng(seed)
        srcs = rng.choice(n, n_sample, replace=False)
        scope, scale = f"{n_sample} sampled sources, time x n/{n_sample}", n / n_sample
    cpu = []
    _, times, mem = timed(lambda: np.stack([one(i) for i in srcs]), repeat if n <= all_max else 1, cpu=cpu)
    Dref = np.stack([one(i) for i in src])
    return {"time": [t * scale for t in times], "cpu_time": [t * scale for t in cpu], "mem": mem, "err": rel_err(Dref, ref) if ref is not None else None,
            "scope": scope}


# ----------------------------------------------------------------------------- main

#: batch sizes timed with ``sweep`` and ``lanes`` (random sources) on the GPU
SMALL_BATCHES = (1, 32, 256, 2048)
#: schedules timed on them (``+nograph``: sweeps launched one by one, not replayed as a CUDA graph)
SMALL_SCHEDULES = ("sweep", "lanes", "sweep+nograph", "lanes+nograph")
#: GPU kernel variants timed by default: ``sweep`` at its default 2/2 and ``lanes`` around its
#: default 2/2
DEFAULT_VARIANTS = ["sweep:2:2", "sweep:2:2+precise+nograph", "lanes:2:2", "lanes:2:2+precise",
                    "lanes:2:2+nograph", "lanes:2:2+precise+nograph", "lanes:1:2", "lanes:4:2", "lanes:2:2:16",
                    "lanes:2:2:4"]


def _ms(ts):
    return f"{statistics.median(ts) * 1e3:.1f}" if ts else "-"


def summary_tables(results, devices):
    """Compact tables for the GPU runs: API variants, kernel variants and copy costs by mesh."""
    out = []
    for dev in devices:
        key = f"canonforms fmm [{dev}]"
        runs = [(row["mesh"], row["n"], row["peers"][key]) for row in results
                if key in row["peers"] and "variants" in row["peers"][key]]
        if not runs:
            continue
        head = "| | " + " | ".join(f"{m} (n={n})" for m, n, _ in runs) + " |"
        sep = "| --- |" + " --- |" * len(runs)
        out += [f"## Summary [{dev}]: all pairs, milliseconds (median of repeats)", "",
                "API, end to end (`GeodesicSolver.all_pairs`, default schedule "
                f"`{runs[0][2]['schedule']}`; float64 = the default contract):", "", head, sep]
        for label, k in (("float64 -> numpy", "time"), ("float32 -> numpy", "time_f32"),
                         ("float32 -> numpy, pages not touched during the sweeps", "time_f32_noprefault"),
                         ("float32, left on the device (out='warp')", "time_f32_warp"),
                         ("float64, left on the device (out='warp')", "time_f64_warp")):
            out.append(f"| {label} | " + " | ".join(_ms(r.get(k)) for _, _, r in runs) + " |")
        out.append("| mean rel. err vs exact (float64 API) | " + " | ".join(
            f"{100 * r['err']:.3f}%" if r.get("err") is not None else "-" for _, _, r in runs) + " |")
        out += ["", "Kernel alone (all n rows, result on the device): ms, sweeps, corner evaluations "
                "per (row, corner) where counted, mean rel. err of the raw rows:", "", head, sep]
        labels = []
        for _, _, r in runs:
            for v in r["variants"]:
                if variant_label(v) not in labels:
                    labels.append(variant_label(v))
        for lab in labels:
            cells = []
            for _, _, r in runs:
                v = next((x for x in r["variants"] if variant_label(x) == lab), None)
                if v is None:
                    cells.append("-")
                elif "error" in v:
                    cells.append("failed")
                elif "skipped" in v:
                    cells.append(f"skipped ({v['skipped']})")
                else:
                    ev = f", {v['evals']:.1f} ev" if v.get("evals") is not None else ""
                    err = f", {100 * v['err']:.3f}%" if v.get("err") is not None else ""
                    cells.append(f"**{_ms(v['kernel_time'])}** ({v['sweeps']} sw{ev}{err})")
            out.append(f"| {lab} | " + " | ".join(cells) + " |")
        if any(r.get("small") for _, _, r in runs):
            out += ["", "Small batches (random sources, kernel alone, ms): schedule='auto' runs `sweep` "
                    "below GeodesicTuning.lanes_min_rows rows and `lanes` from there:", "", head, sep]
            for k in SMALL_BATCHES:
                for sched in SMALL_SCHEDULES:
                    cells = []
                    for _, _, r in runs:
                        x = next((y for y in r.get("small", []) if y["rows"] == k and y["schedule"] == sched), None)
                        cells.append("-" if x is None else ("failed" if "error" in x else
                                                            f"{_ms(x['time'])} ({x['sweeps']} sw)"))
                    out.append(f"| {k} rows, {sched} | " + " | ".join(cells) + " |")
        if any("copy" in r for _, _, r in runs):
            out += ["", "Leaving the device, each piece alone (ms): device-to-host copy of an (n, n) "
                    "array into a fresh numpy array (what the API does), into a reused one (pages "
                    "already touched), into reused pinned memory, and the pinned allocation itself:",
                    "", head, sep]
            keys = []
            for _, _, r in runs:
                for k in r.get("copy", {}):
                    if k not in keys:
                        keys.append(k)
            for k in keys:
                cells = []
                for _, _, r in runs:
                    x = r.get("copy", {}).get(k)
                    cells.append(f"{x:.1f}" if isinstance(x, float) else (str(x) if x is not None else "-"))
                out.append(f"| {k} | " + " | ".join(cells) + " |")
        out.append("")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", nargs="+", default=["cpu"])
    ap.add_argument("--sizes", nargs="+", type=int, default=[2000, 5000, 10000])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--repeat-large", type=int, default=1, help="repeats for n > 6000 on host devices")
    ap.add_argument("--out", default=str(HERE / "results"))
    ap.add_argument("--n-ref", type=int, default=20)
    ap.add_argument("--peer-all-max", type=int, default=3000,
                    help="potpourri3d peers run all pairs up to this n, else sampled sources")
    ap.add_argument("--peer-sources", type=int, default=200)
    ap.add_argument("--no-peers", action="store_true", help="only ours (and Dijkstra)")
    ap.add_argument("--tag", default="")
    ap.add_argument("--variants", nargs="*", default=DEFAULT_VARIANTS,
                    help="GPU: kernel variants SCHEDULE[:INNER[:DELTA_EDGES[:CHECK_EVERY]]] timed alone "
                         "(empty field = the schedule's default)")
    ap.add_argument("--cuda-march", action="store_true", help="GPU: also time the per-source march kernel")
    ap.add_argument("--no-copy-costs", action="store_true", help="GPU: skip the device-to-host copy timings")
    ap.add_argument("--as-gpu", action="store_true",
                    help="run the GPU-only measurements on the Warp CPU too (to check the script)")
    ap.add_argument("--budget-s", type=float, default=270.0,
                    help="GPU: kernel variants still to run after this many seconds are skipped (said in the table)")
    args = ap.parse_args(argv)
    t_start = time.perf_counter()
    variants = [parse_variant(v) for v in args.variants] + (
        [parse_variant("march:1:1")] if args.cuda_march else [])
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)

    devs = {d: device_name(d) for d in args.device}
    print("devices:", devs)
    ver = versions("potpourri3d", "pygeodesic", "fast-simplification")
    notes = []
    has_pp = have("potpourri3d")
    if not has_pp:
        notes.append("potpourri3d not installed: its heat and fast-marching rows are skipped")
    results = []
    for name, V, F in build_meshes(args.sizes, out_dir):
        n = len(V)
        src, ref, exact_tps, ref_note = reference(name, V, F, args.n_ref, out_dir)
        print(f"\n== {name}: n={n}, m={len(F)}; exact reference {ref_note}", flush=True)
        row = {"mesh": name, "n": n, "m": int(len(F)), "reference": ref_note, "peers": {}}
        if exact_tps is not None:
            row["peers"]["pygeodesic exact"] = {"time": [exact_tps * n], "err": 0.0, "mem": None,
                                                "scope": f"{len(src)} sampled sources, time x n/{len(src)}"}
        for dev in args.device:
            host = not dev.startswith("cuda") and not (args.as_gpu and dev == "cpu")
            rep = args.repeat if (n <= 6000 or not host) else args.repeat_large
            r = run_ours(V, F, dev, src, ref, rep, variants=variants if not host else (),
                         copy_costs=not (host or args.no_copy_costs), budget=t_start + args.budget_s,
                         as_gpu=args.as_gpu)
            r["scope"] = "all pairs"
            row["peers"][f"canonforms fmm [{dev}]"] = r
            print(f"  ours {dev}: {statistics.median(r['time']):.3f} s, err {r['err']}", flush=True)
        r = run_dijkstra(V, F, src, ref, args.repeat if n <= 6000 else args.repeat_large)
        row["peers"]["scipy Dijkstra (edges)"] = r
        print(f"  dijkstra: {statistics.median(r['time']):.3f} s, err {r['err']}", flush=True)
        if has_pp and not args.no_peers:
            for kind in ("heat", "fmm"):
                r = run_pp(V, F, kind, src, ref, args.repeat, args.peer_all_max, args.peer_sources)
                row["peers"][f"potpourri3d {kind}"] = r
                print(f"  pp {kind}: {statistics.median(r['time']):.3f} s ({r['scope']}), err {r['err']}",
                      flush=True)
        results.append(row)

    stamp = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    tag = args.tag or "_".join(d.replace(":", "") for d in args.device)
    load = os.getloadavg()
    notes.append(f"load average at the end (1/5/15 min): {load[0]:.1f} / {load[1]:.1f} / {load[2]:.1f} on "
                 f"{os.cpu_count()} cores (a shared box: wall times include other processes' load)")
    meta = {"date": stamp, "devices": devs, "versions": ver, "host": platform.node(),
            "cpu_count": os.cpu_count(), "notes": notes, "argv": sys.argv[1:]}
    (out_dir / f"bench_geodesics_{tag}.json").write_text(json.dumps({"meta": meta, "results": results}, indent=1))
    lines = [f"# Geodesic distances, all pairs ({stamp})", "",
             f"Devices: {', '.join(f'`{k}` = {v}' for k, v in devs.items())}. "
             f"Host: {os.cpu_count()} cores. Versions: "
             + ", ".join(f"{k} {v}" for k, v in ver.items() if v), ""]
    lines += [f"- {n}" for n in notes]
    lines += ["- peak mem: growth of the process's resident set during the call (reused freed pages "
              "do not count, so small results can read 0); for CUDA see the device-array bytes in the notes", ""]
    lines += ["Time: wall-clock median of repeats [min-max]; CPU time: the process's (all threads); "
              "ratio = peer time / time of canonforms on the first device. "
              "Error: mean relative error vs exact (pygeodesic) over the sampled sources' rows.", ""]
    for row in results:
        lines += [f"## {row['mesh']} (n = {row['n']}, m = {row['m']}; exact reference {row['reference']})", "",
                  "| method | scope | time (s) | vs ours | CPU time (s) | vs ours (CPU) | peak mem (MB) | mean rel. err | notes |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        first = next((v for k, v in row["peers"].items() if k.startswith("canonforms")), None)
        t_ours = statistics.median(first["time"]) if first else None
        c_ours = statistics.median(first["cpu_time"]) if first and first.get("cpu_time") else None
        for k, r in row["peers"].items():
            t = statistics.median(r["time"])
            spread = f" [{min(r['time']):.3g}-{max(r['time']):.3g}]" if len(r["time"]) > 1 else ""
            ratio = f"{t / t_ours:.2f}x" if t_ours else ""
            c = statistics.median(r["cpu_time"]) if r.get("cpu_time") else None
            cs = f"{c:.3g}" if c is not None else "-"
            cratio = f"{c / c_ours:.2f}x" if (c is not None and c_ours) else ""
            mem = f"{r['mem'] / 2**20:.0f}" if r.get("mem") is not None else "-"
            err = f"{100 * r['err']:.3f}%" if r.get("err") is not None else "-"
            note = []
            if "schedule" in r:
                note.append(f"schedule {r['schedule']}, setup {r['setup_s']:.2f} s")
                if r.get("err_raw_rows") is not None:
                    note.append(f"unsymmetrised rows {100 * r['err_raw_rows']:.3f}%, "
                                f"mean-symmetrised {100 * r['err_mean_sym']:.3f}%")
            if "time_f32" in r:
                note.append(f"float32 {statistics.median(r['time_f32']) * 1e3:.1f} ms, float32 left on the "
                            f"device {statistics.median(r['time_f32_warp']) * 1e3:.1f} ms, "
                            f"device arrays {r['device_bytes'] / 2**20:.0f} MB; variants below")
            lines.append(f"| {k} | {r['scope']} | {t:.3g}{spread} | {ratio} | {cs} | {cratio} | {mem} | {err} "
                         f"| {'; '.join(note)} |")
        lines.append("")
    summary = summary_tables(results, args.device)
    lines += summary
    md = out_dir / f"bench_geodesics_{tag}.md"
    md.write_text("\n".join(lines))
    print("\n" + "\n".join(summary))
    print(f"\nwrote {md} (total {time.perf_counter() - t_start:.0f} s)")


if __name__ == "__main__":
    main()
