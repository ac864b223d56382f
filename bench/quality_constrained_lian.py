"""Detail and pose quality of constrained_mds and lian against classic_mds over the built-in data set.

For every mesh of ``load_dataset("synthetic", variant=v)`` (v in none,
noise, topo_noise) it computes the three canonical forms and checks each is
finite with the input's faces; it reports the mean edge-length distortion
and the Laplacian detail error (:mod:`canonforms.canon.quality`) of each,
and, over every pair of models that share connectivity (two poses of one
subject), the pose residual of the originals and of each method's forms.

    python bench/quality_constrained_lian.py --device cpu [--variants none,noise,topo_noise] [--limit N]

Writes ``bench/results/quality_constrained_lian_<device>.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model  # noqa: E402  (bench/common.py)

METHODS = ("classic_mds", "constrained_mds", "lian")


def _pairs(meshes, forms):
    """Pose residuals over the pairs of models that share connectivity (two poses of one subject)."""
    from canonforms.canon.quality import pose_residual

    groups = {}
    for mesh in meshes:
        groups.setdefault(mesh.metadata.get("connectivity"), []).append(mesh)
    pairs = []
    for group in groups.values():
        for a, b in itertools.combinations(group, 2):
            if a.n_vertices != b.n_vertices or not np.array_equal(a.faces, b.faces):
                continue
            pr = {"pair": f"{a.name}/{b.name}", "original": pose_residual(a.vertices, b.vertices)}
            for meth in METHODS:
                fa, fb = forms.get((a.name, meth)), forms.get((b.name, meth))
                if fa is not None and fb is not None:
                    pr[meth] = pose_residual(fa, fb)
            pairs.append(pr)
    return pairs


def run_variant(variant, device, limit, on_progress=None):
    """Forms and figures of every mesh of one variant; ``on_progress(rows, pairs)`` after each mesh."""
    from canonforms.canon import canonical_form
    from canonforms.canon.geodesics import reuse_all_pairs
    from canonforms.canon.quality import edge_length_distortion, laplacian_detail_error
    from canonforms.retrieval import load_dataset

    ds = load_dataset("synthetic", variant=variant, progress=False)
    meshes = ds.meshes[:limit] if limit else ds.meshes
    rows, forms, done = [], {}, []
    for mesh in tqdm(meshes, desc=f"variant {variant or 'none'}"):
        row = {"mesh": mesh.name, "n": mesh.n_vertices}
        with reuse_all_pairs():  # lian's guide reuses classic_mds's all-pairs matrix
            for meth in METHODS:
                t0 = time.perf_counter()
                try:
                    cf = canonical_form(mesh, meth, device=device)
                except Exception as exc:  # recorded, not fatal: the report lists every failure
                    row[meth] = {"error": f"{type(exc).__name__}: {exc}"}
                    continue
                dt = time.perf_counter() - t0
                ok = bool(np.all(np.isfinite(cf.vertices)) and np.array_equal(cf.faces, mesh.faces))
                row[meth] = {"time_s": dt, "finite_same_faces": ok,
                             "edge": edge_length_distortion(mesh, cf)["mean"],
                             "detail": laplacian_detail_error(mesh, cf)}
                forms[(mesh.name, meth)] = cf.vertices
        rows.append(row)
        done.append(mesh)
        if on_progress is not None:
            on_progress(rows, _pairs(done, forms))
    return rows, _pairs(done, forms)


def summarise(rows, pairs):
    out = {}
    for meth in METHODS:
        ok = [r[meth] for r in rows if "error" not in r.get(meth, {"error": 1})]
        out[meth] = {
            "n_ok": sum(1 for r in ok if r["finite_same_faces"]),
            "n_failed": len(rows) - len(ok),
            "edge_mean": float(np.mean([r["edge"] for r in ok])) if ok else float("nan"),
            "detail_mean": float(np.mean([r["detail"] for r in ok])) if ok else float("nan"),
            "detail_better_than_classic": sum(
                1 for r in rows if "error" not in r.get(meth, {"error": 1}) and "error" not in r["classic_mds"]
                and r[meth]["detail"] < r["classic_mds"]["detail"]),
            "time_median_s": float(np.median([r["time_s"] for r in ok])) if ok else float("nan"),
            "pose_residual_mean": float(np.mean([p[meth] for p in pairs if meth in p])) if pairs else float("nan"),
        }
    out["original"] = {"pose_residual_mean": float(np.mean([p["original"] for p in pairs])) if pairs else float("nan")}
    out["n_meshes"], out["n_pairs"] = len(rows), len(pairs)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--variants", default="none,noise,topo_noise")
    ap.add_argument("--limit", type=int, default=0, help="first N meshes of each variant (0: all)")
    ap.add_argument("--out", default=str(Path(__file__).parent / "results"))
    args = ap.parse_args()
    variants = [None if v == "none" else v for v in args.variants.split(",")]
    print(f"device {args.device}; CPU {cpu_model()}")
    report = {"date": datetime.now(timezone.utc).isoformat(timespec="seconds"), "device": args.device,
              "cpu": cpu_model(), "variants": {}}
    lines = [f"# constrained_mds and lian vs classic_mds ({report['date']})", "",
             f"device `{args.device}`, CPU {report['cpu']}; command: `python bench/quality_constrained_lian.py"
             f" --device {args.device} --variants {args.variants}" + (f" --limit {args.limit}`" if args.limit else "`"),
             ""]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = args.device.replace(":", "")
    done_lines: list = []

    def section(v, rows, pairs):
        s = summarise(rows, pairs)
        report["variants"][v or "none"] = {"summary": s, "meshes": rows, "pairs": pairs}
        sec = [f"## variant {v or 'none'}: {s['n_meshes']} meshes, {s['n_pairs']} same-subject pairs", "",
               "| method | finite, input faces | failed | mean edge distortion | mean detail error |"
               " detail < classic | median time (s) | mean pose residual |",
               "| --- | --- | --- | --- | --- | --- | --- | --- |",
               f"| original | | | 0 | 0 | | | {s['original']['pose_residual_mean']:.3f} |"]
        for meth in METHODS:
            m = s[meth]
            sec.append(f"| {meth} | {m['n_ok']}/{s['n_meshes']} | {m['n_failed']} | {m['edge_mean']:.3f} |"
                       f" {m['detail_mean']:.3f} | {m['detail_better_than_classic']}/{s['n_meshes']} |"
                       f" {m['time_median_s']:.2f} | {m['pose_residual_mean']:.3f} |")
        errors = [(r["mesh"], meth, r[meth]["error"]) for r in rows for meth in METHODS if "error" in r[meth]]
        return sec + [""] + [f"- {name} {meth}: {err}" for name, meth, err in errors] + [""]

    def write(cur):
        (out / f"quality_constrained_lian_{tag}.md").write_text("\n".join(lines + done_lines + cur) + "\n")
        (out / f"quality_constrained_lian_{tag}.json").write_text(json.dumps(report, indent=1, default=str))

    for v in variants:
        rows, pairs = run_variant(v, args.device, args.limit,
                                  on_progress=lambda r, p, v=v: write(section(v, r, p)))
        sec = section(v, rows, pairs)
        done_lines += sec
        write([])
        print("\n".join(sec), flush=True)


if __name__ == "__main__":
    main()
