"""The paper's tables for one (data set, protocol): Markdown, CSV and JSON.

* Tables 1-5 format: one retrieval table a framework, methods as rows in the
  registry's (the paper's) order, NN FT ST E DCG as mean +- sd over the
  codebook seeds, the models ranked and the forms that failed; the paper's
  nearest figures beneath (:func:`paper.retrieval_reference`).
* Table 6 (data sets whose pose labels are shared across classes): the
  fraction of wrong nearest neighbours that share the query's pose.
* Table 7: seconds per model per method, the mean vertices the method ran
  on, failures, the device, the CPU model / GPU name, and the paper's
  seconds per model beside ours with the ratio (paper / ours, a speed-up
  on different meshes and machines: read as scale, not as a like-for-like
  race).

Every figure also goes, per seed, to ``retrieval_per_seed.csv`` and
``results.json`` at full precision.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from . import paper
from .cache import atomic_write_text
from .frameworks import METRICS

__all__ = ["write_tables", "timing_rows", "side_by_side"]


def _pm(mu, sd, n_seeds):
    return f"{mu:.2f}" if n_seeds == 1 else f"{mu:.2f} ± {sd:.2f}"


def _csv(path: Path, header, rows):
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _fmt_ref(v):
    if isinstance(v, tuple):
        return f"{v[0]:.2f}–{v[1]:.2f}"
    return f"{v:.2f}"


def retrieval_table(fkey, flabel, methods, results, fw_failures, seeds, labels_of, ds) -> list:
    n_seeds = len(seeds)
    lines = [f"## Retrieval: {flabel} (the paper's Tables 1-5 format)", "",
             f"Mean ± sd over {n_seeds} codebook seed(s) {list(seeds)}" if n_seeds > 1 else
             f"One codebook seed ({seeds[0]}).", "",
             "| Method | NN | FT | ST | E | DCG | models | failed forms |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    fails = {m: msg for fl, m, msg in fw_failures if fl == flabel}
    for m in methods:
        r = results.get((fkey, m))
        if r is None:
            why = fails.get(m, "not run")
            lines.append(f"| {labels_of[m]} | failed: {why.splitlines()[0][:80]} | | | | | | |")
            continue
        cells = " | ".join(_pm(r.mean(k), r.sd(k), n_seeds) for k in METRICS)
        lines.append(f"| {labels_of[m]} | {cells} | {r.n} | {r.failed_forms} |")
    refs = [x for x in paper.retrieval_reference(ds.info.get("layout"), ds.name) if x[1] == fkey]
    if refs:
        lines += ["", "The paper's figures (for scale; other data, other machines):", ""]
        for title, _, rows in refs:
            for row, vals in rows.items():
                lab = labels_of.get(row, row)
                lines.append(f"- {title}, {lab}: " + ", ".join(f"{k.upper()} {_fmt_ref(v)}" for k, v in vals.items()))
        lines.append(f"  ({paper.SOURCE})")
    return lines + [""]


def timing_rows(methods, info) -> dict:
    """``{method: {"mean_s", "median_s", "max_s", "models", "mean_vertices", "failed"}}`` (Table 7)."""
    rows = {}
    for m in methods:
        secs = np.array([x["seconds"] for x in info[m] if x["status"] == "done"], dtype=float)
        nv = np.array([x["n_used"] for x in info[m] if x["status"] == "done"], dtype=float)
        failed = sum(1 for x in info[m] if x["status"] == "failed")
        missing = sum(1 for x in info[m] if x["status"] == "missing")
        rows[m] = {"mean_s": float(secs.mean()) if secs.size else None,
                   "median_s": float(np.median(secs)) if secs.size else None,
                   "max_s": float(secs.max()) if secs.size else None, "models": int(secs.size),
                   "mean_vertices": float(nv.mean()) if nv.size else None, "failed": failed, "missing": missing}
    return rows


def timing_table(methods, trows, labels_of, meta) -> list:
    lines = ["## Time per model (the paper's Table 7 format)", "",
             f"Device: {meta['device_name']}; CPU: {meta['cpu']}; {meta['jobs']} job(s)"
             f"{'; scheduler ' + meta['scheduler'] if meta.get('scheduler') else ''}; protocol {meta['protocol']}.",
             "Seconds of the method alone (loading and the paper protocol's decimation not counted).", "",
             "| Method | s/model (mean) | median | max | models | mean vertices | failed |"
             " paper s/model | paper / ours |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for m in methods:
        t = trows[m]
        ref = paper.TABLE7_SECONDS.get(m)
        ref_s = "-" if ref is None else (f"{ref[0]:g}" if ref[0] == ref[1] else f"{ref[0]:g}–{ref[1]:g}")
        if t["mean_s"] is None:
            lines.append(f"| {labels_of[m]} | - | - | - | 0 | - | {t['failed']} | {ref_s} | - |")
            continue
        if ref is None or t["mean_s"] <= 0:
            ratio = "-"
        else:
            lo, hi = ref[0] / t["mean_s"], ref[1] / t["mean_s"]
            ratio = f"{lo:.3g}" if lo == hi else f"{lo:.3g}–{hi:.3g}"
        lines.append(f"| {labels_of[m]} | {t['mean_s']:.3f} | {t['median_s']:.3f} | {t['max_s']:.3f} |"
                     f" {t['models']} | {t['mean_vertices']:.0f} | {t['failed']} | {ref_s} | {ratio} |")
    sizes = ", ".join(f"{k} ~{v:,}" for k, v in paper.TABLE7_MESH_VERTICES.items())
    lines += ["", f"The paper's meshes: {sizes} vertices; its all-pairs MDS rows ran on meshes simplified to"
              " 2,000 vertices. " + f"({paper.SOURCE})", ""]
    return lines


def pose_table(fkey_labels, methods, results, labels_of, seeds) -> list:
    lines = ["## Wrong nearest neighbours in the query's pose (the paper's Table 6)", "",
             "| Framework | Method | same pose / wrong NN (seed %d) | fraction | chance |" % seeds[0],
             "| --- | --- | --- | --- | --- |"]
    for fkey, flabel in fkey_labels:
        for m in methods:
            r = results.get((fkey, m))
            if r is None or not r.pose:
                continue
            pcs = list(r.pose.values())
            p0 = r.pose[seeds[0]]
            fr = [pc.fraction for pc in pcs if pc.n_wrong]
            frac = "-" if not fr else _pm(float(np.mean(fr)), float(np.std(fr)), len(fr))
            lines.append(f"| {flabel} | {labels_of[m]} | {p0.n_same_pose} / {p0.n_wrong} | {frac} | {p0.chance:.2f} |")
    lo, hi = paper.TABLE6_REFERENCE["most rows"]
    glo, ghi = paper.TABLE6_REFERENCE["gps"]
    lines += ["", f"The paper (human sets): {lo:.0%}–{hi:.0%} of wrong nearest neighbours share the query's pose"
              f" (GPS: {glo:.0%}–{ghi:.0%}). ({paper.SOURCE})", ""]
    return lines


def write_tables(out: Path, ds, methods, info, results, frameworks, fw_failures, load_failures, seeds, meta,
                 shared_poses: bool) -> dict:
    """Write every table of one (data set, protocol) under ``out``.  Returns ``{title: relative path}``."""
    from canonforms.canon import METHODS

    labels_of = {m: METHODS[m].label if m in METHODS else m for m in methods}
    labels_of.update({"original": "Original", "constrained_mds": "Constrained MDS", "yusuf": "Yusuf"})
    written = {}
    md = [f"# canonforms benchmark: {ds.name}, protocol {meta['protocol']}", ""]
    md += [f"- {k}: {v}" for k, v in meta.items()] + [""]
    # Tables 1-5 format, one a framework
    rows_csv, rows_seed = [], []
    for fkey, (flabel, _) in frameworks.items():
        t = retrieval_table(fkey, flabel, methods, results, fw_failures, seeds, labels_of, ds)
        atomic_write_text(out / f"table_retrieval_{fkey}.md", "\n".join(t))
        written[f"Retrieval, {flabel} (Tables 1-5 format)"] = f"table_retrieval_{fkey}.md"
        md += t
        for m in methods:
            r = results.get((fkey, m))
            if r is None:
                rows_csv.append([fkey, m, 0, "", *[""] * 10])
                continue
            rows_csv.append([fkey, m, r.n, r.failed_forms] + [x for k in METRICS for x in (r.mean(k), r.sd(k))])
            for s, sc in r.per_seed.items():
                rows_seed.append([fkey, m, s, r.n] + [getattr(sc, k) for k in METRICS])
    _csv(out / "retrieval.csv", ["framework", "method", "n", "failed_forms"]
         + [f"{k.upper()}_{x}" for k in METRICS for x in ("mean", "sd")], rows_csv)
    _csv(out / "retrieval_per_seed.csv", ["framework", "method", "seed", "n"] + [k.upper() for k in METRICS], rows_seed)
    written["Retrieval, every framework (CSV, mean and sd)"] = "retrieval.csv"
    written["Retrieval, every seed (CSV)"] = "retrieval_per_seed.csv"
    # Table 6
    if shared_poses:
        t = pose_table([(k, v[0]) for k, v in frameworks.items()], methods, results, labels_of, seeds)
        atomic_write_text(out / "table6_pose.md", "\n".join(t))
        written["Table 6, wrong neighbours in the query's pose"] = "table6_pose.md"
        md += t
        _csv(out / "poses.csv", ["model", "class", "pose"],
             [[mm.name, c, int(p)] for mm, c, p in zip(ds.meshes, ds.labels, ds.poses)])
        prow = []
        for fkey in frameworks:
            for m in methods:
                r = results.get((fkey, m))
                for s, pc in (r.pose.items() if r is not None else []):
                    prow.append([fkey, m, s, pc.n_wrong, pc.n_same_pose, pc.fraction, pc.chance])
        _csv(out / "pose_confusion.csv", ["framework", "method", "seed", "n_wrong", "n_same_pose", "fraction",
                                          "chance"], prow)
        written["Table 6 (CSV)"] = "pose_confusion.csv"
    # Table 7
    trows = timing_rows(methods, info)
    t = timing_table(methods, trows, labels_of, meta)
    atomic_write_text(out / "table7_timing.md", "\n".join(t))
    written["Table 7, seconds per model"] = "table7_timing.md"
    md += t
    _csv(out / "timings.csv", ["method", "mean_s", "median_s", "max_s", "models", "mean_vertices", "failed",
                               "paper_lo_s", "paper_hi_s"],
         [[m, *(trows[m][k] for k in ("mean_s", "median_s", "max_s", "models", "mean_vertices", "failed")),
           *(paper.TABLE7_SECONDS.get(m) or ("", ""))] for m in methods])
    written["Table 7 (CSV)"] = "timings.csv"
    # failures
    md += ["## Failures", ""]
    fl = [f"- load {p}: {why}" for p, why in load_failures]
    for m in methods:
        for i, x in enumerate(info[m]):
            if x["status"] == "failed":
                fl.append(f"- {labels_of[m]} on {ds.meshes[i].name}: {x['message'].splitlines()[0]}")
    fl += [f"- {f} on the {m} forms: {msg.splitlines()[0]}" for f, m, msg in fw_failures]
    n_form_fail = sum(1 for m in methods for x in info[m] if x["status"] == "failed")
    md += (fl or ["none"]) + ["", f"Form failures: {n_form_fail}; framework failures: {len(fw_failures)};"
                               " full errors in log.txt.", ""]
    atomic_write_text(out / "results.md", "\n".join(md))
    written["All tables (one page)"] = "results.md"
    js = {"meta": meta, "seeds": list(seeds),
          "retrieval": {f"{k[0]}/{k[1]}": v.as_dict() for k, v in results.items()},
          "timing": trows,
          "paper": {"table7_seconds": paper.TABLE7_SECONDS, "source": paper.SOURCE},
          "models": [{"name": mm.name, "class": str(c), "pose": None if ds.poses is None else int(ds.poses[i])}
                     for i, (mm, c) in enumerate(zip(ds.meshes, ds.labels))],
          "seconds_per_model": {m: [x["seconds"] if x["status"] == "done" else None for x in info[m]] for m in methods},
          "vertices_used": {m: [x["n_used"] for x in info[m]] for m in methods},
          "failures": [{"mesh": ds.meshes[i].name, "method": m, "error": x["message"]}
                       for m in methods for i, x in enumerate(info[m]) if x["status"] == "failed"]
                      + [{"file": p, "error": why} for p, why in load_failures]
                      + [{"framework": f, "method": m, "error": msg} for f, m, msg in fw_failures]}
    atomic_write_text(out / "results.json", json.dumps(js, indent=1, default=_json_default))
    written["Everything at full precision (JSON)"] = "results.json"
    return written


def side_by_side(label, by_protocol: dict, methods, frameworks) -> list:
    """Markdown comparing the protocols of one data set: NN / FT per framework and seconds, vertices."""
    from canonforms.canon import METHODS

    prots = list(by_protocol)
    head = ["Method"]
    for fkey, (flabel, _) in frameworks.items():
        head += [f"{flabel} NN / FT ({p})" for p in prots]
    head += [f"s/model ({p})" for p in prots] + [f"vertices ({p})" for p in prots]
    lines = [f"### {label}: protocols side by side", "", "| " + " | ".join(head) + " |",
             "|" + " --- |" * len(head)]
    for m in methods:
        cells = [METHODS[m].label if m in METHODS else m]
        for fkey in frameworks:
            for p in prots:
                r = by_protocol[p]["results"].get((fkey, m))
                cells.append("failed" if r is None else f"{r.mean('nn'):.2f} / {r.mean('ft'):.2f}")
        for p in prots:
            t = by_protocol[p]["timing"][m]
            cells.append("-" if t["mean_s"] is None else f"{t['mean_s']:.3f}")
        for p in prots:
            t = by_protocol[p]["timing"][m]
            cells.append("-" if t["mean_vertices"] is None else f"{t['mean_vertices']:.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    return lines + [""]


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)
