#!/usr/bin/env python3
"""Micro-benchmark: heat-method all-pairs geodesics, canonforms vs potpourri3d, side by side.

    python bench/bench_heat.py                        # CPU, n ~ 2k, 5k, 10k
    python bench/bench_heat.py --device cuda --sizes 2000,10000 --repeat 3

For each size, on an icosphere (a Fibonacci-lattice sphere where no icosphere
level is within 30% of the size) and on an evenly meshed bent tube
(``bench/common.py``, a uv-grid capsule, not trimesh's sliver
capsule):

* time of the whole ``(n, n)`` heat matrix: ``HeatSolver(V, F).all_pairs()``
  (both factorizations, all solves, symmetrisation) against potpourri3d's
  ``MeshHeatMethodDistanceSolver`` (construction + ``compute_distance`` looped
  over every source), median of ``--repeat`` runs with min and max;
* quality: mean relative error against great-circle distance (sphere) and
  against pygeodesic's exact distances from sampled sources (tube), for both;
  the raw heat matrix's asymmetry ``max |D - D^T|``;
* the adjoint: time of ``heat_geodesic_gradient`` for 32 sources next to the
  forward solve of the same sources.

The heat solve is host-side scipy whatever ``--device`` says (the argument is
passed through and recorded).  Correctness is checked against the peer first:
the two implement the same discretisation, so their distances from a few
sources must agree to about 1e-3 of the mesh diameter.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import statistics
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402
from common import bent_tube, fibonacci_sphere, icosphere  # noqa: E402

from canonforms.canon.heat import HeatSolver, heat_geodesic_gradient  # noqa: E402


# ----------------------------------------------------------------------------- meshes

def sphere(n: int):
    levels = {10 * 4 ** s + 2: s for s in range(8)}
    best = min(levels, key=lambda m: abs(m - n))
    if abs(best - n) <= 0.3 * n:
        V, F = icosphere(levels[best])
        return f"icosphere {best}", V, F
    V, F = fibonacci_sphere(n)
    return f"fibonacci sphere {n}", V, F


def tube(n: int):
    V, F = bent_tube(n)
    return f"bent tube {len(V)}", V, F


# ----------------------------------------------------------------------------- runners

def ours_all_pairs(V, F, device):
    return HeatSolver(V, F, device=device).all_pairs(symmetrize=True)


def pp3d_all_pairs(V, F):
    import potpourri3d as pp3d

    solver = pp3d.MeshHeatMethodDistanceSolver(V, F)
    D = np.empty((len(V), len(V)))
    for s in range(len(V)):
        D[s] = solver.compute_distance(s)
    return D


def timed(fn, repeat):
    """(last result, wall times) of ``repeat`` runs (:func:`common.timed`)."""
    t = common.timed(fn, repeat)
    return t.out, t.times


def mean_rel(D, R):
    far = R > 1e-12
    return float(np.mean(np.abs(D[far] - R[far]) / R[far]))


def exact_rows(V, F, S):
    import pygeodesic.geodesic as geodesic

    alg = geodesic.PyGeodesicAlgorithmExact(V, F.astype(np.int32))
    targets = np.arange(len(V), dtype=np.int32)
    return np.stack([alg.geodesicDistances(np.array([s], dtype=np.int32), targets)[0] for s in S])


def stats(times):
    return {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times),
            "runs": len(times)}


def bench_mesh(name, V, F, args, have_peer, have_exact):
    n = len(V)
    rng = np.random.default_rng(0)
    S = np.sort(rng.choice(n, size=min(args.exact_sources, n), replace=False))
    row = {"mesh": name, "n": n, "faces": int(len(F))}

    # correctness against the peer first (and warm-up of both code paths)
    hs = HeatSolver(V, F, device=args.device)
    Ds = hs.distances(S)
    diam = float(np.linalg.norm(V.max(0) - V.min(0)))
    if have_peer:
        import potpourri3d as pp3d

        ps = pp3d.MeshHeatMethodDistanceSolver(V, F)
        Ps = np.stack([ps.compute_distance(int(s)) for s in S])
        dev = float(np.abs(Ds - Ps).max() / diam)
        far = Ps > 0
        rel = float(np.mean(np.abs(Ds[far] - Ps[far]) / Ps[far]))
        row["max_abs_diff_vs_peer_over_diameter"] = dev
        row["mean_rel_diff_vs_peer"] = rel
        # same discretisation, but potpourri3d mollifies an intrinsic Delaunay
        # mesh (use_robust) and regularises its Poisson solve: measured up to
        # 1e-3 of the diameter and 0.1% mean apart
        if dev > 3e-3 or rel > 5e-3:
            raise RuntimeError(f"{name}: canonforms and potpourri3d heat differ by {dev:.2e} of the"
                               f" diameter, {rel:.2%} mean relative")

    D, t_ours = timed(lambda: ours_all_pairs(V, F, args.device), args.repeat)
    row["ours"] = stats(t_ours)
    raw = hs.all_pairs(symmetrize=False)
    row["asymmetry_max"] = float(np.abs(raw - raw.T).max())
    del raw

    if "sphere" in name:
        Vn = V / np.linalg.norm(V, axis=1, keepdims=True)
        R = np.arccos(np.clip(Vn[S] @ Vn.T, -1, 1))
        row["reference"] = "great circle"
    elif have_exact:
        R = exact_rows(V, F, S)
        row["reference"] = f"pygeodesic exact, {len(S)} sources"
    else:
        R = None
    if R is not None:
        row["ours_mean_rel_err"] = mean_rel(D[S], R)

    if have_peer:
        del D
        P, t_peer = timed(lambda: pp3d_all_pairs(V, F), args.repeat)
        row["peer"] = stats(t_peer)
        row["speedup_vs_peer"] = row["peer"]["median_s"] / row["ours"]["median_s"]
        if R is not None:
            # the peer's rows, symmetrised as ours are, for a like-for-like error
            Psym = 0.5 * (P[S] + P[:, S].T)
            row["peer_mean_rel_err"] = mean_rel(Psym, R)
        del P

    # adjoint: forward of 32 sources vs forward + backward
    G = S[:32] if len(S) >= 32 else rng.choice(n, size=min(32, n), replace=False)
    W = rng.standard_normal((len(G), n))
    _, t_fwd = timed(lambda: HeatSolver(V, F).distances(G), args.repeat)
    _, t_grad = timed(lambda: heat_geodesic_gradient(V, F, G, W), args.repeat)
    row["grad_sources"] = int(len(G))
    row["forward_32"] = stats(t_fwd)
    row["gradient_32"] = stats(t_grad)
    return row


# ----------------------------------------------------------------------------- report

def markdown(report):
    lines = [
        "# Heat-method all-pairs geodesics: canonforms vs potpourri3d",
        "",
        f"Date {report['date']}; device `{report['device']}` (heat solve is host-side scipy);"
        f" CPU {report['cpu']} ({report['cpu_count']} cores); versions {report['versions']}.",
        f"Median of {report['repeat']} runs (min-max). All pairs = whole (n, n) matrix, factorization included.",
        "",
        "| mesh | n | ours all-pairs s | potpourri3d heat s | speed-up | ours mean rel err | potpourri3d mean rel err | reference | diff vs peer: max abs / diam, mean rel | asym max abs D-D^T | fwd 32 src s | grad 32 src s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]

    def t(s):
        return f"{s['median_s']:.3g} ({s['min_s']:.3g}-{s['max_s']:.3g})" if s else "-"

    def p(x):
        return f"{100 * x:.2f}%" if x is not None else "-"

    for r in report["rows"]:
        diff = r.get("max_abs_diff_vs_peer_over_diameter")
        cells = [
            r["mesh"], str(r["n"]), t(r["ours"]), t(r.get("peer")),
            f"{r['speedup_vs_peer']:.2f}x" if "speedup_vs_peer" in r else "-",
            p(r.get("ours_mean_rel_err")), p(r.get("peer_mean_rel_err")), r.get("reference", "-"),
            f"{diff:.1e} / {100 * r['mean_rel_diff_vs_peer']:.3f}%" if diff is not None else "-",
            f"{r['asymmetry_max']:.3f}",
            t(r["forward_32"]), t(r["gradient_32"]),
        ]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", "Speed-up = potpourri3d median / ours median, same run, same meshes."
              " Errors are of the symmetrised matrices, over the sampled source rows."]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu", help="passed to HeatSolver (host-side solve)")
    ap.add_argument("--sizes", default="2000,5000,10000", help="comma-separated target vertex counts")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--shapes", default="sphere,tube")
    ap.add_argument("--exact-sources", type=int, default=32,
                    help="sampled sources for the error columns (pygeodesic exact on the tube)")
    ap.add_argument("--no-peer", action="store_true", help="skip potpourri3d")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results"))
    args = ap.parse_args(argv)

    have_peer = not args.no_peer
    if have_peer:
        try:
            import potpourri3d  # noqa: F401
        except ImportError:
            print("potpourri3d not installed: peer columns skipped")
            have_peer = False
    try:
        import pygeodesic  # noqa: F401

        have_exact = True
    except ImportError:
        have_exact = False

    print(f"device {args.device} (heat solve is host-side scipy); CPU {common.cpu_model()}")
    rows = []
    for size in [int(s) for s in args.sizes.split(",") if s]:
        for shape in [s for s in args.shapes.split(",") if s]:
            name, V, F = {"sphere": sphere, "tube": tube}[shape](size)
            r = bench_mesh(name, V, F, args, have_peer, have_exact)
            rows.append(r)
            print(json.dumps(r), flush=True)
            md = write_report(args, rows)
    print(md)


def write_report(args, rows):
    """Write JSON + Markdown (after every mesh, so an interrupted run keeps what it measured)."""
    report = {
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "device": args.device,
        "cpu": common.cpu_model(),
        "cpu_count": os.cpu_count(),
        "repeat": args.repeat,
        "versions": common.versions("potpourri3d", "pygeodesic"),
        "rows": rows,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = args.device.replace(":", "")
    (out / f"bench_heat_{tag}.json").write_text(json.dumps(report, indent=2))
    md = markdown(report)
    (out / f"bench_heat_{tag}.md").write_text(md)
    return md


if __name__ == "__main__":
    main()
