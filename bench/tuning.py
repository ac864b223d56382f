"""What the parameter searches share (bench/tune_euclidean.py, bench/tune_unfold.py).

For one method and one parameter, every value of a small grid gets:

* the forms of every mesh of ``load_dataset("synthetic")`` and their CM-BOF
  retrieval scores (NN, FT, ST, DCG) under ``n_codebooks`` codebooks
  (seeds ``0 .. n_codebooks - 1``, ``retrieval.cmbof.CMBOF``): the mean and
  the spread (population standard deviation) over the codebooks; the SIFT
  features are computed once a grid point, only the codebook changes;
* the mean and the worst per-mesh mean relative edge-length error
  (:func:`~canonforms.canon.quality.edge_length_distortion`, after the best
  uniform scale) and the largest single-edge error over the set;
* the pose residual of same-subject pairs: ``generate_model(cls, 0, 0)``
  against ``generate_model(cls, 0, 1)`` of every class (shared
  connectivity; the data set itself holds one pose a subject), original
  and form, after similarity alignment
  (:func:`~canonforms.canon.quality.pose_residual`).

The originals (no canonical form) are scored the same way first.  Results go
to ``bench/results/tune_<method>.md`` / ``.json``.
"""

from __future__ import annotations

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

METRICS = ("nn", "ft", "st", "dcg")


def pose_pairs(ds):
    """``(a, b)`` meshes: poses 0 and 1 of subject 0 of every class of ``ds`` (shared connectivity)."""
    return [(generate_model(c, 0, 0), generate_model(c, 0, 1)) for c in sorted(set(ds.labels))]


def cmbof_scores(meshes, labels, *, device, n_codebooks):
    """Mean and spread over ``n_codebooks`` codebooks of the CM-BOF scores."""
    from canonforms.retrieval import CMBOF, evaluate

    cm = CMBOF(device=device, progress=False, n_codebooks=n_codebooks, random_state=0)
    cm.distance_matrix(meshes)
    sc = [evaluate(D, labels) for D in cm.distance_matrices_]
    out = {}
    for k in METRICS:
        v = np.array([getattr(s, k) for s in sc])
        out[k], out[k + "_sd"], out[k + "_all"] = float(v.mean()), float(v.std()), v.tolist()
    return out


def run_grid(method, param, values, *, device="cpu", variant=None, n_codebooks=3, cmbof=True,
             out="bench/results", fixed=None, command="", score_original=True):
    fixed = dict(fixed or {})
    ds = load_dataset("synthetic", variant=variant, progress=False)
    pairs = pose_pairs(ds)
    rows = [{"value": None, "label": "original", "edge_mean": 0.0, "edge_worst_mesh": 0.0, "edge_max": 0.0,
             "pose_residual": float(np.mean([pose_residual(a, b) for a, b in pairs]))}]
    if cmbof and score_original:
        rows[0].update(cmbof_scores(ds.meshes, ds.labels, device=device, n_codebooks=n_codebooks))
    print(rows[0], flush=True)
    for v in values:
        kw = {**fixed, param: v}
        t0 = time.perf_counter()
        forms = [canonical_form(m, method, device=device, **kw) for m in tqdm(ds.meshes, desc=f"{param}={v:g}")]
        sec = (time.perf_counter() - t0) / len(forms)
        ed = [edge_length_distortion(m, f) for m, f in zip(ds.meshes, forms)]
        pr = [pose_residual(canonical_form(a, method, device=device, **kw).vertices,
                            canonical_form(b, method, device=device, **kw).vertices) for a, b in pairs]
        row = {"value": float(v), "label": method, "seconds_per_model": sec,
               "edge_mean": float(np.mean([e["mean"] for e in ed])),
               "edge_worst_mesh": float(np.max([e["mean"] for e in ed])),
               "edge_max": float(np.max([e["max"] for e in ed])),
               "pose_residual": float(np.mean(pr))}
        if cmbof:
            row.update(cmbof_scores(forms, ds.labels, device=device, n_codebooks=n_codebooks))
        rows.append(row)
        print(row, flush=True)
    outp = Path(out)
    outp.mkdir(parents=True, exist_ok=True)
    stem = f"tune_{method}" + (f"_{variant}" if variant else "")
    head = (f"# {param} search, {method} ({ds.name}, {len(ds.meshes)} meshes; pose residual over {len(pairs)}"
            f" same-subject pairs)\n\n{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; CPU {cpu_model()};"
            f" device {device}; CM-BOF over {n_codebooks} codebook seeds (mean ± sd); fixed {fixed or '{}'}\n\n"
            f"command: `{command}`\n\n")
    cols = [param, "edge_mean", "edge_worst_mesh", "edge_max", "pose_residual"]
    lines = ["| " + " | ".join(cols + (list(METRICS) if cmbof else [])) + " |",
             "|" + "---|" * (len(cols) + (len(METRICS) if cmbof else 0))]
    for r in rows:
        cells = ["original" if r["value"] is None else f"{r['value']:g}"]
        cells += [f"{r[c]:.4f}" for c in cols[1:]]
        if cmbof:
            cells += [f"{r[k]:.4f} ± {r[k + '_sd']:.4f}" if k in r else "-" for k in METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    (outp / f"{stem}.md").write_text(head + "\n".join(lines) + "\n")
    (outp / f"{stem}.json").write_text(json.dumps({"param": param, "fixed": fixed, "rows": rows}, indent=1))
    print("\n".join(lines))
    return rows
