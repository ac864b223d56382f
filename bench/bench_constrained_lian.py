"""Per-model time of constrained_mds and lian at 5k and 15k vertices, next to the paper's Table 7.

    python bench/bench_constrained_lian.py --device cpu [--sizes 5000,15000] [--repeat 3]
    python bench/bench_constrained_lian.py --device cuda --quick

Models: built-in synthetic humanoid and quadruped (subject 0, pose 1) at each
size.  Correctness first, on every model: each form is finite, keeps the
input's faces, keeps details better than the in-run peer (``classic_mds`` on
a 2,000-vertex simplification, the paper's protocol) and its ARAP energy
never increases (checked on the constrained-MDS deformation).  Then each
method is timed end to end (geodesics, MDS, segmentation, ARAP), after one
warm-up run (kernel compilation) outside the timing, as the median of
``--repeat`` runs (min..max spread).  ``--quick``: 5k vertices, one model,
one repeat (the GPU batch, well under 90 s).

With ``--device cuda`` nothing compiles a Warp CPU kernel: the geodesics and
classical scaling run on the GPU; ARAP and the segmentation run on the host
(scipy sparse LU, numpy batched SVD).  Writes
``bench/results/bench_constrained_lian_<device>.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import statistics
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model  # noqa: E402  (bench/common.py)

#: Pickup et al. 2018, Table 7: average time a model on the authors' machines
PAPER_TABLE7 = {
    "constrained_mds": "10-99 s",
    "lian": "about 20 min",
    "classic_mds": "45 s (2,000 vertices)",
}


def _load() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "unknown"


def _form(mesh, method, device):
    from canonforms.canon import canonical_form

    if method == "classic_mds":
        return canonical_form(mesh, method, device=device, simplify_to=min(2000, mesh.n_vertices))
    return canonical_form(mesh, method, device=device)


def check(mesh, device):
    """Correctness of both rows on ``mesh`` (raises AssertionError); returns the quality figures."""
    from canonforms.canon.arap import ARAP
    from canonforms.canon.quality import edge_length_distortion, laplacian_detail_error

    out = {}
    for meth in ("classic_mds", "constrained_mds", "lian"):
        cf = _form(mesh, meth, device)
        if not (np.all(np.isfinite(cf.vertices)) and np.array_equal(cf.faces, mesh.faces)):
            raise AssertionError(f"{meth} on {mesh.name}: non-finite form or changed faces")
        out[meth] = {"edge": edge_length_distortion(mesh, cf)["mean"], "detail": laplacian_detail_error(mesh, cf)}
    for meth in ("constrained_mds", "lian"):
        if not out[meth]["detail"] < out["classic_mds"]["detail"]:
            raise AssertionError(f"{meth} on {mesh.name}: detail error {out[meth]['detail']:.3f} not below"
                                 f" classic_mds's {out['classic_mds']['detail']:.3f}")
    # the ARAP invariant on a real deformation of this mesh: landmarks pulled halfway to a bent copy
    V, F = mesh.vertices, mesh.faces
    h = np.arange(0, len(V), max(1, len(V) // 100))
    T = V[h] + 0.2 * np.sin(V[h][:, [1, 2, 0]] / (np.ptp(V, axis=0).max() / 3))
    res = ARAP(V, F, h, soft_weight=1.0).deform(T, max_iter=10, rtol=0.0)
    e = res.energy[0]
    if not np.all(np.diff(e) <= 1e-10 * e.max()):
        raise AssertionError(f"ARAP energy rose on {mesh.name}: {e}")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="5000,15000")
    ap.add_argument("--classes", default="humanoid,quadruped")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="5k vertices, one model, one repeat")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args()
    sizes = [5000] if args.quick else [int(s) for s in args.sizes.split(",")]
    classes = args.classes.split(",")[:1] if args.quick else args.classes.split(",")
    repeat = 1 if args.quick else args.repeat

    from canonforms.kernels.device import resolve_device
    from canonforms.retrieval.synthetic import generate_model

    dev = resolve_device(args.device)
    device_name = dev.name
    try:
        import warp as wp

        if dev.is_warp and not dev.is_cpu:
            device_name = f"{dev.name} ({wp.get_device(dev.name).name})"
    except Exception:  # the name is decoration only
        pass
    print(f"device {device_name}; CPU {cpu_model()}")
    rows = []
    for n in sizes:
        for cls in classes:
            mesh = generate_model(cls, 0, 1, n_vertices=n)
            quality = check(mesh, args.device)  # also the warm-up (compilation) of every kernel used
            for meth in ("constrained_mds", "lian", "classic_mds"):
                times, cpu = [], []
                for _ in tqdm(range(repeat), desc=f"{meth} {cls} n={mesh.n_vertices}", leave=False):
                    t0, c0 = time.perf_counter(), time.process_time()
                    _form(mesh, meth, args.device)
                    times.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)
                rows.append({"model": mesh.name, "n": mesh.n_vertices, "method": meth,
                             "median_s": statistics.median(times), "min_s": min(times), "max_s": max(times),
                             "cpu_s": statistics.median(cpu),
                             "paper": PAPER_TABLE7[meth], **quality[meth]})
                print(f"{mesh.name} n={mesh.n_vertices} {meth}: {rows[-1]['median_s']:.2f} s"
                      f" (process CPU {rows[-1]['cpu_s']:.2f} s)"
                      f" ({rows[-1]['min_s']:.2f}..{rows[-1]['max_s']:.2f}), edge {quality[meth]['edge']:.3f},"
                      f" detail {quality[meth]['detail']:.3f}", flush=True)
    date = datetime.now(timezone.utc).isoformat(timespec="seconds")
    cmd = "python bench/bench_constrained_lian.py --device " + args.device + (" --quick" if args.quick else
                                                                           f" --sizes {args.sizes} --classes {args.classes} --repeat {repeat}")
    lines = [f"# constrained_mds and lian: time a model ({date})", "",
             f"device `{device_name}`, CPU {cpu_model()}; command: `{cmd}`", "",
             "classic_mds is the in-run peer, on a 2,000-vertex simplification (the paper's protocol).", "",
             "Wall time is the figure; process CPU time is given too because a shared host's load inflates wall"
             f" time (load average at the end: {_load()}).", "",
             "| model | n | method | median (s) | spread (s) | process CPU (s) | edge distortion | detail error |"
             " paper, Table 7 |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['n']} | {r['method']} | {r['median_s']:.2f} |"
                     f" {r['min_s']:.2f}..{r['max_s']:.2f} | {r['cpu_s']:.2f} | {r['edge']:.3f} | {r['detail']:.3f} | {r['paper']} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = args.device.replace(":", "") + ("_quick" if args.quick else "")
    (out / f"bench_constrained_lian_{tag}.md").write_text("\n".join(lines) + "\n")
    (out / f"bench_constrained_lian_{tag}.json").write_text(json.dumps(
        {"date": date, "device": device_name, "cpu": cpu_model(), "command": cmd, "rows": rows}, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
