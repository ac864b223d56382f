"""Run both Euclidean rows over every mesh of the built-in data set (plain, noise, topo_noise).

    python bench/check_euclidean.py [--device cpu]

For each variant and row: every form must be finite with the input's faces
(a failure is listed, not fatal); reports the mean and worst per-mesh mean
relative edge-length error (:func:`~canonforms.canon.quality.edge_length_distortion`),
the pose residual of every pair of poses of one subject (original vs form,
:func:`~canonforms.canon.quality.pose_residual`) and the seconds a model.
Writes ``bench/results/check_euclidean.md`` / ``.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from canonforms.canon import canonical_form
from canonforms.canon.quality import edge_length_distortion, pose_residual
from canonforms.retrieval import load_dataset
from tune_euclidean import cpu_model, pose_pairs

ROWS = ("euclidean_random", "euclidean_normalised")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--variants", default="none,noise,topo_noise")
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args()
    rows, failures = [], []
    for variant in args.variants.split(","):
        var = None if variant == "none" else variant
        ds = load_dataset("synthetic", variant=var, progress=False)
        pairs = pose_pairs(ds)
        # topo_noise re-meshes each model (fused limbs): no two poses share faces there, no residual
        pr0 = (float(np.mean([pose_residual(ds.meshes[a].vertices, ds.meshes[b].vertices) for a, b in pairs]))
               if pairs else None)
        for method in ROWS:
            forms, edge, t0 = {}, [], time.perf_counter()
            for k, m in enumerate(tqdm(ds.meshes, desc=f"{variant} {method}")):
                try:
                    f = canonical_form(m, method, device=args.device)
                    if not (np.all(np.isfinite(f.vertices)) and np.array_equal(f.faces, m.faces)):
                        raise RuntimeError("non-finite form or changed faces")
                except Exception as exc:  # recorded, not fatal
                    failures.append({"variant": variant, "method": method, "mesh": m.name, "error": repr(exc)})
                    continue
                forms[k] = f
                edge.append(edge_length_distortion(m, f)["mean"])
            sec = (time.perf_counter() - t0) / len(ds.meshes)
            ok = [(a, b) for a, b in pairs if a in forms and b in forms]
            pr1 = float(np.mean([pose_residual(forms[a].vertices, forms[b].vertices) for a, b in ok])) if ok else None
            row = {"variant": variant, "method": method, "meshes": len(ds.meshes), "ok": len(forms),
                   "edge_mean": float(np.mean(edge)), "edge_worst": float(np.max(edge)),
                   "pose_residual_original": pr0, "pose_residual_form": pr1, "pose_pairs": len(ok),
                   "seconds_per_model": sec}
            rows.append(row)
            print(json.dumps(row), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    info = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "cpu": cpu_model(),
            "load_average": os.getloadavg(), "device": args.device}
    (out / "check_euclidean.json").write_text(json.dumps({"info": info, "rows": rows, "failures": failures}, indent=1))
    lines = [f"# Euclidean rows over the built-in data set ({info['date']}, CPU {info['cpu']}, device {args.device},"
             f" load average {info['load_average'][0]:.1f})", "",
             "| variant | method | ok / meshes | edge err mean | edge err worst mesh | pose res. original | pose res. form | s/model |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        pr = lambda x: "n/a" if x is None else f"{x:.4f}"  # noqa: E731
        lines.append(f"| {r['variant']} | {r['method']} | {r['ok']} / {r['meshes']} | {r['edge_mean']:.4f} |"
                     f" {r['edge_worst']:.4f} | {pr(r['pose_residual_original'])} | {pr(r['pose_residual_form'])} |"
                     f" {r['seconds_per_model']:.3f} |")
    lines += ["", f"failures: {len(failures)}"] + [f"- {f}" for f in failures]
    (out / "check_euclidean.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
