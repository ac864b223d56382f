"""Command line of the benchmark: ``python bench/run.py --device cpu`` (see ``bench/run.py --help``)."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from .cache import Cache, form_versions, source_hash
from .data import load, parse_specs, stratified_limit
from .forms import PROTOCOLS, compute_forms, form_specs, gather_forms
from .frameworks import available_frameworks, check_options, run_retrieval
from .index import write_index
from .plugins import load_plugins
from .tables import side_by_side, timing_rows, write_tables

ROOT = Path(__file__).resolve().parents[2]

#: framework keywords of the default run, under any --fw-options given: 3DSP on a 96^3 grid with a
#: one-voxel first-octave lattice (the library's and the paper's layout is 256^3 with a two-voxel
#: lattice; pass --fw-options '{"3dsp": {"resolution": 256, "base_step": 2}}').  Measured on the
#: built-in set (docs/perf_spatial_pyramid.md): FT 0.44 on the originals and 0.34 on classic MDS
#: forms against 0.48 and 0.23 at 256^3 / 2, in a fifth of the CPU time.
DEFAULT_FW_OPTIONS = {"3dsp": {"resolution": 96, "base_step": 1}}

#: codebook seeds of the default run (see --seeds)
DEFAULT_SEEDS = "0,1,2"

USAGE = """\
The canonical-forms benchmark (Pickup et al. 2018): every registered method on every
mesh of the chosen data sets, every retrieval framework on every method's forms, the
paper's tables.

    python bench/run.py --device cpu                                # built-in synthetic set
    python bench/run.py --dataset synthetic,synthetic_humans        # several sets, one run
    python bench/run.py --dataset synthetic+noise,tosca:/data/TOSCA --protocol both
    python bench/run.py --limit 12 --methods gps,ls_mds             # a quick look
    python bench/run.py --scheduler tcp://host:8786 --device cuda   # a Dask cluster, one worker a GPU
    python bench/run.py --plugin my_method.py --methods my_method,ls_mds

