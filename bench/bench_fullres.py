"""Full-resolution scaling: every all-pairs MDS row (and its landmark peers) against n.

``geodesics`` is the float32 all-pairs matrix alone (on a GPU kept there as
row tiles, ``GeodesicSolver.all_pairs(dtype=float32, out="device")``); the
other cases are registered methods, end to end (``ls_mds`` runs exactly 100
Guttman updates: ``rtol=0``).

For each shape (an even unit sphere of exactly n vertices -- a Fibonacci
lattice triangulated by its convex hull, icosphere-like but of any n and
without the quadric simplification an icosphere would need, which the GPU
machine lacks -- and an evenly meshed bent tube, a "real-like" elongated
shape with long geodesics) and each n,
each method runs in a fresh subprocess, so that its peak resident host memory
(Linux ``VmHWM``) and, on CUDA, the peak of Warp's memory pool
(``wp.get_mempool_used_mem_high``: every Warp allocation of the run, the
tiles included) belong to that run alone.  On CUDA the subprocess first runs
the same method on a 162-vertex icosphere (kernels compiled or loaded from
Warp's cache outside the timed region), then times the case twice over in one
run: end to end (wall clock, ``wp.synchronize_device`` at the end) and the
device time (``wp.timing_begin``/``timing_end``: the sum of the kernel,
graph and memset activities; host-device copies reported apart).  A case
first asks the memory plan (:mod:`canonforms.canon.memory`); a refused case
is reported as such, with the plan's need.  Each case has a timeout; a
(method, shape) that timed out or failed is not run at larger n.  Results
are rewritten after every case (partial results survive a killed run), and
``--budget`` stops starting cases once that many seconds have passed.
Nothing here launches a Warp CPU kernel under ``--device cuda``.

Output: ``<out>/bench_fullres_<device><tag>.md`` / ``.json``: seconds,
device seconds, peak host and device bytes per (method, shape, n), and the
exponent of a least-squares fit ``t ~ n^p`` per (method, shape) over the
sizes that ran.

    python bench/bench_fullres.py --device cpu --sizes 2000,5000
    python bench/bench_fullres.py --device cuda --sizes 2000,5000,10000,20000,50000 --shapes sphere
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model, device_name  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("geodesics", "classic_mds", "ls_mds", "nonmetric_mds", "fast_mds", "accelerated_mds_10",
           "accelerated_mds_20")
#: method parameters of the timed runs
PARAMS = {"ls_mds": {"max_iter": 100, "rtol": 0.0}}
#: consumers of the memory plan, per all-pairs method
CONSUMER = {"geodesics": "none", "classic_mds": "classical", "ls_mds": "smacof", "nonmetric_mds": "smacof_nonmetric"}

_CASE = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, {bench!r})
from canonforms.canon import GeodesicSolver, Mesh, canonical_form
from canonforms.canon.memory import MemoryPlanError, plan_all_pairs
from canonforms.canon.meshops import icosphere

def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024

method, device, params, consumer = {method!r}, {device!r}, {params!r}, {consumer!r}
z = np.load({mesh!r})
mesh = Mesh(z["V"], z["F"])
n = int(mesh.n_vertices)
cuda = device.startswith("cuda")
wp = None
if cuda:
    import warp as wp
    wp.init()

def run(m):
    if method == "geodesics":
        if cuda:
            return GeodesicSolver(m, device=device).all_pairs(dtype=np.float32, out="device")
        return GeodesicSolver(m, device=device).all_pairs(dtype=np.float32)
    return canonical_form(m, method, device=device, **params).vertices

res = dict(n=n, method=method)
try:
    if consumer is not None:
        if cuda:
            plan = GeodesicSolver(mesh, device=device).tile_plan(consumer=consumer)
        else:
            plan = plan_all_pairs(n, device=device, consumer=consumer,
                                  dtype=np.float32 if method == "geodesics" else np.float64)
        res["plan_device_bytes"] = int(plan.device_bytes)
        res["plan_host_bytes"] = int(plan.host_bytes)
        plan.check()
    if cuda:
        V, F = icosphere(2)
        run(Mesh(V, F))  # compile (or load) the kernels outside the timed region
        wp.synchronize_device(device)
        res["device_total_bytes"] = int(wp.get_device(device).total_memory)
        res["card"] = f"{{device}} ({{wp.get_device(device).name}})"
    open("/proc/self/clear_refs", "w").write("5")
    base = status("VmRSS:")
    timing = cuda and hasattr(wp, "timing_begin")
    if timing:
        wp.timing_begin(cuda_filter=wp.TIMING_ALL)
    t = time.perf_counter()
    X = run(mesh)
    if cuda:
        wp.synchronize_device(device)
    res["seconds"] = time.perf_counter() - t
    if timing:
        acts = wp.timing_end()
        cp = sum(a.elapsed for a in acts if a.filter == wp.TIMING_MEMCPY)
        res["device_seconds"] = (sum(a.elapsed for a in acts) - cp) / 1e3
        res["memcpy_seconds"] = cp / 1e3
        res["device_activities"] = len(acts)
    res["peak_host_bytes"] = status("VmHWM:")
    res["host_growth_bytes"] = status("VmHWM:") - base
    if method == "geodesics":
        if cuda:
            res["tiles"] = len(X.tiles)
            bad, diag = X.check()
            res["finite"] = bad == 0
        else:
            res["finite"] = bool(np.isfinite(X).all())
    else:
        res["finite"] = bool(np.isfinite(X).all())
    if cuda:
        res["peak_device_bytes"] = int(wp.get_mempool_used_mem_high(device))
except MemoryPlanError as e:
    res["refused"] = str(e)
print("RESULT " + json.dumps(res))
"""


