"""The skeleton row over the built-in synthetic data set: failures, detail kept, pose residual, next to classic MDS.

    python bench/eval_skeleton.py                       # all 3 variants x 60 models, classic MDS on a subset
    python bench/eval_skeleton.py --variants clean --classic-subjects 0 --classic-poses 0,1

For every model of every variant (clean, ``noise``, ``topo_noise``) the
``skeleton`` row must return a finite form with the input's faces; a model
where it raises or returns something else is a failure (listed).  Per model:
mean edge-length distortion and Laplacian detail error
(:mod:`canonforms.canon.quality`).  Pose residual
(:func:`canonforms.canon.quality.pose_residual`) of every same-subject pose
pair (shared connectivity: clean and ``noise`` models, ``remesh=False``),
against the residual of the two input poses.  Classic MDS (the reference
row) is computed on the models of ``--classic-subjects`` x
``--classic-poses`` (it needs all-pairs geodesics: about 10 s a model here),
and every comparison table uses only the models / pairs where both exist.

Writes ``bench/results/eval_skeleton_<device>.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import datetime
import itertools
import json
import sys
import time
import traceback
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model  # noqa: E402  (bench/common.py)


def main(argv=None):
    from tqdm import tqdm

    from canonforms.canon import canonical_form
    from canonforms.canon.quality import edge_length_distortion, laplacian_detail_error, pose_residual
    from canonforms.retrieval.synthetic import SYNTHETIC_CLASSES, generate_model

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--variants", default="clean,noise,topo_noise")
    ap.add_argument("--classes", type=int, default=len(SYNTHETIC_CLASSES), help="first N classes")
    ap.add_argument("--subjects", type=int, default=2)
    ap.add_argument("--poses", type=int, default=3)
    ap.add_argument("--classic-subjects", default="0")
    ap.add_argument("--classic-poses", default="0,1")
    ap.add_argument("--classic-variants", default="clean", help="variants on which classic MDS runs")
    ap.add_argument("--matlab-start", action="store_true",
                    help="also run the skeleton row with the MATLAB code's SMACOF start (node positions, 100 updates)")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    args = ap.parse_args(argv)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    classes = list(SYNTHETIC_CLASSES[: args.classes])
    csub = {int(s) for s in args.classic_subjects.split(",") if s.strip()}
    cpos = {int(p) for p in args.classic_poses.split(",") if p.strip()}
    cvar = {v.strip() for v in args.classic_variants.split(",") if v.strip()}
    sk_methods = ["skeleton"] + (["skeleton_matlab"] if args.matlab_start else [])
    extra = {"skeleton_matlab": ("skeleton", {"smacof_init": "nodes", "smacof_max_iter": 100})}

    keys = [(v, c, s, p) for v in variants for c in classes for s in range(args.subjects) for p in range(args.poses)]
    meshes, forms, rows, failures = {}, {}, [], []
    for key in tqdm(keys, desc="models"):
        v, c, s, p = key
        mesh = generate_model(c, s, p, variant=None if v == "clean" else v)
        meshes[key] = mesh
        methods = sk_methods + (["classic_mds"] if s in csub and p in cpos and v in cvar else [])
        for method in methods:
            t0 = time.perf_counter()
            try:
                name, kw = extra.get(method, (method, {}))
                f = canonical_form(mesh, name, device=args.device, **kw)
                ok = f.vertices.shape == mesh.vertices.shape and np.array_equal(f.faces, mesh.faces) \
                    and bool(np.all(np.isfinite(f.vertices)))
                if not ok:
                    raise RuntimeError("form is not finite or lost the input's faces")
            except Exception as exc:  # a failure is recorded, not fatal: the run reports all of them
                failures.append({"model": mesh.name or str(key), "variant": v, "method": method,
                                 "error": f"{type(exc).__name__}: {exc}",
                                 "trace": traceback.format_exc(limit=3)})
                continue
            dt = time.perf_counter() - t0
            forms[key, method] = f
            rows.append({"variant": v, "class": c, "subject": s, "pose": p, "method": method, "seconds": dt,
                         "n_vertices": mesh.n_vertices,
                         "edge_distortion": edge_length_distortion(mesh, f)["mean"],
                         "detail_error": laplacian_detail_error(mesh, f)})

    pairs = []
    for v in variants:
        if v == "topo_noise":
            continue  # re-meshed per model: no shared connectivity
        for c, s in itertools.product(classes, range(args.subjects)):
            for p, q in itertools.combinations(range(args.poses), 2):
                a, b = (v, c, s, p), (v, c, s, q)
                if a not in meshes or b not in meshes:
                    continue
                rec = {"variant": v, "class": c, "subject": s, "poses": [p, q],
                       "input": pose_residual(meshes[a], meshes[b])}
                for method in sk_methods + ["classic_mds"]:
                    if (a, method) in forms and (b, method) in forms:
                        rec[method] = pose_residual(forms[a, method], forms[b, method])
                pairs.append(rec)

    def mean(xs):
        return float(np.mean(xs)) if xs else float("nan")

    lines = [f"# skeleton row on the synthetic data set ({datetime.date.today().isoformat()})", "",
             f"`python bench/eval_skeleton.py {' '.join(argv) if argv else ''}`".replace(" `", "`"),
             f"device {args.device}, CPU {cpu_model()}", "",
             f"models: {len(keys)}, skeleton failures: {sum(f['method'] == 'skeleton' for f in failures)},"
             f" classic MDS failures: {sum(f['method'] == 'classic_mds' for f in failures)}", ""]
    lines += ["## Detail kept (models where both rows ran)", "",
              "| variant | models | edge distortion skeleton | classic MDS | detail error skeleton | classic MDS |"
              " skeleton better (edge / detail) |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    by = {(r["variant"], r["class"], r["subject"], r["pose"], r["method"]): r for r in rows}
    for v in variants:
        both = [(by[k[:4] + ("skeleton",)], r) for k, r in by.items()
                if k[0] == v and k[4] == "classic_mds" and k[:4] + ("skeleton",) in by]
        if not both:
            continue
        es, ec = [a["edge_distortion"] for a, _ in both], [b["edge_distortion"] for _, b in both]
        ds, dc = [a["detail_error"] for a, _ in both], [b["detail_error"] for _, b in both]
        wins_e = sum(x < y for x, y in zip(es, ec))
        wins_d = sum(x < y for x, y in zip(ds, dc))
        lines.append(f"| {v} | {len(both)} | {mean(es):.4f} | {mean(ec):.4f} | {mean(ds):.4f} | {mean(dc):.4f} |"
                     f" {wins_e}/{len(both)} / {wins_d}/{len(both)} |")
    lines += ["", "## Skeleton row on every model", "",
              "| variant | method | models | edge distortion | detail error | seconds (median) |",
              "| --- | --- | --- | --- | --- | --- |"]
    for v, m in itertools.product(variants, sk_methods):
        sk = [r for r in rows if r["variant"] == v and r["method"] == m]
        if sk:
            lines.append(f"| {v} | {m} | {len(sk)} | {mean([r['edge_distortion'] for r in sk]):.4f} |"
                         f" {mean([r['detail_error'] for r in sk]):.4f} | {np.median([r['seconds'] for r in sk]):.2f} |")
    lines += ["", "## Pose residual of same-subject pairs", "",
              "| variant | pairs | input | skeleton | classic MDS (its pairs) | input (those pairs) | skeleton (those pairs) |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for v in variants:
        pv = [r for r in pairs if r["variant"] == v and "skeleton" in r]
        if not pv:
            continue
        pc = [r for r in pv if "classic_mds" in r]
        lines.append(f"| {v} | {len(pv)} | {mean([r['input'] for r in pv]):.4f} | {mean([r['skeleton'] for r in pv]):.4f} |"
                     f" {mean([r['classic_mds'] for r in pc]):.4f} ({len(pc)}) | {mean([r['input'] for r in pc]):.4f} |"
                     f" {mean([r['skeleton'] for r in pc]):.4f} |")
    ms = " | ".join(sk_methods)
    lines += ["", "### Per class (clean, all pairs; classic MDS on its pairs)", "",
              f"| class | input | {ms} | classic MDS | input (classic's pairs) | {ms} (classic's pairs) |",
              "| --- " * (4 + 2 * len(sk_methods)) + "|"]
    for c in classes + [None]:
        pv = [r for r in pairs if r["variant"] == "clean" and (c is None or r["class"] == c) and "skeleton" in r]
        pc = [r for r in pv if "classic_mds" in r]
        if pv:
            a = " | ".join(f"{mean([r[m] for r in pv if m in r]):.3f}" for m in sk_methods)
            b = " | ".join(f"{mean([r[m] for r in pc if m in r]):.3f}" for m in sk_methods)
            lines.append(f"| {c or '**all**'} | {mean([r['input'] for r in pv]):.3f} | {a} |"
                         f" {mean([r['classic_mds'] for r in pc]):.3f} | {mean([r['input'] for r in pc]):.3f} | {b} |")
    lines += ["", "## Failures", ""]
    lines += [f"- {f['variant']} {f['model']} {f['method']}: {f['error']}" for f in failures] or ["none"]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"eval_skeleton_{args.device.split(':')[0]}.md").write_text("\n".join(lines) + "\n")
    (out / f"eval_skeleton_{args.device.split(':')[0]}.json").write_text(json.dumps(
        {"date": datetime.datetime.now(datetime.timezone.utc).isoformat(), "device": args.device, "cpu": cpu_model(),
         "rows": rows, "pairs": pairs, "failures": failures}, indent=1))
    print("\n".join(lines))
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main())
