#!/usr/bin/env python3
"""The canonical-forms benchmark (Pickup et al. 2018) on one data set.

    python bench/run.py --device cpu                 # built-in synthetic data set
    python bench/run.py --device cpu --dataset synthetic_humans   # shared poses: also Table 6
    python bench/run.py --dataset /data/SHREC15 --layout shrec15 --methods ls_mds,gps

Pipeline: data set -> every registered method on every mesh (cached, resumable,
failures recorded, fanned out over local processes or a Dask cluster) ->
every retrieval framework on every method's forms -> PSB metrics.

Writes under ``--out`` (default ``out/bench``):

* ``results.md``   the paper-style tables (NN FT ST E DCG per method and framework),
                   the timing table (seconds per model per method) and failures
* ``retrieval.csv``, ``timings.csv``, ``results.json`` (full precision)
* ``poses.csv`` and ``pose_confusion.csv`` when the data set's pose labels are
  shared across classes (``synthetic_humans``, FAUST): each model's pose, and
  the paper's Table 6 (fraction of wrong nearest neighbours in the query's pose)
* ``pr_<framework>.png`` precision-recall curves, ``gallery.png`` canonical forms
  (like the paper's Fig. 6)
* ``distances/<framework>_<method>.psb`` PSB binary matrices (psbTable-compatible)
  and ``<dataset>.cla``
* ``cache/`` canonical forms keyed by (mesh, method, parameters, code version):
  a rerun skips finished work, an interrupted run resumes.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import hashlib
import json
import os
import platform
import sys
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model  # noqa: E402  (bench/common.py)

ROOT = Path(__file__).resolve().parents[1]

#: framework keywords of the default run: 3DSP on a 128^3 grid (the library's and the paper's
#: default is 256^3, eight times the voxels; pass --fw-options '{"3dsp": {"resolution": 256}}')
DEFAULT_FW_OPTIONS = {"3dsp": {"resolution": 128}}


# ----------------------------------------------------------------------------- code version

def code_version() -> str:
    """Hash of the library sources: a code change invalidates cached forms."""
    h = hashlib.sha1()
    for folder in ("canon", "kernels"):
        base = _package_dir(folder)
        for p in sorted(base.rglob("*")):
            if p.suffix in (".py", ".cl") and "__pycache__" not in p.parts:
                h.update(str(p.relative_to(base)).encode())
                h.update(p.read_bytes())
    return h.hexdigest()[:12]


def _package_dir(folder: str) -> Path:
    import importlib

    mod = importlib.import_module(f"canonforms.{folder}")
    return Path(mod.__file__).resolve().parent


# ----------------------------------------------------------------------------- workers

def _form_key(mesh, method: str, params: dict, version: str) -> str:
    blob = json.dumps({"mesh": mesh.fingerprint, "method": method, "params": params,
                       "version": version}, sort_keys=True, default=str)
    return hashlib.sha1(blob.encode()).hexdigest()


def _compute_forms(task):
    """Worker: every requested method on one mesh; results go straight to the cache.

    Returns a list of (index, method, status, seconds, message) records.
    """
    idx, V, F, name, methods, device, cache_dir, version, params_by_method, reuse = task
    from canonforms.canon import Mesh
    from canonforms.canon.geodesics import reuse_all_pairs

    mesh = Mesh(V, F, name)
    out = []
    if reuse:
        # classic, LS and non-metric MDS of one mesh share its all-pairs geodesic matrix
        with reuse_all_pairs():
            _forms_of_mesh(idx, mesh, methods, device, cache_dir, version, params_by_method, out)
    else:
        _forms_of_mesh(idx, mesh, methods, device, cache_dir, version, params_by_method, out)
    return out


def _forms_of_mesh(idx, mesh, methods, device, cache_dir, version, params_by_method, out):
    from canonforms.canon import canonical_form

    for method in methods:
        params = params_by_method.get(method, {})
        path = Path(cache_dir) / method / f"{_form_key(mesh, method, params, version)}.npz"
        if path.is_file():
            out.append((idx, method, "cached", None, ""))
            continue
        t0 = time.perf_counter()
        try:
            cf = canonical_form(mesh, method, device=device, **params)
            secs = time.perf_counter() - t0
        except Exception as exc:  # one method failing on one mesh is recorded, not fatal
            msg = f"{type(exc).__name__}: {exc}"
            out.append((idx, method, "failed", time.perf_counter() - t0,
                        msg + "\n" + traceback.format_exc(limit=3)))
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, vertices=cf.vertices, seconds=secs)
        os.replace(tmp, path)  # atomic: an interrupted run never leaves half a file
        out.append((idx, method, "done", secs, ""))


def _load_form(mesh, method, params, cache_dir, version):
    path = Path(cache_dir) / method / f"{_form_key(mesh, method, params, version)}.npz"
    try:
        with np.load(path) as z:
            return mesh.with_vertices(z["vertices"]), float(z["seconds"])
    except (OSError, KeyError, ValueError):
        return None, None


class _DaskPool:
    """ProcessPoolExecutor-like wrapper over a dask.distributed Client."""

    def __init__(self, address):
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise SystemExit("--scheduler needs dask: pip install 'canonforms[dask]'") from exc
        self.client = Client(address)

    def submit(self, fn, *args):
        return self.client.submit(fn, *args, pure=False)

    def as_completed(self, futures):
        from dask.distributed import as_completed as dask_as_completed

        return dask_as_completed(futures)

    def shutdown(self):
        self.client.close()


# ----------------------------------------------------------------------------- stages

def compute_forms(ds, methods, args, cache_dir, version, log):
    from tqdm import tqdm

    params_by_method = {m: {} for m in methods}
    tasks = [
        (i, m.vertices, m.faces, m.name, methods, args.device, str(cache_dir), version, params_by_method,
         args.reuse_geodesics)
        for i, m in enumerate(ds.meshes)
    ]
    records = []
    jobs = args.jobs
    if args.device and not args.device.startswith("cpu") and not args.device.startswith("opencl"):
        jobs = 1  # one GPU: processes would only fight over it
    bar = tqdm(total=len(tasks) * len(methods), desc="canonical forms", unit="form",
               disable=not args.progress)
    if args.scheduler:
        pool = _DaskPool(args.scheduler)
        futures = [pool.submit(_compute_forms, t) for t in tasks]
        it = pool.as_completed(futures)
    elif jobs > 1:
        import multiprocessing as mp

        pool = ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"))
        futures = [pool.submit(_compute_forms, t) for t in tasks]
        it = as_completed(futures)
    else:
        pool, it = None, (t for t in tasks)
    try:
        for item in it:
            recs = _compute_forms(item) if pool is None else item.result()
            for rec in recs:
                records.append(rec)
                if rec[2] == "failed":
                    log(f"FAILED {rec[1]} on {ds.meshes[rec[0]].name}: {rec[4].splitlines()[0]}")
            bar.update(len(recs))
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown()
    return records


def gather(ds, methods, cache_dir, version):
    """forms[method] = list of Mesh or None; seconds[method] = list of float or None."""
    forms, seconds = {}, {}
    for m in methods:
        fs, ss = [], []
        for mesh in ds.meshes:
            f, s = _load_form(mesh, m, {}, cache_dir, version)
            fs.append(f)
            ss.append(s)
        forms[m], seconds[m] = fs, ss
    return forms, seconds


def available_frameworks():
    import canonforms.retrieval as R

    fw = {}
    if hasattr(R, "CMBOF"):
        fw["cmbof"] = ("CM-BOF", R.CMBOF)
    if hasattr(R, "SpatialPyramid3D"):
        fw["3dsp"] = ("3DSP", R.SpatialPyramid3D)
    return fw


def run_retrieval(ds, methods, forms, frameworks, args, out, log, failed: list):
    """Every framework on every method's forms; a framework that fails on a method is appended
    to ``failed`` as ``(framework label, method, message)`` and shown as failed in the tables."""
    from canonforms.retrieval import evaluate, pose_confusion, write_psb_matrix

    results = {}
    (out / "distances").mkdir(parents=True, exist_ok=True)
    for fkey, (flabel, cls) in frameworks.items():
        for m in methods:
            ok = [i for i, f in enumerate(forms[m]) if f is not None]
            if len(ok) < len(ds.meshes):
                log(f"{flabel}/{m}: {len(ds.meshes) - len(ok)} form(s) missing; evaluating on the"
                    f" {len(ok)} that exist (missing models are left out of the ranking)")
            if len(ok) < 2:
                continue
            t0 = time.perf_counter()
            try:
                fw = cls(device=args.device, progress=args.progress, **args.fw_options.get(fkey, {}))
                D = fw.distance_matrix([forms[m][i] for i in ok])
            except Exception as exc:
                log(f"FAILED {flabel} on {m}: {type(exc).__name__}: {exc}")
                failed.append((flabel, m, f"{type(exc).__name__}: {exc}"))
                continue
            secs = time.perf_counter() - t0
            labels = np.asarray(ds.labels)[ok]
            scores = evaluate(D, labels)
            write_psb_matrix(out / "distances" / f"{fkey}_{m}.psb", D)
            results[(fkey, m)] = {"scores": scores, "seconds": secs, "n": len(ok),
                                  "timings": getattr(fw, "timings_", None)}
            if has_shared_poses(ds):
                results[(fkey, m)]["pose_confusion"] = pose_confusion(D, labels, np.asarray(ds.poses)[ok])
            log(f"{flabel:7s} {m:22s} NN {scores.nn:.2f} FT {scores.ft:.2f} ST {scores.st:.2f}"
                f" E {scores.e:.2f} DCG {scores.dcg:.2f}  ({secs:.1f} s)")
            Ds = getattr(fw, "distance_matrices_", None)
            if Ds is not None and len(Ds) > 1:  # n_codebooks > 1: the spread over codebook seeds
                per = [evaluate(Dc, labels) for Dc in Ds]
                spread = {k: (float(np.mean([getattr(p, k) for p in per])), float(np.std([getattr(p, k) for p in per])))
                          for k in ("nn", "ft", "st", "e", "dcg")}
                results[(fkey, m)]["codebook_spread"] = spread
                log(f"{'':7s} {'':22s} over {len(Ds)} codebooks: " + " ".join(
                    f"{k.upper()} {mu:.2f}+-{sd:.2f}" for k, (mu, sd) in spread.items()))
    return results


def has_shared_poses(ds) -> bool:
    """Whether pose labels mean the same articulation across classes (the paper's Table 6 applies)."""
    return ds.poses is not None and bool(ds.info.get("shared_poses") or ds.info.get("layout") == "faust")


def write_pose_tables(out, ds, methods, results, frameworks):
    """``poses.csv`` (model, class, pose) and ``pose_confusion.csv``; the Markdown lines of Table 6."""
    from canonforms.canon import METHODS

    with open(out / "poses.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["model", "class", "pose"])
        for m, c, p in zip(ds.meshes, ds.labels, ds.poses):
            w.writerow([m.name, c, int(p)])
    lines = ["## Wrong nearest neighbours in the query's pose (the paper's Table 6)", "",
             "| Framework | Method | same pose / wrong NN | fraction | chance |", "| --- | --- | --- | --- | --- |"]
    with open(out / "pose_confusion.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["framework", "method", "n_wrong", "n_same_pose", "fraction", "chance"])
        for fkey, (flabel, _) in frameworks.items():
            for m in methods:
                pc = results.get((fkey, m), {}).get("pose_confusion")
                if pc is None:
                    continue
                frac = "-" if pc.n_wrong == 0 else f"{pc.fraction:.2f}"
                lines.append(f"| {flabel} | {METHODS[m].label} | {pc.n_same_pose} / {pc.n_wrong} | {frac} |"
                             f" {pc.chance:.2f} |")
                w.writerow([fkey, m, pc.n_wrong, pc.n_same_pose, pc.fraction, pc.chance])
    return lines + [""]


def gallery(ds, methods, forms, path, per_class=1, max_cols=8, device="cpu"):
    """Depth-shaded renders of one model a class under every method (the paper's Fig. 6)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from canonforms.kernels.raster import render_depth
    from canonforms.retrieval.pose import normalise, pca_rotation

    labels = np.asarray(ds.labels)
    cols, seen = [], {}
    for i, lab in enumerate(labels):
        if seen.get(lab, 0) < per_class:
            seen[lab] = seen.get(lab, 0) + 1
            cols.append(i)
        if len(cols) == max_cols:
            break
    fig, axes = plt.subplots(len(methods), len(cols), figsize=(1.6 * len(cols), 1.6 * len(methods)),
                             squeeze=False)
    view = np.array([[0.0, 0.0, 1.0]])  # along the least-variance axis: the widest silhouette
    for r, m in enumerate(methods):
        for c, i in enumerate(cols):
            ax = axes[r, c]
            ax.set_xticks([])
            ax.set_yticks([])
            f = forms[m][i]
            if f is not None:
                g = normalise(f)[0]
                Vr = g.vertices @ pca_rotation(g.vertices, g.faces).T
                img = render_depth(Vr * 0.95, g.faces, view, resolution=160, device=device)[0]
                ax.imshow(np.where(img < 1, 1 - img, np.nan), cmap="viridis", vmin=0, vmax=1)
            else:
                ax.text(0.5, 0.5, "failed", ha="center", va="center", transform=ax.transAxes)
            if c == 0:
                ax.set_ylabel(m, fontsize=7)
            if r == 0:
                ax.set_title(str(labels[i]), fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------- reports

def write_reports(out, ds, methods, seconds, records, results, frameworks, meta, fw_failures=()):
    from canonforms.canon import METHODS

    failures = [r for r in records if r[2] == "failed"]
    lines = [f"# canonforms benchmark: {ds.name}", ""]
    lines += [f"- {k}: {v}" for k, v in meta.items()]
    lines.append("")
    # retrieval tables (paper format: one table per data set, rows = methods)
    with open(out / "retrieval.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["framework", "method", "n", "NN", "FT", "ST", "E", "DCG"])
        for fkey, (flabel, _) in frameworks.items():
            lines += [f"## Retrieval: {flabel}", "", "| Method | NN | FT | ST | E | DCG |",
                      "| --- | --- | --- | --- | --- | --- |"]
            for m in methods:
                r = results.get((fkey, m))
                if r is None:
                    lines.append(f"| {METHODS[m].label} | failed | | | | |")
                    continue
                s = r["scores"]
                lines.append(f"| {METHODS[m].label} | {s.nn:.2f} | {s.ft:.2f} | {s.st:.2f} |"
                             f" {s.e:.2f} | {s.dcg:.2f} |")
                w.writerow([fkey, m, r["n"], s.nn, s.ft, s.st, s.e, s.dcg])
            lines.append("")
    # timing table: seconds per model per method
    lines += ["## Time per model (seconds)", "", "| Method | mean | median | max | models |",
              "| --- | --- | --- | --- | --- |"]
    with open(out / "timings.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["method", "mean_s", "median_s", "max_s", "n_models"])
        for m in methods:
            s = np.array([x for x in seconds[m] if x is not None])
            if s.size:
                lines.append(f"| {METHODS[m].label} | {s.mean():.3f} | {np.median(s):.3f} |"
                             f" {s.max():.3f} | {s.size} |")
                w.writerow([m, s.mean(), np.median(s), s.max(), s.size])
            else:
                lines.append(f"| {METHODS[m].label} | - | - | - | 0 |")
    lines.append("")
    if has_shared_poses(ds):
        lines += write_pose_tables(out, ds, methods, results, frameworks)
    lines += ["## Failures", ""]
    if failures or ds.failures or fw_failures:
        for path, why in ds.failures:
            lines.append(f"- load {path}: {why}")
        for idx, m, _, _, msg in failures:
            lines.append(f"- {m} on {ds.meshes[idx].name}: {msg.splitlines()[0]}")
        for flabel, m, msg in fw_failures:
            lines.append(f"- {flabel} on the {m} forms: {msg.splitlines()[0]}")
    else:
        lines.append("none")
    lines.append("")
    (out / "results.md").write_text("\n".join(lines))
    js = {
        "meta": meta,
        "retrieval": {f"{k[0]}/{k[1]}": {"scores": v["scores"].as_dict(), "seconds": v["seconds"],
                                         "n": v["n"], "timings": v["timings"],
                                         "codebook_spread": v.get("codebook_spread"),
                                         **({"pose_confusion": v["pose_confusion"].as_dict()}
                                            if "pose_confusion" in v else {})}
                      for k, v in results.items()},
        "models": [{"name": m.name, "class": str(c), "pose": None if ds.poses is None else int(ds.poses[i])}
                   for i, (m, c) in enumerate(zip(ds.meshes, ds.labels))],
        "seconds_per_model": {m: seconds[m] for m in methods},
        "failures": [{"mesh": ds.meshes[r[0]].name, "method": r[1], "error": r[4]} for r in failures]
                    + [{"file": p, "error": why} for p, why in ds.failures]
                    + [{"framework": f, "method": m, "error": msg} for f, m, msg in fw_failures],
    }
    (out / "results.json").write_text(json.dumps(js, indent=1, default=_json_default))
    return "\n".join(lines)


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


# ----------------------------------------------------------------------------- main

def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu", help="cpu | cuda[:i] | opencl[:i] (default cpu)")
    p.add_argument("--dataset", default="synthetic",
                   help="'synthetic' (default), 'synthetic_humans' or a folder of meshes")
    p.add_argument("--layout", default=None, help="folder layout: psb | tosca | shrec07/11/14/15 | faust")
    p.add_argument("--variant", default=None, help="synthetic sets' variant: noise | topo_noise")
    p.add_argument("--size", default=None,
                   help="synthetic size: small | medium | large, or JSON like '{\"n_classes\": 4}'")
    p.add_argument("--n-vertices", type=int, default=None, help="synthetic: vertices a model;"
                   " folders: simplify larger meshes to this many (the paper used 2,000)")
    p.add_argument("--methods", default="all", help="comma-separated registry keys, or 'all'")
    p.add_argument("--frameworks", default="all", help="comma-separated: cmbof,3dsp, or 'all' (available)")
    p.add_argument("--fw-options", type=json.loads, default=DEFAULT_FW_OPTIONS,
                   help='JSON keywords per framework, e.g. \'{"3dsp": {"resolution": 256}, "cmbof": {"n_words": 500}}\''
                        f' (default {json.dumps(DEFAULT_FW_OPTIONS)}: a 128^3 3DSP grid keeps the default run'
                        ' within 30 minutes on a 2-core CPU; the paper used 256^3)')
    p.add_argument("--out", default=str(ROOT / "out" / "bench"), help="output folder")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="local worker processes")
    p.add_argument("--scheduler", default=None, help="Dask scheduler address (fan out over a cluster)")
    p.add_argument("--reuse-geodesics", action="store_true",
                   help="compute each mesh's all-pairs geodesics once for all MDS rows (faster; the"
                        " timing table then charges them to the first method only)")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--no-gallery", dest="gallery", action="store_false")
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    from canonforms.canon import METHODS
    from canonforms.kernels import resolve_device
    from canonforms.retrieval import load_dataset, write_cla

    resolve_device(args.device)  # fail now, clearly, if the device is missing
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    logf = open(out / "log.txt", "a")

    def log(msg):
        print(msg, flush=True)
        logf.write(msg + "\n")
        logf.flush()

    methods = list(METHODS) if args.methods == "all" else [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise SystemExit(f"unknown method(s) {unknown}; registered: {', '.join(METHODS)}")
    fw_all = available_frameworks()
    if args.frameworks == "all":
        frameworks = fw_all
    else:
        want = [f.strip() for f in args.frameworks.split(",") if f.strip()]
        missing = [f for f in want if f not in fw_all]
        if missing:
            raise SystemExit(f"framework(s) {missing} not available; available: {', '.join(fw_all) or 'none'}")
        frameworks = {f: fw_all[f] for f in want}

    t_start = time.perf_counter()
    kw = {}
    if args.variant:
        kw["variant"] = args.variant
    if args.size:
        kw["size"] = json.loads(args.size) if args.size.lstrip().startswith("{") else args.size
    if args.n_vertices:
        kw["n_vertices"] = args.n_vertices
    if args.layout:
        kw["layout"] = args.layout
    ds = load_dataset(args.dataset, progress=args.progress, **kw)
    log(f"data set {ds.name}: {len(ds)} models, {len(set(ds.labels))} classes;"
        f" {len(ds.failures)} failed to load")
    for path, why in ds.failures:
        log(f"  not loaded: {path}: {why}")
    write_cla(out / f"{ds.name}.cla", [m.name for m in ds.meshes], list(ds.labels))

    version = code_version()
    cache_dir = out / "cache"
    records = compute_forms(ds, methods, args, cache_dir, version, log)
    forms, seconds = gather(ds, methods, cache_dir, version)
    fw_failures: list = []
    results = run_retrieval(ds, methods, forms, frameworks, args, out, log, fw_failures)

    if results:
        from canonforms.retrieval.metrics import precision_recall_plot

        for fkey, (flabel, _) in frameworks.items():
            curves = {METHODS[m].label: results[(fkey, m)]["scores"] for m in methods if (fkey, m) in results}
            if curves:
                precision_recall_plot(curves, out / f"pr_{fkey}.png", title=f"{flabel} on {ds.name}")
    if args.gallery:
        gallery(ds, methods, forms, out / "gallery.png", device=args.device)

    import warp

    import canonforms

    meta = {
        "date": _dt.datetime.now().isoformat(timespec="seconds"),
        "dataset": ds.name, "models": len(ds), "device": args.device,
        "host": f"{platform.node()} ({os.cpu_count()} cores)", "python": sys.version.split()[0],
        "numpy": np.__version__, "warp": warp.__version__,
        "canonforms": canonforms.__version__, "code_version": version,
        "jobs": args.jobs, "reuse_geodesics": args.reuse_geodesics, "fw_options": json.dumps(args.fw_options),
        "cpu": cpu_model(), "wall_seconds": round(time.perf_counter() - t_start, 1),
    }
    report = write_reports(out, ds, methods, seconds, records, results, frameworks, meta, fw_failures)
    print(report)
    log(f"wrote {out}/results.md, results.json, retrieval.csv, timings.csv, PNGs")
    n_fail = sum(1 for r in records if r[2] == "failed")
    if n_fail:
        log(f"{n_fail} form(s) failed; see the Failures section of results.md")
    return 0  # failures are recorded in the report, not fatal


if __name__ == "__main__":
    sys.exit(main())
