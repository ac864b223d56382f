"""Micro-benchmark: CM-BOF's two kernels, the depth rasteriser and all-pairs clock matching.

Rasteriser: the 66 CM-BOF view directions (octahedron subdivided twice) of a
numpy-built closed mesh with ``--sizes`` triangles (a bumpy torus, normalised
into the unit ball) at ``--resolution``.  In one run, on the same input:

* canonforms ``render_depth`` on each ``--device`` (public API: host arrays in,
  host images out; on CUDA also the two kernels alone on device-resident
  arrays, synchronised);
* a vectorised numpy z-buffer (per view: every pixel of every triangle's
  bounding box, ``np.minimum.at``);
* Warp's own BVH ray casting (``wp.Mesh`` + ``wp.mesh_query_ray``, one thread
  per (view, pixel)) on the same Warp device, BVH build timed apart.

Agreement with each peer (fraction of pixels with identical coverage, and the
99.9th percentile of |depth difference| where both cover) is checked before
timing.

Clock matching: ``--shapes`` N shapes x 66 views x ``--codebook`` words,
random sparse word counts (about 50 words a view, some empty views), the 24
rotation permutations of the octahedron.  canonforms ``clock_match`` on each
device against the numpy definition ``clock_match_reference`` run on
``--ref-pairs`` pairs and extrapolated to the N (N + 1) / 2 unordered pairs
(the table says so); results are compared on those pairs.

Times are medians over ``--repeat`` runs after a warm-up (compilation outside
the timed region), with min-max spread.  Only numpy, scipy and warp are
needed (pyopencl for ``opencl`` devices).

    python bench/bench_raster.py --device cpu opencl --shapes 100          # this box
    python bench/bench_raster.py --device cuda --shapes 1200               # GPU box
"""

from __future__ import annotations

import argparse
import datetime as _dt
import itertools
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import common  # noqa: E402
from common import bumpy_torus  # noqa: E402

from canonforms.kernels import raster as _raster  # noqa: E402
from canonforms.kernels.clockmatch import clock_match, clock_match_reference  # noqa: E402
from canonforms.kernels.device import resolve_device, warp  # noqa: E402
from canonforms.kernels.raster import render_depth, view_basis  # noqa: E402

wp = warp()
# forward-only kernels: no adjoints to generate, half the compile time
wp.set_module_options({"enable_backward": False})


# ----------------------------------------------------------------------------- inputs

def cmbof_directions():
    """66 unit directions: octahedron subdivided twice (geodesic midpoints)."""
    V = [np.array(v, float) for v in [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]]
    F = [(a, b, c) for a in (0, 1) for b in (2, 3) for c in (4, 5)]
    for _ in range(2):
        cache: dict = {}

        def mid(x, y):
            key = (min(x, y), max(x, y))
            if key not in cache:
                m = V[x] + V[y]
                V.append(m / np.linalg.norm(m))
                cache[key] = len(V) - 1
            return cache[key]

        NF = []
        for a, b, c in F:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            NF += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        F = NF
    return np.array(V)


def rotation_perms(D):
    """(24, 66) view permutations of the octahedron's rotations: D[v] @ G.T -> D[perm[v]]."""
    out = []
    for perm in itertools.permutations(range(3)):
        for sg in itertools.product((1, -1), repeat=3):
            G = np.zeros((3, 3))
            G[range(3), perm] = sg
            if np.linalg.det(G) > 0:
                out.append(np.argmax((D @ G.T) @ D.T, axis=1))
    P = np.array(out, np.int32)
    assert all(len(set(p)) == len(D) for p in P)
    return P


def random_histograms(rng, N, V, K, words=50, empty=0.05):
    H = np.zeros((N, V, K), np.float32)
    counts = rng.poisson(words, (N, V))
    counts[rng.random((N, V)) < empty] = 0
    zipf = 1.0 / np.arange(1, K + 1) ** 0.7  # some words are much more common
    zipf /= zipf.sum()
    for a in range(N):
        for v in range(V):
            np.add.at(H[a, v], rng.choice(K, counts[a, v], p=zipf), 1.0)
    return H