def make_mesh(shape: str, n: int, cache: Path) -> Path:
    """The (shape, n) mesh as ``V``/``F`` in an ``.npz`` under ``cache`` (built once, host numpy only)."""
    path = cache / f"{shape}_{n}.npz"
    if path.exists():
        return path
    import numpy as np

    from common import bent_tube, fibonacci_sphere

    if shape == "sphere":
        V, F = fibonacci_sphere(n)
    elif shape == "tube":
        V, F = bent_tube(n)
    else:
        raise ValueError(f"shape must be 'sphere' or 'tube', got {shape!r}")
    np.savez(path, V=np.asarray(V, np.float64), F=np.asarray(F, np.int64))
    return path


def run_case(mesh: Path, shape, n, method, device, timeout):
    consumer = CONSUMER.get(method)
    code = _CASE.format(bench=str(ROOT / "bench"), mesh=str(mesh), method=method, device=device,
                        params=PARAMS.get(method, {}), consumer=consumer)
    t = time.perf_counter()
    base = dict(shape=shape, n=n, method=method)
    try:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return dict(base, error=f"timed out after {timeout:.0f} s")
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            return dict(base, **json.loads(line[7:]))
    tail = (p.stderr or p.stdout).strip().splitlines()[-3:]
    return dict(base, error=f"exit {p.returncode} after {time.perf_counter() - t:.0f} s: {' | '.join(tail)}")


def fit_exponent(rows, key="seconds"):
    pts = [(math.log(r["n"]), math.log(r[key])) for r in rows if r.get(key)]
    if len(pts) < 2:
        return None
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    den = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / den if den > 0 else None


def gib(b):
    return "-" if b is None else f"{b / 2**30:.2f}"


def sec(x):
    return "-" if x is None else f"{x:.3f}"


