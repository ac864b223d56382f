#!/usr/bin/env python3
"""Where the time goes on a GPU: host profiles of the end-to-end paths, and the kernels' resources.

    python3 bench/diag_gpu_profile.py --device cuda --out $OUT

Prints (and writes to ``--out/diag_gpu_profile_<device>.txt``):

* cProfile (cumulative, top entries) of one accelerated MDS (20 landmarks) of
  a 10k-vertex tube, one single-source geodesic row on it, and one CM-BOF
  descriptor (serial path) of a built-in model, each after a warm-up;
* per compiled CUDA kernel of the canonforms modules: registers a thread,
  local (spill) bytes, static shared bytes and the resulting occupancy
  limit, read with CuPy from the cubins in Warp's kernel cache
  (``CANONFORMS_WARP_CACHE``), when CuPy is there.

A diagnosis tool for choosing what to optimise, not a benchmark: the
benchmarks are bench_geodesics.py, bench_smacof.py and bench_cmbof.py.
"""
import argparse
import cProfile
import io
import os
import pstats
import re
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def profile(label, fn, lines, top=28):
    fn()  # warm-up (compiles)
    t = time.perf_counter()
    fn()
    wall = time.perf_counter() - t
    pr = cProfile.Profile()
    pr.enable()
    fn()
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("cumulative").print_stats(top)
    lines.append(f"## {label}: {wall * 1e3:.1f} ms (second call, unprofiled)\n")
    lines.append(s.getvalue())


def kernel_resources(lines):
    try:
        import cupy
    except ImportError:
        lines.append("(no CuPy: kernel resources not read)\n")
        return
    cache = os.environ.get("CANONFORMS_WARP_CACHE")
    if not cache:
        import warp as wp

        cache = wp.config.kernel_cache_dir
    lines.append(f"## kernel resources (cubins under {cache})\n")
    lines.append("| module | kernel | regs | local B | shared B | max threads/block |")
    lines.append("| --- | --- | ---: | ---: | ---: | ---: |")
    for path in sorted(Path(cache).rglob("*.cubin")):
        data = path.read_bytes()
        names = sorted(set(m.decode() for m in re.findall(rb"[A-Za-z_][A-Za-z0-9_]*_cuda_kernel_forward", data)))
        try:
            mod = cupy.RawModule(path=str(path))
        except Exception as exc:  # noqa: BLE001 (a diagnostic: report and go on)
            lines.append(f"| {path.parent.name} | (not loadable: {exc}) | | | | |")
            continue
        for nm in names:
            try:
                f = mod.get_function(nm)
                lines.append(f"| {path.parent.name[:28]} | {nm[:60]} | {f.num_regs} | {f.local_size_bytes} | "
                             f"{f.shared_size_bytes} | {f.max_threads_per_block} |")
            except Exception as exc:  # noqa: BLE001
                lines.append(f"| {path.parent.name[:28]} | {nm[:60]} | ({exc}) | | | |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--out", default="bench/results")
    ap.add_argument("--parts", default="accelerated,single,cmbof,kernels")
    args = ap.parse_args()
    import numpy as np

    from bench_smacof import tube_mesh
    from canonforms.canon import GeodesicSolver, canonical_form

    dev, parts, lines = args.device, args.parts.split(","), []
    m10 = tube_mesh(250, 40)
    if "accelerated" in parts:
        profile("accelerated_mds_20, tube 10,002 vertices",
                lambda: canonical_form(m10, "accelerated_mds_20", device=dev), lines)
    if "single" in parts:
        solver = GeodesicSolver(m10.V, m10.F, device=dev)
        profile("GeodesicSolver.distances, one source, tube 10,002 (solver built once)",
                lambda: solver.distances([17]), lines)
        for sched in ("sweep", "lanes"):
            s2 = GeodesicSolver(m10.V, m10.F, device=dev, schedule=sched)
            s2.distances([17])
            t = time.perf_counter()
            for src in range(5):
                s2.distances([src * 997])
            lines.append(f"- one source, schedule {sched}: {(time.perf_counter() - t) / 5 * 1e3:.2f} ms a row\n")
    if "cmbof" in parts:
        from canonforms.retrieval import CMBOF, load_dataset

        meshes = list(load_dataset("synthetic", progress=False).meshes)[:4]
        cm = CMBOF(device=dev, progress=False, pipeline=False).fit(meshes)
        profile("CMBOF.transform, one model, serial", lambda: cm.transform(meshes[1:2]), lines, top=40)
        lines.append("timings_ of that call: " + ", ".join(
            f"{k} {np.median(v) * 1e3:.1f} ms" for k, v in cm.timings_.items()
            if isinstance(v, list) and v and not k.startswith("cpu_")) + "\n")
    if "kernels" in parts:
        kernel_resources(lines)
    text = "\n".join(lines)
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"diag_gpu_profile_{dev.replace(':', '')}.txt").write_text(text)


if __name__ == "__main__":
    main()
