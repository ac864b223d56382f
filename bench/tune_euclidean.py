"""Tune ``beta`` of the Euclidean canonical forms on the built-in data set.

    python bench/tune_euclidean.py --method euclidean_random --betas 0.3,1,3,10 [--cmbof]

For every ``beta``: the forms of every mesh of ``load_dataset("synthetic")``,
then (always) the mean relative edge-length error
(:func:`~canonforms.canon.quality.edge_length_distortion`) and the pose
residual of every pair of poses of one subject (shared connectivity,
:func:`~canonforms.canon.quality.pose_residual`, original vs form), and with
``--cmbof`` the CM-BOF retrieval scores (NN, FT, ST, DCG).  Writes
``bench/results/tune_<method>.md`` / ``.json``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from canonforms.canon import canonical_form
from canonforms.canon.quality import edge_length_distortion, pose_residual
from canonforms.retrieval import load_dataset

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model  # noqa: E402  (bench/common.py)


def pose_pairs(ds):
    """Index pairs (a, b) of two poses of one subject with identical faces."""
    out = []
    by_subject = {}
    for k, s in enumerate(ds.subjects):
        by_subject.setdefault(s, []).append(k)
    for ks in by_subject.values():
        for a, b in itertools.combinations(ks, 2):
            if np.array_equal(ds.meshes[a].faces, ds.meshes[b].faces):
                out.append((a, b))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", default="euclidean_random")
    ap.add_argument("--betas", default="0.3,1,3,10")
    ap.add_argument("--variant", default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--cmbof", action="store_true", help="also score CM-BOF retrieval (slow)")
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args()
    ds = load_dataset("synthetic", variant=args.variant, progress=False)
    pairs = pose_pairs(ds)
    pr0 = float(np.mean([pose_residual(ds.meshes[a].vertices, ds.meshes[b].vertices) for a, b in pairs]))
    rows = []
    if args.cmbof:
        from canonforms.retrieval import CMBOF, evaluate

        sc = evaluate(CMBOF(device=args.device, progress=False).distance_matrix(ds.meshes), ds.labels)
        rows.append({"beta": None, "label": "original", "pose_residual": pr0, "edge_mean": 0.0,
                     "nn": sc.nn, "ft": sc.ft, "st": sc.st, "dcg": sc.dcg})
    for beta in [float(b) for b in args.betas.split(",")]:
        t0 = time.perf_counter()
        forms = [canonical_form(m, args.method, beta=beta, device=args.device)
                 for m in tqdm(ds.meshes, desc=f"beta={beta:g}")]
        sec = (time.perf_counter() - t0) / len(forms)
        row = {"beta": beta, "label": args.method, "seconds_per_model": sec,
               "edge_mean": float(np.mean([edge_length_distortion(m, f)["mean"] for m, f in zip(ds.meshes, forms)])),
               "pose_residual": float(np.mean([pose_residual(forms[a].vertices, forms[b].vertices) for a, b in pairs]))}
        if args.cmbof:
            sc = evaluate(CMBOF(device=args.device, progress=False).distance_matrix(forms), ds.labels)
            row.update(nn=sc.nn, ft=sc.ft, st=sc.st, dcg=sc.dcg)
        rows.append(row)
        print(row, flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"tune_{args.method}" + (f"_{args.variant}" if args.variant else "")
    head = (f"# beta search, {args.method} ({ds.name}, {len(ds.meshes)} meshes, {len(pairs)} pose pairs)\n\n"
            f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; CPU {cpu_model()}; device {args.device}\n\n"
            f"pose residual of the originals: {pr0:.4f}\n\n")
    cols = ["beta", "edge_mean", "pose_residual", "seconds_per_model"] + (["nn", "ft", "st", "dcg"] if args.cmbof else [])
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join("-" if r.get(c) is None else (f"{r[c]:.4g}" if isinstance(r[c], float) else str(r[c]))
                                       for c in cols) + " |")
    (out / f"{stem}.md").write_text(head + "\n".join(lines) + "\n")
    (out / f"{stem}.json").write_text(json.dumps({"pose_residual_original": pr0, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