def write(out: Path, stem: str, meta: dict, rows: list, shapes, methods):
    fits = {}
    for sh in shapes:
        for m in methods:
            sel = [r for r in rows if r["shape"] == sh and r["method"] == m]
            fits[f"{m}/{sh}"] = dict(seconds=fit_exponent(sel), device_seconds=fit_exponent(sel, "device_seconds"))
    lines = [f"# Full-resolution scaling ({meta['device']})", ""] + [f"- {k}: {v}" for k, v in meta.items()] + [
        "", "seconds: end to end (wall); device s: CUDA kernel + graph + memset time (wp.timing_begin), "
        "copies apart; peak device: wp.get_mempool_used_mem_high (every Warp allocation); plan: the memory "
        "plan's estimate (device on a GPU, host on the CPU); the host figures are VmHWM.", "",
        "| method | shape | n | seconds | device s | copy s | peak host GiB | host growth GiB | peak device GiB "
        "| plan GiB | note |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    # the plan's figure of the memory the case fills: the device on a GPU, the host on the CPU
    plan_key = "plan_device_bytes" if meta["device"].startswith("cuda") else "plan_host_bytes"
    for r in rows:
        note = r.get("error") or ("refused by the memory plan" if "refused" in r else "")
        if "refused" in r:
            note += ": " + r["refused"].split(";")[0]
        if r.get("finite") is False:
            note += " NON-FINITE OUTPUT"
        lines.append(f"| {r['method']} | {r['shape']} | {r['n']} | {sec(r.get('seconds'))} | "
                     f"{sec(r.get('device_seconds'))} | {sec(r.get('memcpy_seconds'))} | "
                     f"{gib(r.get('peak_host_bytes'))} | {gib(r.get('host_growth_bytes'))} | "
                     f"{gib(r.get('peak_device_bytes'))} | {gib(r.get(plan_key))} | {note} |")
    lines += ["", "Fitted exponent p of t ~ n^p (over the sizes that ran; end to end / device):", ""]
    for k, v in fits.items():
        a = "-" if v["seconds"] is None else f"{v['seconds']:.2f}"
        b = "-" if v["device_seconds"] is None else f"{v['device_seconds']:.2f}"
        lines.append(f"- {k}: {a} / {b}")
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    (out / f"{stem}.json").write_text(json.dumps(dict(meta=meta, rows=rows, exponents=fits), indent=1))
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="2000,5000,10000,20000")
    ap.add_argument("--shapes", default="sphere,tube")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds a case")
    ap.add_argument("--budget", type=float, default=None, help="start no case after this many seconds")
    ap.add_argument("--tag", default="")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results"))
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    methods = a.methods.split(",")
    shapes = a.shapes.split(",")
    for m in methods:
        if m not in METHODS:
            raise SystemExit(f"unknown method {m!r}; choose from {METHODS}")
    t0 = time.perf_counter()
    # on CUDA the card is named by the first case (the parent opens no CUDA context: it would hold
    # device memory the cases then lack)
    card = "-" if a.device.startswith("cuda") else device_name(a.device)
    meta = dict(date=time.strftime("%Y-%m-%d %H:%M"), device=a.device, card=card, cpu=cpu_model(),
                cores=os.cpu_count(), python=platform.python_version(), timeout_s=a.timeout,
                ls_mds="100 Guttman updates (rtol=0)", sphere="Fibonacci-lattice unit sphere (convex hull), n exact",
                tube="bench.common.bent_tube(n)")
    stem = f"bench_fullres_{a.device.replace(':', '')}{a.tag}"
    out = Path(a.out)
    rows = []
    failed = set()
    with tempfile.TemporaryDirectory(prefix="fullres_meshes_") as tmp:
        cache = Path(tmp)
        for sh in shapes:
            for n in sizes:
                mesh = None
                for m in methods:
                    if a.budget is not None and time.perf_counter() - t0 > a.budget:
                        r = dict(shape=sh, n=n, method=m, error=f"not run: --budget {a.budget:.0f} s spent")
                    elif (m, sh) in failed:
                        r = dict(shape=sh, n=n, method=m, error="not run: failed or timed out at a smaller n")
                    else:
                        mesh = mesh or make_mesh(sh, n, cache)
                        r = run_case(mesh, sh, n, m, a.device, a.timeout)
                        if "error" in r:
                            failed.add((m, sh))
                        if "card" in r:
                            meta["card"] = r["card"]
                    rows.append(r)
                    print(json.dumps(r), flush=True)
                    write(out, stem, meta, rows, shapes, methods)
    print("\n".join(write(out, stem, meta, rows, shapes, methods)))


if __name__ == "__main__":
    main()
