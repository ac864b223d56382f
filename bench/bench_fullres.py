"""Full-resolution scaling: every all-pairs MDS row (and its accelerated peers) against n.

``geodesics`` is the float32 all-pairs matrix alone (left on the device on a
GPU); the other cases are registered methods, end to end.

For each shape (an icosphere simplified to n vertices, and an evenly meshed
bent tube -- a "real-like" elongated shape with long geodesics) and each n,
each method runs in a fresh subprocess, so that its peak resident host memory
(Linux ``VmHWM``) and, on CUDA, the peak of Warp's memory pool belong to that
run alone.  A case first asks the memory plan (:mod:`canonforms.canon.memory`);
a refused case is reported as such, with the plan's need, instead of being
killed by the out-of-memory killer.  The time of the second run of a
``--repeat`` is reported when ``--repeat 2`` (the first compiles kernels).

Output: ``bench/results/bench_fullres_<device>.md`` / ``.json``: seconds,
peak host and device bytes per (method, shape, n), and the exponent of a
least-squares fit ``t ~ n^p`` per (method, shape) over the sizes that ran.

    python bench/bench_fullres.py --device cpu --sizes 2000,5000,10000,20000
    python bench/bench_fullres.py --device cuda --sizes 2000,5000,10000,20000,50000
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model, device_name  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("geodesics", "classic_mds", "ls_mds", "nonmetric_mds", "fast_mds", "accelerated_mds_10", "accelerated_mds_20")

_CASE = r"""
import json, sys, time
import numpy as np
sys.path.insert(0, {bench!r})
from canonforms.canon import Mesh, canonical_form, simplify
from canonforms.canon.memory import MemoryPlanError
from canonforms.canon.meshops import icosphere
from common import bent_tube

def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024

shape, n, method, device, repeat = {shape!r}, {n}, {method!r}, {device!r}, {repeat}
if shape == "sphere":
    s = max(0, int(np.ceil(np.log((n - 2) / 10) / np.log(4))))
    V, F = icosphere(s)
    mesh = Mesh(V, F)
    if len(V) > n:
        mesh = simplify(mesh, n)
else:
    V, F = bent_tube(n)
    mesh = Mesh(V, F)
wp = None
if device.startswith("cuda"):
    import warp as wp
    wp.init()
res = dict(shape=shape, n=int(mesh.n_vertices), method=method)
try:
    for r in range(repeat):
        open("/proc/self/clear_refs", "w").write("5")
        base = status("VmRSS:")
        t = time.perf_counter()
        if method == "geodesics":
            # the all-pairs matrix alone: float32, left on the device on a GPU
            from canonforms.canon import geodesic_distances
            out = "warp" if wp is not None else "numpy"
            D = geodesic_distances(mesh.vertices, mesh.faces, device=device, dtype=np.float32, out=out)
            X = np.zeros((1, 3))
        else:
            X = canonical_form(mesh, method, device=device).vertices
        if wp is not None:
            wp.synchronize_device(device)
        res["seconds"] = time.perf_counter() - t
    res["peak_host_bytes"] = status("VmHWM:")
    res["host_growth_bytes"] = status("VmHWM:") - base
    res["finite"] = bool(np.isfinite(X).all())
    if method == "geodesics" and mesh.n_vertices <= 20000:
        res["finite"] = bool(np.isfinite(D.numpy() if wp is not None else D).all())
    if wp is not None:
        res["peak_device_bytes"] = int(wp.get_mempool_used_mem_high(device))
except MemoryPlanError as e:
    res["refused"] = str(e)
print("RESULT " + json.dumps(res))
"""


def run_case(shape, n, method, device, repeat, timeout):
    code = _CASE.format(bench=str(ROOT / "bench"), shape=shape, n=n, method=method, device=device, repeat=repeat)
    t = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return dict(shape=shape, n=n, method=method, error=f"timed out after {timeout} s")
    for line in p.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    tail = (p.stderr or p.stdout).strip().splitlines()[-3:]
    return dict(shape=shape, n=n, method=method, error=f"exit {p.returncode} after "
                f"{time.perf_counter() - t:.0f} s: {' | '.join(tail)}")


def fit_exponent(rows):
    pts = [(math.log(r["n"]), math.log(r["seconds"])) for r in rows if r.get("seconds")]
    if len(pts) < 2:
        return None
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    den = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / den if den > 0 else None


def gib(b):
    return "-" if b is None else f"{b / 2**30:.2f}"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="2000,5000,10000,20000")
    ap.add_argument("--shapes", default="sphere,tube")
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--repeat", type=int, default=1, help="runs a case; the last is timed (2: exclude compiles)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds a case")
    ap.add_argument("--tag", default="")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results"))
    a = ap.parse_args(argv)
    sizes = [int(s) for s in a.sizes.split(",")]
    methods = a.methods.split(",")
    rows = []
    try:
        from tqdm import tqdm
    except ImportError:  # the GPU box may lack it
        def tqdm(x, **_):
            return x
    cases = [(sh, n, m) for sh in a.shapes.split(",") for n in sizes for m in methods]
    for sh, n, m in tqdm(cases, desc="cases"):
        r = run_case(sh, n, m, a.device, a.repeat, a.timeout)
        rows.append(r)
        print(json.dumps(r), flush=True)
    meta = dict(date=time.strftime("%Y-%m-%d %H:%M"), device=a.device, card=device_name(a.device), cpu=cpu_model(),
                cores=os.cpu_count(), python=platform.python_version(), repeat=a.repeat)
    fits = {}
    for sh in a.shapes.split(","):
        for m in methods:
            p = fit_exponent([r for r in rows if r["shape"] == sh and r["method"] == m])
            fits[f"{m}/{sh}"] = p
    lines = [f"# Full-resolution scaling ({a.device})", ""] + [f"- {k}: {v}" for k, v in meta.items()] + [
        "", "| method | shape | n | seconds | peak host GiB | host growth GiB | peak device GiB | note |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        note = r.get("error") or ("refused by the memory plan" if "refused" in r else "")
        if "refused" in r:
            note += ": " + r["refused"].split(";")[0]
        sec = f"{r['seconds']:.3f}" if "seconds" in r else "-"
        lines.append(f"| {r['method']} | {r['shape']} | {r['n']} | {sec} | {gib(r.get('peak_host_bytes'))} | "
                     f"{gib(r.get('host_growth_bytes'))} | {gib(r.get('peak_device_bytes'))} | {note} |")
    lines += ["", "Fitted exponent p of t ~ n^p (over the sizes that ran):", ""]
    lines += [f"- {k}: {'-' if v is None else f'{v:.2f}'}" for k, v in fits.items()]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"bench_fullres_{a.device.replace(':', '')}{a.tag}"
    (out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    (out / f"{stem}.json").write_text(json.dumps(dict(meta=meta, rows=rows, exponents=fits), indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
