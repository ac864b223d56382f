"""Run liu and yusuf over the built-in synthetic set (and yusuf over topo_noise): finiteness, faces, edge lengths, pose residual.

    python bench/report_unfold.py [--device cpu] [--out bench/results/report_unfold_cpu.md]

Pose residual: same-subject pairs (poses 0 and 1, shared connectivity,
``generate_model(..., remesh=False)``) of every class, next to classic MDS and
the input.  topo_noise models are re-meshed (no shared connectivity): for them
(``--topo-pairs``) the fused pose-1 model's vertices are matched to their
nearest vertex of the clean pose-1 model (same body, same pose, so the match
is geometric ground truth away from the bridge), and the form of the fused
pose 1 is compared with the clean pose 0's through that map, next to the
clean pair's residual.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from canonforms.canon import canonical_form
from canonforms.canon.quality import edge_length_distortion, pose_residual
from canonforms.retrieval import load_dataset
from canonforms.retrieval.synthetic import generate_model

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model  # noqa: E402  (bench/common.py)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--out", default=None)
    ap.add_argument("--topo-pairs", action="store_true", help="only the topo_noise pose-residual table")
    args = ap.parse_args()
    if args.topo_pairs:
        return topo_pairs(args)
    out = Path(args.out or f"bench/results/report_unfold_{args.device.replace(':', '')}.md")
    rows, summary = [], {}
    for variant, methods in ((None, ("yusuf", "liu")), ("topo_noise", ("yusuf",))):
        ds = load_dataset("synthetic", variant=variant, progress=False)
        for meth in methods:
            dist, bad, t = [], [], []
            for m in tqdm(ds.meshes, desc=f"{meth} {variant or 'clean'}"):
                t0 = time.perf_counter()
                try:
                    f = canonical_form(m, meth, device=args.device)
                except Exception as exc:  # recorded, not fatal
                    bad.append(f"{m.name}: {exc}")
                    continue
                t.append(time.perf_counter() - t0)
                if not (np.array_equal(f.faces, m.faces) and np.all(np.isfinite(f.vertices))):
                    bad.append(f"{m.name}: not finite or faces changed")
                dist.append(edge_length_distortion(m, f)["mean"])
            summary[f"{meth}/{variant or 'clean'}"] = dict(n=len(ds.meshes), failures=bad, edge_mean=float(np.mean(dist)),
                                                          edge_max_of_means=float(np.max(dist)), sec_median=float(np.median(t)))
    classes = sorted(set(load_dataset("synthetic", progress=False).labels))
    for cls in tqdm(classes, desc="pose pairs"):
        a, b = generate_model(cls, 0, 0), generate_model(cls, 0, 1)
        r = dict(cls=cls, input=pose_residual(a, b))
        for meth in ("classic_mds", "yusuf", "liu"):
            r[meth] = pose_residual(canonical_form(a, meth, device=args.device).vertices,
                                    canonical_form(b, meth, device=args.device).vertices)
        rows.append(r)
    out.parent.mkdir(parents=True, exist_ok=True)
    lines = [f"# liu / yusuf over the synthetic set ({time.strftime('%Y-%m-%d', time.gmtime())})", "",
             f"device {args.device}; CPU {cpu_model()}; command `python bench/report_unfold.py --device {args.device}`", "",
             "| method / variant | meshes | failures | mean edge distortion | worst mesh | median s |", "|---|---|---|---|---|---|"]
    for k, v in summary.items():
        lines.append(f"| {k} | {v['n']} | {len(v['failures'])} | {v['edge_mean']:.3f} | {v['edge_max_of_means']:.3f} | {v['sec_median']:.2f} |")
    lines += ["", "Pose residual of same-subject pairs (poses 0, 1; shared connectivity):", "",
              "| class | input | classic_mds | yusuf | liu |", "|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['cls']} | {r['input']:.3f} | {r['classic_mds']:.3f} | {r['yusuf']:.3f} | {r['liu']:.3f} |")
    mean = {k: float(np.mean([r[k] for r in rows])) for k in ("input", "classic_mds", "yusuf", "liu")}
    lines.append(f"| **mean** | {mean['input']:.3f} | {mean['classic_mds']:.3f} | {mean['yusuf']:.3f} | {mean['liu']:.3f} |")
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(dict(summary=summary, pose=rows, mean=mean), indent=1))
    print("\n".join(lines))


def topo_pairs(args):
    from scipy.spatial import cKDTree

    out = Path(args.out or f"bench/results/report_unfold_topo_{args.device.replace(':', '')}.md")
    classes = sorted(set(load_dataset("synthetic", progress=False).labels))
    rows = []
    for cls in tqdm(classes, desc="topo pairs"):
        a, b = generate_model(cls, 0, 0), generate_model(cls, 0, 1)
        t = generate_model(cls, 0, 1, variant="topo_noise")
        nn = cKDTree(b.vertices).query(t.vertices)[1]  # fused pose 1 -> clean pose 1 (= clean pose 0 indices)
        r = dict(cls=cls, input_clean=pose_residual(a, b), input_topo=pose_residual(t.vertices, a.vertices[nn]))
        for meth in ("classic_mds", "yusuf"):
            fa = canonical_form(a, meth, device=args.device).vertices
            fb = canonical_form(b, meth, device=args.device).vertices
            ft = canonical_form(t, meth, device=args.device).vertices
            r[f"{meth}_clean"] = pose_residual(fa, fb)
            r[f"{meth}_topo"] = pose_residual(ft, fa[nn])
        rows.append(r)
    keys = ("input_clean", "input_topo", "classic_mds_clean", "classic_mds_topo", "yusuf_clean", "yusuf_topo")
    lines = [f"# Pose residual with topological noise ({time.strftime('%Y-%m-%d', time.gmtime())})", "",
             f"device {args.device}; CPU {cpu_model()}; command `python bench/report_unfold.py --topo-pairs --device {args.device}`",
             "", "clean: poses 0 / 1 (shared connectivity); topo: fused pose 1 against clean pose 0 through the"
             " nearest-vertex map of pose 1", "", "| class | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for r in rows:
        lines.append(f"| {r['cls']} | " + " | ".join(f"{r[k]:.3f}" for k in keys) + " |")
    lines.append("| **mean** | " + " | ".join(f"{np.mean([r[k] for r in rows]):.3f}" for k in keys) + " |")
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(rows, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