# ----------------------------------------------------------------------------- peers

def numpy_zbuffer(V, F, B, res):
    """Vectorised numpy z-buffer: all bounding-box pixels of all triangles, one view at a time."""
    k, m = B.shape[0], F.shape[0]
    out = np.ones((k, res * res), np.float64)
    for i in range(k):
        P = V @ B[i].T
        X = (P[:, 0] + 1.0) * res / 2.0 - 0.5
        Y = (1.0 - P[:, 1]) * res / 2.0 - 0.5
        Z = (1.0 - P[:, 2]) / 2.0
        x, y, z = X[F], Y[F], Z[F]  # (m, 3)
        area = (x[:, 1] - x[:, 0]) * (y[:, 2] - y[:, 0]) - (y[:, 1] - y[:, 0]) * (x[:, 2] - x[:, 0])
        c0 = np.clip(np.ceil(x.min(1)), 0, res - 1).astype(np.int64)
        c1 = np.clip(np.floor(x.max(1)), -1, res - 1).astype(np.int64)
        r0 = np.clip(np.ceil(y.min(1)), 0, res - 1).astype(np.int64)
        r1 = np.clip(np.floor(y.max(1)), -1, res - 1).astype(np.int64)
        w = np.maximum(c1 - c0 + 1, 0)
        h = np.maximum(r1 - r0 + 1, 0)
        cnt = np.where(np.abs(area) > 1e-12, w * h, 0)
        tri = np.repeat(np.arange(m), cnt)
        local = np.arange(tri.size) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        px = (c0[tri] + local % w[tri]).astype(np.float64)
        py = (r0[tri] + local // w[tri]).astype(np.float64)
        xt, yt, zt, at = x[tri], y[tri], z[tri], area[tri]
        l0 = ((x[tri, 2] - x[tri, 1]) * (py - y[tri, 1]) - (y[tri, 2] - y[tri, 1]) * (px - x[tri, 1])) / at
        l1 = ((xt[:, 0] - xt[:, 2]) * (py - yt[:, 2]) - (yt[:, 0] - yt[:, 2]) * (px - xt[:, 2])) / at
        l2 = 1.0 - l0 - l1
        zz = l0 * zt[:, 0] + l1 * zt[:, 1] + l2 * zt[:, 2]
        keep = (l0 >= 0) & (l1 >= 0) & (l2 >= 0) & (zz >= 0) & (zz <= 1)
        np.minimum.at(out[i], (py[keep] * res + px[keep]).astype(np.int64), zz[keep])
    return out.reshape(k, res, res).astype(np.float32)


@wp.kernel
def _bvh_depth_kernel(mesh: wp.uint64, basis: wp.array(dtype=wp.mat33), res: int,
                      depth: wp.array3d(dtype=float)):
    v, r, c = wp.tid()
    B = basis[v]
    u = wp.vec3(B[0, 0], B[0, 1], B[0, 2])
    w = wp.vec3(B[1, 0], B[1, 1], B[1, 2])
    d = wp.vec3(B[2, 0], B[2, 1], B[2, 2])
    x = -1.0 + (float(c) + 0.5) * 2.0 / float(res)
    y = 1.0 - (float(r) + 0.5) * 2.0 / float(res)
    q = wp.mesh_query_ray(mesh, x * u + y * w + d, -d, 2.0)
    z = float(1.0)
    if q.result:
        z = q.t * 0.5
    depth[v, r, c] = z


class WarpBVH:
    def __init__(self, V, F, device):
        self.device = device
        self.points = wp.array(V.astype(np.float32), dtype=wp.vec3, device=device)
        self.indices = wp.array(F.astype(np.int32).ravel(), dtype=wp.int32, device=device)
        self.mesh = wp.Mesh(points=self.points, indices=self.indices)

    def render(self, B, res):
        Bw = wp.array(B.astype(np.float32), dtype=wp.mat33, device=self.device)
        out = wp.empty((B.shape[0], res, res), dtype=wp.float32, device=self.device)
        wp.launch(_bvh_depth_kernel, dim=(B.shape[0], res, res), inputs=[self.mesh.id, Bw, res, out],
                  device=self.device)
        return out.numpy()


def ours_kernels_only(V, F, B, res, device):
    """The rasteriser's two launches on device-resident arrays (CUDA timing without transfers)."""
    Vw = wp.array(V.astype(np.float32), dtype=wp.vec3, device=device)
    Fw = wp.array(F.astype(np.int32), dtype=wp.vec3i, device=device)
    Bw = wp.array(B.astype(np.float32), dtype=wp.mat33, device=device)
    P = wp.empty((B.shape[0], V.shape[0]), dtype=wp.vec3, device=device)
    depth = wp.empty((B.shape[0], res, res), dtype=wp.float32, device=device)
    no_faces = wp.empty((1, 1, 1), dtype=wp.int32, device=device)  # face pass 0: depth only

    def run():
        depth.fill_(1.0)
        wp.launch(_raster._project_kernel, dim=(B.shape[0], V.shape[0]), inputs=[Vw, Bw, res, P], device=device)
        wp.launch(_raster._raster_kernel, dim=(B.shape[0], F.shape[0]),
                  inputs=[P, Fw, res, float(_raster.DEGENERATE_AREA_PX2), 1, depth, 0, no_faces],
                  device=device)
        wp.synchronize_device(device)

    return run, depth


# ----------------------------------------------------------------------------- timing

def timed(fn, repeat):
    """Median wall time with spread, and the median CPU time this process spent, after one
    warm-up run (compile, allocate): :meth:`common.Timing.stats`."""
    return common.timed(fn, repeat, warmup=True).stats()


def agreement(a, b):
    ca, cb = a < 1.0, b < 1.0
    both = ca & cb
    dz = np.abs(a[both].astype(np.float64) - b[both])
    return {"coverage_identical": float((ca == cb).mean()),
            "depth_diff_p999": float(np.percentile(dz, 99.9)) if dz.size else 0.0,
            "depth_diff_median": float(np.median(dz)) if dz.size else 0.0}


def device_label(name):
    return common.device_name(name)


def fmt(t):
    return (f"{t['median_s'] * 1e3:.1f} ms ({t['min_s'] * 1e3:.1f}-{t['max_s'] * 1e3:.1f}) | "
            f"{t['cpu_median_s'] * 1e3:.1f} ms")


# ----------------------------------------------------------------------------- main

def bench_raster(args, devices, rows, report):
    dirs = cmbof_directions()
    B = view_basis(dirs)
    res = args.resolution
    for m in args.sizes:
        V, F = bumpy_torus(m)
        entry = {"faces": int(F.shape[0]), "vertices": int(V.shape[0]), "views": len(dirs), "resolution": res}
        t_np = timed(lambda: numpy_zbuffer(V, F, B, res), max(1, min(args.repeat, 3)))
        ref_np = numpy_zbuffer(V, F, B, res)
        entry["numpy_zbuffer"] = t_np
        rows.append(("raster", f"{F.shape[0]} faces, 66 x {res}^2", "numpy z-buffer", "host", fmt(t_np), "1.00"))
        for name in devices:
            dev = resolve_device(name)
            img = render_depth(V, F, dirs, resolution=res, device=name)
            agree = agreement(img, ref_np)
            t = timed(lambda: render_depth(V, F, dirs, resolution=res, device=name), args.repeat)
            e = {"time": t, "vs_numpy": agree}
            rows.append(("raster", f"{F.shape[0]} faces, 66 x {res}^2", "canonforms render_depth", name, fmt(t),
                         f"{t_np['median_s'] / t['median_s']:.2f}"))
            if dev.is_warp:
                t0 = time.perf_counter()
                bvh = WarpBVH(V, F, dev.name)
                wp.synchronize_device(dev.name)
                e["warp_bvh_build_s"] = time.perf_counter() - t0
                img_bvh = bvh.render(B, res)
                e["bvh_vs_numpy"] = agreement(img_bvh, ref_np)
                e["vs_bvh"] = agreement(img, img_bvh)
                tb = timed(lambda: bvh.render(B, res), args.repeat)
                e["warp_bvh"] = tb
                rows.append(("raster", f"{F.shape[0]} faces, 66 x {res}^2", "Warp BVH mesh_query_ray", name, fmt(tb),
                             f"{t_np['median_s'] / tb['median_s']:.2f}"))
                if dev.name != "cpu":
                    run, depth = ours_kernels_only(V, F, B, res, dev.name)
                    tk = timed(run, args.repeat)
                    e["kernels_only"] = tk
                    rows.append(("raster", f"{F.shape[0]} faces, 66 x {res}^2", "canonforms kernels only", name,
                                 fmt(tk), f"{t_np['median_s'] / tk['median_s']:.2f}"))
            entry[name] = e
            print(f"raster {F.shape[0]} faces on {name}: {fmt(t)}; agreement with numpy {agree}", flush=True)
        report["raster"].append(entry)


def bench_clock(args, devices, rows, report):
    dirs = cmbof_directions()
    perms = rotation_perms(dirs)
    rng = np.random.default_rng(0)
    for N in args.shapes:
        H = random_histograms(rng, N, len(dirs), args.codebook)
        pairs = [(a, b) for a, b in zip(rng.integers(0, N, args.ref_pairs), rng.integers(0, N, args.ref_pairs))]
        t0, c0 = time.perf_counter(), time.process_time()
        ref = {p: clock_match_reference(H[list(p)], perms)[0, 1] for p in pairs}
        # clock_match_reference on two shapes evaluates 4 ordered pairs; one is needed
        per_pair = (time.perf_counter() - t0) / len(pairs) / 4
        per_pair_cpu = (time.process_time() - c0) / len(pairs) / 4
        n_unordered = N * (N + 1) // 2
        t_ref = per_pair * n_unordered
        c_ref = per_pair_cpu * n_unordered
        entry = {"shapes": N, "views": len(dirs), "codebook": args.codebook, "perms": int(perms.shape[0]),
                 "reference_per_pair_s": per_pair, "reference_pairs_timed": len(pairs),
                 "reference_extrapolated_s": t_ref, "reference_extrapolated_cpu_s": c_ref}
        label = f"N={N}, K={args.codebook}, P=24"
        rows.append(("clock", label, f"numpy reference ({len(pairs)} pairs, x {n_unordered} extrapolated)", "host",
                     f"{t_ref:.1f} s | {c_ref:.1f} s", "1.00"))
        for name in devices:
            D = clock_match(H, perms, device=name)
            err = max(abs(D[a, b] - r) / max(1.0, abs(r)) for (a, b), r in ref.items())
            t = timed(lambda: clock_match(H, perms, device=name), max(1, min(args.repeat, 3)))
            entry[name] = {"time": t, "max_rel_err_vs_reference": float(err),
                           "per_pair_s": t["median_s"] / n_unordered,
                           "max_asymmetry": float(np.abs(D - D.T).max())}
            rows.append(("clock", label, "canonforms clock_match", name,
                         f"{t['median_s']:.3f} s ({t['min_s']:.3f}-{t['max_s']:.3f}) | {t['cpu_median_s']:.3f} s",
                         f"{t_ref / t['median_s']:.1f}"))
            print(f"clock N={N} on {name}: {t['median_s']:.3f} s, max rel err {err:.2g}", flush=True)
        report["clock"].append(entry)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", nargs="+", default=["cpu"], help="cpu, cuda[:i], opencl[:i] (several allowed)")
    ap.add_argument("--sizes", nargs="+", type=int, default=[30000], help="triangle counts of the test mesh")
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--shapes", nargs="+", type=int, default=[100], help="N for all-pairs clock matching")
    ap.add_argument("--codebook", type=int, default=1500)
    ap.add_argument("--ref-pairs", type=int, default=10, help="pairs the numpy reference is timed on")
    ap.add_argument("--skip-raster", action="store_true")
    ap.add_argument("--skip-clock", action="store_true")
    ap.add_argument("--out", default=str(HERE / "results"))
    args = ap.parse_args(argv)

    devices = [resolve_device(d).name for d in args.device]
    labels = [device_label(d) for d in devices]
    for lab in labels:
        print("device:", lab, flush=True)
    versions = common.versions()
    try:
        import pyopencl

        versions["pyopencl"] = pyopencl.VERSION_TEXT
    except ImportError:
        pass
    report = {"date": _dt.datetime.now().isoformat(timespec="seconds"), "devices": labels,
              "versions": versions, "host": platform.node(), "cpu_count": os.cpu_count(),
              "loadavg_start": os.getloadavg(), "raster": [], "clock": []}
    rows: list = []
    if not args.skip_raster:
        bench_raster(args, devices, rows, report)
    if not args.skip_clock:
        bench_clock(args, devices, rows, report)

    report["loadavg_end"] = os.getloadavg()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = "_".join(d.replace(":", "") for d in devices)
    (out / f"bench_raster_{tag}.json").write_text(json.dumps(report, indent=2))
    md = [f"# bench_raster ({report['date']})", "", "Devices: " + "; ".join(labels), "",
          "Versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()), "",
          f"Host load average (1 min) at start / end: {report['loadavg_start'][0]:.1f} / "
          f"{report['loadavg_end'][0]:.1f} on {report['cpu_count']} cores (other jobs share this machine).", "",
          "Speed-up = peer's median time / this row's median time, measured in this run "
          "(raster peer: numpy z-buffer; clock peer: numpy reference, timed on a few pairs and "
          "extrapolated to all N (N + 1) / 2 unordered pairs).", "",
          "CPU time = process CPU seconds (all threads; a one-thread run's wall time on an idle host). "
          "Warp CPU runs a launch on one thread; PoCL uses every core.", "",
          "| kernel | input | implementation | device | median wall (min-max) | CPU time | speed-up vs numpy (wall) |",
          "| --- | --- | --- | --- | --- | --- | --- |"]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    md += ["", "Agreement (raster: fraction of pixels with identical coverage, 99.9th pct |depth diff|; "
           "clock: max relative error on the reference pairs):", ""]
    for e in report["raster"]:
        for d in devices:
            s = e[d]
            line = (f"- raster {e['faces']} faces, {d}: vs numpy coverage {s['vs_numpy']['coverage_identical']:.5f}, "
                    f"depth p99.9 {s['vs_numpy']['depth_diff_p999']:.2g}")
            if "vs_bvh" in s:
                line += (f"; vs Warp BVH coverage {s['vs_bvh']['coverage_identical']:.5f}, depth p99.9 "
                         f"{s['vs_bvh']['depth_diff_p999']:.2g}; BVH build {s['warp_bvh_build_s'] * 1e3:.1f} ms")
            md.append(line)
    for e in report["clock"]:
        for d in devices:
            s = e[d]
            md.append(f"- clock N={e['shapes']}, {d}: max rel err {s['max_rel_err_vs_reference']:.2g}, "
                      f"per unordered pair {s['per_pair_s'] * 1e6:.1f} us "
                      f"(reference {e['reference_per_pair_s'] * 1e3:.1f} ms)")
    (out / f"bench_raster_{tag}.md").write_text("\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