Writes under --out: index.md (links to everything), log.txt, one folder per
(data set, protocol) with results.md and the tables (Markdown, CSV, JSON),
precision-recall plots, the canonical-form gallery, PSB matrices and the .cla,
and cache/ (forms and distance matrices; a rerun resumes).
"""


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=USAGE, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu", help="cpu | cuda[:i] | opencl[:i] (default cpu)")
    p.add_argument("--dataset", default="synthetic",
                   help="comma-separated: synthetic, synthetic_humans (+noise / +topo_noise for a variant),"
                        " a folder PATH, or LAYOUT:PATH (layouts psb tosca faust shrec07 shrec11 shrec14"
                        " shrec15); default synthetic")
    p.add_argument("--layout", default=None, help="layout of every folder given without LAYOUT: (else detected)")
    p.add_argument("--variant", default=None, help="variant of every built-in set named without +VARIANT")
    p.add_argument("--size", default=None,
                   help="built-in sets' size: small | medium | large, or JSON like '{\"n_classes\": 4}'")
    p.add_argument("--n-vertices", type=int, default=None, help="built-in sets: vertices a model;"
                   " folders: simplify larger meshes to this many when loading")
    p.add_argument("--limit", type=int, default=None,
                   help="a quick look: N models of each data set, spread over its classes with >= 2"
                        " models a kept class where possible (min(classes, N // 2) classes)")
    p.add_argument("--protocol", default="full", choices=("full", "paper", "both"),
                   help="full: meshes as loaded (default); paper: the paper's simplifications (2,000"
                        " vertices for the all-pairs MDS rows, 1,500 for Yusuf and Liu, 5,000 for Lian);"
                        " both: each, side by side in index.md")
    p.add_argument("--methods", default="all", help="comma-separated registry keys, or 'all'")
    p.add_argument("--frameworks", default="all",
                   help="comma-separated: cmbof,3dsp, 'all' (those available) or 'none' (forms and Table 7 only)")
    p.add_argument("--fw-options", type=json.loads, default=DEFAULT_FW_OPTIONS,
                   help='JSON keywords per framework, e.g. \'{"3dsp": {"resolution": 256}, "cmbof": {"n_words": 500}}\''
                        f', laid over the defaults {json.dumps(DEFAULT_FW_OPTIONS)} (a 96^3 3DSP grid, one-voxel'
                        ' lattice: the default run stays within 30 minutes on a 2-core CPU; the paper used 256^3'
                        ' with a two-voxel lattice)')
    p.add_argument("--seeds", default=DEFAULT_SEEDS,
                   help=f"codebook seeds, comma-separated (default {DEFAULT_SEEDS}): the tables give mean"
                        " ± sd over them, the CSV/JSON every seed's figures")
    p.add_argument("--out", default=str(ROOT / "out" / "bench"), help="output folder (default out/bench)")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="local worker processes for the forms and the retrieval matrices")
    p.add_argument("--cuda-wait", default="auto", choices=("auto", "blocking", "yield", "spin"),
                   help="how the local worker processes of a CUDA run wait for the GPU"
                        " (canonforms.kernels.cuda_wait): auto (default) is the driver's choice, which spins"
                        " on a core; blocking sleeps, leaving the core to other host work")
    p.add_argument("--scheduler", default=None,
                   help="Dask scheduler address (tcp://host:8786): the forms fan out over its workers; with"
                        " --device cuda each task takes resources={'GPU': 1}")
    p.add_argument("--plugin", action="append", default=[],
                   help="MODULE or path.py registering extra methods (repeatable)")
    p.add_argument("--reuse-geodesics", action="store_true",
                   help="compute each mesh's all-pairs geodesics once for all MDS rows (faster; Table 7 then"
                        " charges them to the first method only)")
    p.add_argument("--retry-failed", action="store_true", help="recompute forms cached as failed")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    p.add_argument("--no-figures", dest="figures", action="store_false",
                   help="skip the PNGs (gallery, precision-recall and timing plots)")
    p.add_argument("--no-gallery", dest="gallery", action="store_false", help="skip the gallery only")
    return p.parse_args(argv)


def _with_defaults(fw_options):
    """``--fw-options`` laid over :data:`DEFAULT_FW_OPTIONS`, framework by framework."""
    if not isinstance(fw_options, dict):
        return fw_options  # check_options says what is wrong
    out = {k: dict(v) for k, v in DEFAULT_FW_OPTIONS.items()}
    for k, v in fw_options.items():
        out[k] = {**out.get(k, {}), **v} if isinstance(v, dict) else v
    return out


def _seeds(text) -> list:
    try:
        seeds = [int(s) for s in str(text).split(",") if s.strip()]
    except ValueError:
        raise SystemExit(f"--seeds must be comma-separated integers, got {text!r}") from None
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise SystemExit(f"--seeds must be distinct non-negative integers, got {text!r}")
    return seeds


def _host_info(device):
    try:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
        from common import cpu_model, device_name  # bench/common.py
    except ImportError:  # pragma: no cover
        return platform.processor() or "unknown", str(device)
    return cpu_model(), device_name(device)


def _gallery_rows(ds, methods, forms, labels_of):
    """One column a class (its first model), one row a method."""
    labels = np.asarray(ds.labels)
    cols, seen = [], set()
    for i, lab in enumerate(labels):
        if lab not in seen:
            seen.add(lab)
            cols.append(i)
    rows = [(labels_of[m], [forms[m][i] for i in cols]) for m in methods]
    return rows, [str(labels[i]) for i in cols]


def main(argv=None) -> int:
    args = parse_args(argv)
    load_plugins(args.plugin)
    from canonforms.canon import METHODS
    from canonforms.kernels import resolve_device
    from canonforms.retrieval import write_cla

    resolve_device(args.device)  # fail now, clearly, if the device is missing
    seeds = _seeds(args.seeds)
    methods = list(METHODS) if args.methods == "all" else [m.strip() for m in args.methods.split(",") if m.strip()]
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise SystemExit(f"unknown method(s) {unknown}; registered: {', '.join(METHODS)}")
    fw_all = available_frameworks()
    if args.frameworks == "all":
        frameworks = fw_all
    elif args.frameworks == "none":
        frameworks = {}
    else:
        want = [f.strip() for f in args.frameworks.split(",") if f.strip()]
        missing = [f for f in want if f not in fw_all]
        if missing:
            raise SystemExit(f"framework(s) {missing} not available; available: {', '.join(fw_all) or 'none'}")
        frameworks = {f: fw_all[f] for f in want}
    args.fw_options = _with_defaults(args.fw_options)
    check_options(frameworks, args.fw_options)
    specs_ds = parse_specs(args.dataset, variant=args.variant, layout=args.layout)
    protocols = list(PROTOCOLS) if args.protocol == "both" else [args.protocol]
    size = None
    if args.size:
        size = json.loads(args.size) if args.size.lstrip().startswith("{") else args.size
    labels_of = {m: METHODS[m].label for m in methods}

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    logf = open(out / "log.txt", "a")

    def log(msg):
        print(msg, flush=True)
        logf.write(msg + "\n")
        logf.flush()

    log(f"--- run {_dt.datetime.now().isoformat(timespec='seconds')}: {' '.join(sys.argv[1:] if argv is None else argv)}")
    cache = Cache(out / "cache")
    stale = cache.sweep_stale()
    if stale:
        log(f"removed {stale} stale *.tmp file(s) a killed run left in {cache.root}")
    v_forms = form_versions(methods)  # a method's forms are recomputed only when its own sources change
    v_ret = source_hash(("retrieval", "kernels"))
    cpu, dev_name = _host_info(args.device)
    from . import figures
    import warp

    import canonforms

    t_run = time.perf_counter()
    entries, extra = [], []
    totals = {"cached": 0, "computed": 0, "failed": 0}
    for spec in specs_ds:
        ds = load(spec, size=size, n_vertices=args.n_vertices, progress=args.progress, jobs=max(1, args.jobs))
        n_all = len(ds)
        if args.limit:
            ds = ds.subset(stratified_limit(ds.labels, args.limit))
        log(f"data set {spec.label}: {len(ds)} of {n_all} models, {len(set(ds.labels.tolist()))} classes;"
            f" {len(ds.failures)} file(s) failed to load")
        for path, why in ds.failures:
            log(f"  not loaded: {path}: {why}")
        shared_poses = ds.poses is not None and bool(ds.info.get("shared_poses") or ds.info.get("layout") == "faust")
        by_protocol = {}
        for protocol in protocols:
            t0 = time.perf_counter()
            sub = f"{spec.label}_{protocol}"
            dout = out / sub
            dout.mkdir(parents=True, exist_ok=True)
            write_cla(dout / f"{ds.name}.cla", [m.name for m in ds.meshes], list(ds.labels))
            fspecs = form_specs(methods, protocol)
            counts = compute_forms(ds.meshes, fspecs, cache=cache, version=v_forms, device=args.device,
                                   jobs=args.jobs, scheduler=args.scheduler, reuse_geodesics=args.reuse_geodesics,
                                   retry_failed=args.retry_failed, progress=args.progress, log=log,
                                   desc=f"forms {sub}", plugins=args.plugin, cuda_wait=args.cuda_wait)
            for k in totals:
                totals[k] += counts[k]
            t_forms = time.perf_counter() - t0
            forms, info = gather_forms(ds.meshes, fspecs, cache=cache, version=v_forms)
            t1 = time.perf_counter()
            results, fw_failures = run_retrieval(
                ds, methods, forms, info, frameworks, seeds=seeds, fw_options=args.fw_options, cache=cache,
                version=v_ret, device=args.device, progress=args.progress, log=log,
                shared_poses=shared_poses, psb_dir=dout / "distances", jobs=1 if args.scheduler else args.jobs,
                cuda_wait=args.cuda_wait)
            t_ret = time.perf_counter() - t1
            files = {}
            if args.figures:
                files.update(_write_figures(figures, dout, ds, methods, forms, info, results, frameworks,
                                            labels_of, seeds, args, log, sub))
            meta = {
                "date": _dt.datetime.now().isoformat(timespec="seconds"), "dataset": ds.name,
                "models": len(ds), "models_in_set": n_all, "classes": len(set(ds.labels.tolist())),
                "protocol": protocol, "device": args.device, "device_name": dev_name, "cpu": cpu,
                "host": f"{platform.node()} ({os.cpu_count()} cores)", "jobs": args.jobs,
                "scheduler": args.scheduler, "cuda_wait": args.cuda_wait, "seeds": ",".join(map(str, seeds)),
                "fw_options": json.dumps(args.fw_options), "limit": args.limit,
                "python": sys.version.split()[0], "numpy": np.__version__, "warp": warp.__version__,
                "canonforms": canonforms.__version__, "code_version": (f"retrieval {v_ret}; forms (per method) "
                                                                 + ", ".join(f"{m} {h}" for m, h in v_forms.items())),
                "reuse_geodesics": args.reuse_geodesics, "plugins": ",".join(args.plugin) or None,
                "forms": f"{counts['cached']} cached, {counts['computed']} computed ({counts['failed']} failed)",
                "forms_seconds": round(t_forms, 1), "retrieval_seconds": round(t_ret, 1),
            }
            files = {**write_tables(dout, ds, methods, info, results, frameworks, fw_failures, ds.failures,
                                    seeds, meta, shared_poses), **files}
            files[f"PSB class file ({ds.name}.cla)"] = f"{ds.name}.cla"
            n_ff = sum(1 for m in methods for x in info[m] if x["status"] == "failed")
            summary = (f"{len(ds)} models, {len(methods)} methods x {len(frameworks)} framework(s),"
                       f" {len(seeds)} seed(s); {n_ff} form failure(s), {len(fw_failures)} framework"
                       f" failure(s); forms {t_forms:.0f} s, retrieval {t_ret:.0f} s."
                       " PSB matrices (first seed) in `distances/`.")
            entries.append((spec.label, protocol, sub, files, summary))
            by_protocol[protocol] = {"results": results, "timing": timing_rows(methods, info)}
            log(f"{sub}: wrote {dout} ({time.perf_counter() - t0:.0f} s)")
        if len(by_protocol) > 1:
            extra += side_by_side(spec.label, by_protocol, methods, frameworks)
    wall = time.perf_counter() - t_run
    meta = {"date": _dt.datetime.now().isoformat(timespec="seconds"), "device": dev_name, "cpu": cpu,
            "data sets": ", ".join(s.label for s in specs_ds), "protocols": ", ".join(protocols),
            "methods": len(methods), "frameworks": ", ".join(v[0] for v in frameworks.values()) or "none",
            "seeds": ",".join(map(str, seeds)),
            "forms": f"{totals['cached']} cached, {totals['computed']} computed ({totals['failed']} failed)",
            "wall_seconds": round(wall, 1)}
    write_index(out, entries, extra, meta)
    log(f"wrote {out / 'index.md'} ({wall:.0f} s); forms {totals['cached']} cached, {totals['computed']} computed,"
        f" {totals['failed']} failed")
    logf.close()
    return 0  # failures are recorded in the tables and the log, never fatal


def _write_figures(figures, dout, ds, methods, forms, info, results, frameworks, labels_of, seeds, args, log, sub):
    files = {}
    for fkey, (flabel, _) in frameworks.items():
        curves = {}
        for m in methods:
            r = results.get((fkey, m))
            if r is not None:
                mu, sd = r.pr()
                curves[labels_of[m]] = (mu, sd) if len(seeds) > 1 else mu
        if curves:
            _try(log, f"pr plot {fkey}", lambda: figures.pr_plot(curves, dout / f"pr_{fkey}.png",
                                                                title=f"{flabel} on {sub}"))
            files[f"Precision-recall, {flabel}"] = f"pr_{fkey}.png"
    ours = {}
    for m in methods:
        s = [x["seconds"] for x in info[m] if x["status"] == "done"]
        if s:
            ours[labels_of[m]] = float(np.mean(s))
    from .paper import TABLE7_SECONDS

    ref = {labels_of[m]: TABLE7_SECONDS[m] for m in methods if m in TABLE7_SECONDS}
    if ours:
        _try(log, "timing plot", lambda: figures.timing_plot(ours, ref, dout / "timing.png",
                                                            title=f"seconds per model, {sub}"))
        files["Seconds per model (plot)"] = "timing.png"
    if args.gallery:
        rows, cols = _gallery_rows(ds, methods, forms, labels_of)
        cell = max(96, min(160, 2400 // max(len(cols), 1)))  # every class, about 2,400 pixels wide at most
        _try(log, "gallery", lambda: figures.gallery(rows, dout / "gallery.png", col_labels=cols, cell_px=cell,
                                                     device=args.device))
        files["Canonical-form gallery (Fig. 6)"] = "gallery.png"
    return files


def _try(log, what, fn):
    try:
        fn()
    except Exception as exc:  # a figure failing is logged; the tables are still written
        import traceback

        log(f"FAILED {what}: {type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}")
