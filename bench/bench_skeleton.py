"""Benchmark: the skeleton canonical form (row 12) per model at 5k and 15k vertices, next to the paper's Table 7.

    python bench/bench_skeleton.py --device cpu                 # 5k and 15k, 3 repeats
    python bench/bench_skeleton.py --device cuda --quick        # the GPU batch: 5k and 15k, 1 repeat
    python bench/bench_skeleton.py --device cpu --full-res      # adds simplify_to=None (skeleton on every vertex)

Models: the synthetic ``humanoid`` (subject 0, pose 1) generated at each
size.  Correctness first: the form must be finite, keep the input's faces
and keep edge lengths (mean distortion < 0.2), and the capsule test shape's
skeleton must be a path.  One warm-up run outside the timing (it also
compiles the SMACOF kernel); then the median of ``--repeat`` runs (wall
clock, and the process's CPU time, which a shared machine inflates less) of
``canonical_form(mesh, "skeleton", device=...)``, and one run of each stage
(simplification + contraction + surgery + refinement =
``curve_skeleton``, SMACOF of the skeleton distances, Yan deformation).
The paper's Table 7 gives 11-94 s a model for the skeleton methods (its
meshes: 9,600-60,000 vertices).  With ``--device cuda`` nothing compiles a
Warp CPU kernel: only the SMACOF Guttman kernel runs on the device, the rest
is host sparse linear algebra (scipy).  Writes
``bench/results/bench_skeleton_<device>.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model  # noqa: E402  (bench/common.py)

PAPER_TABLE7 = "skeleton methods 11-94 s a model (Pickup et al. 2018, Table 7)"


def _stages(mesh, device, simplify_to):
    from canonforms.canon.mds import smacof
    from canonforms.canon.procrustes import procrustes
    from canonforms.canon.skeleton import curve_skeleton, straighten
    from canonforms.canon.skeleton_deform import skeleton_deform

    t0 = time.perf_counter()
    sk = curve_skeleton(mesh, simplify_to=simplify_to)
    t1 = time.perf_counter()
    D = sk.distances()
    np.fill_diagonal(D, 0.0)
    # the row's defaults: straightened start, 3 Guttman updates
    start = straighten(sk.nodes, sk.edges, sk.vertex_to_node)
    Q = smacof(D, init=start, rtol=1e-3, max_iter=3, device=device).embedding_
    w = np.bincount(sk.vertex_to_node, minlength=len(Q)).astype(np.float64)
    Q = procrustes(sk.nodes, Q, weights=w, scale=False, reflection=False).apply(Q)
    t2 = time.perf_counter()
    skeleton_deform(mesh.vertices, mesh.faces, sk.nodes, Q, sk.edges, sk.vertex_to_node)
    t3 = time.perf_counter()
    return {"skeleton_s": t1 - t0, "smacof_s": t2 - t1, "deform_s": t3 - t2, "nodes": len(sk.nodes),
            "contraction_iters": sk.contraction.n_iter, "contraction_stop": sk.contraction.stop}


def main(argv=None):
    from tqdm import tqdm

    from canonforms.canon import canonical_form
    from canonforms.canon.quality import edge_length_distortion
    from canonforms.canon.skeleton import curve_skeleton
    from canonforms.retrieval.synthetic import generate_model

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from skeleton_shapes import capsule

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu", help="cpu, cuda[:i] or opencl[:i] (where SMACOF runs)")
    ap.add_argument("--sizes", default="5000,15000")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="one timed run a size (the GPU batch)")
    ap.add_argument("--full-res", action="store_true", help="also time simplify_to=None")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    args = ap.parse_args(argv)
    repeat = 1 if args.quick else max(1, args.repeat)
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]

    # correctness first
    cap = capsule()
    sk = curve_skeleton(cap)
    deg = sk.degrees
    if not (len(sk.edges) == len(sk.nodes) - 1 and deg.max() <= 2 and np.abs(sk.nodes[:, :2]).max() < 0.05):
        raise SystemExit("correctness: the capsule's skeleton is not a segment on its axis")
    variants = [("default (simplify_to=2000)", {})]
    if args.full_res:
        variants.append(("full resolution (simplify_to=None)", {"simplify_to": None}))
    results = []
    for n in tqdm(sizes, desc="sizes"):
        mesh = generate_model("humanoid", 0, 1, n_vertices=n)
        for label, params in variants:
            form = canonical_form(mesh, "skeleton", device=args.device, **params)  # warm-up + check
            ok = (np.array_equal(form.faces, mesh.faces) and np.all(np.isfinite(form.vertices)))
            dist = edge_length_distortion(mesh, form)["mean"]
            if not ok or dist >= 0.2:
                raise SystemExit(f"correctness: n={n} {label}: finite/faces {ok}, edge distortion {dist:.3f}")
            times, cpu = [], []
            for _ in range(repeat):
                t0, c0 = time.perf_counter(), time.process_time()
                canonical_form(mesh, "skeleton", device=args.device, **params)
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            st = _stages(mesh, args.device, params.get("simplify_to", 2000))
            results.append({"n_vertices": mesh.n_vertices, "variant": label, "median_s": statistics.median(times),
                            "min_s": min(times), "max_s": max(times), "repeat": repeat,
                            "cpu_median_s": statistics.median(cpu),
                            "edge_distortion": dist, **st})
    import warp

    head = {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "device": args.device, "cpu": cpu_model(), "python": platform.python_version(),
            "numpy": np.__version__, "scipy": __import__("scipy").__version__, "warp": warp.__version__,
            "command": "python bench/bench_skeleton.py " + " ".join(argv if argv is not None else sys.argv[1:])}
    lines = [f"# skeleton canonical form ({head['date']})", "", f"`{head['command']}`", "",
             f"device {args.device}; CPU {head['cpu']}; numpy {head['numpy']}, scipy {head['scipy']},"
             f" warp {head['warp']}", "", f"Paper: {PAPER_TABLE7}.", "",
             "| vertices | variant | row median s (min-max, runs) | process CPU s | skeleton s | SMACOF s | deform s | nodes |"
             " contraction | edge distortion |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in results:
        lines.append(f"| {r['n_vertices']} | {r['variant']} | {r['median_s']:.2f} ({r['min_s']:.2f}-{r['max_s']:.2f},"
                     f" {r['repeat']}) | {r['cpu_median_s']:.2f} | {r['skeleton_s']:.2f} | {r['smacof_s']:.3f} | {r['deform_s']:.2f} |"
                     f" {r['nodes']} | {r['contraction_iters']} it, {r['contraction_stop']} | {r['edge_distortion']:.3f} |")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = args.device.split(":")[0]
    (out / f"bench_skeleton_{tag}.md").write_text("\n".join(lines) + "\n")
    (out / f"bench_skeleton_{tag}.json").write_text(json.dumps({**head, "results": results}, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
