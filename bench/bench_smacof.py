"""Micro-benchmark: SMACOF iterations (metric and non-metric) of canonforms vs scikit-learn and numpy.

    python bench/bench_smacof.py --device cpu --sizes 2000,5000 --iters 3
    python bench/bench_smacof.py --device cuda --sizes 2000,5000,10000 --iters 20 --repeat 5 --nm-iters 2
    python bench/bench_smacof.py --device cuda --sizes 2000 --iters 20 --repeat 5 --large \
        --nm-variants default --tag _large

Per size: dissimilarities = distances of random 3-D points times (1 + 0.1 U)
(symmetrised), plus one mesh geodesic matrix (a bent tube, fast marching).
Each timing runs ``--iters`` SMACOF updates from the same random start; the
time per iteration is the median over ``--repeat`` runs (spread = min..max).
Ours is timed with the matrix already on the device (the upload is reported
separately); non-metric timings exclude the one-off pair sort (reported as
``ours_nonmetric_setup_s``) and are ``(run(it) - run(0)) / it``, so each timed
update includes one isotonic regression.  On a GPU every non-metric variant
(``form`` pairs/matrix x ``isotonic`` device/host/parallel, parallel on Warp only) is timed, with
``--nm-iters`` updates (each variant must reach the default's Stress-1).
Correctness is checked first: our Stress-1 after the same number of updates
must match the peer's (scikit-learn if importable, else the numpy loop).
``--large`` adds LS-MDS 100 iterations at n = 15,000 (the default pass, the
precise one and the ``--pass-variants`` CUDA forms, each a :class:`SmacofTuning`),
accelerated MDS on a 10k-vertex mesh (the ``--fps-variants``, each a
:class:`GeodesicTuning`) and classic MDS end to end on a 15k-vertex mesh.
Peers that are not installed (scikit-learn on the GPU machine) are skipped
with a note.  Results: JSON + Markdown under ``--out``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402
from common import smacof_tube as tube_mesh  # noqa: E402


def _problem(n, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(n, 3)).astype(np.float64)
    D = np.sqrt(((P[:, None, :] - P[None, :, :]) ** 2).sum(-1)) if n <= 5000 else _blocked_dist(P)
    D *= 1 + 0.1 * rng.random((n, n))
    D = 0.5 * (D + D.T)
    np.fill_diagonal(D, 0.0)
    return D, rng.uniform(size=(n, 3))


def _blocked_dist(P, b=1024):
    n = len(P)
    D = np.empty((n, n))
    for a in range(0, n, b):
        D[a:a + b] = np.sqrt(((P[a:a + b, None, :] - P[None, :, :]) ** 2).sum(-1))
    return D


def numpy_smacof(D, X, iters, metric=True):
    """The plain float64 numpy loop (dense B), metric only."""
    n = len(D)
    for _ in range(iters):
        d = np.sqrt(((X[:, None, :] - X[None, :, :]) ** 2).sum(-1))
        R = np.divide(D, d, out=np.zeros_like(D), where=d > 0)
        X = (R.sum(1)[:, None] * X - R @ X) / n
    d = np.sqrt(((X[:, None, :] - X[None, :, :]) ** 2).sum(-1))
    return X, float(np.sqrt(((D - d) ** 2).sum() / (d**2).sum()))


def parse_pass_variant(text):
    """``rR[uU][tT]`` (e.g. ``r4u2t256``) -> the :class:`SmacofTuning` of that CUDA pass."""
    from canonforms.kernels.smacof import SmacofTuning

    m = re.fullmatch(r"r(\d+)(?:u(\d+))?(?:t(\d+))?", text)
    if not m:
        raise ValueError(f"pass variant {text!r} is not rR[uU][tT]")
    r, u, t = m.groups()
    return SmacofTuning(cuda_rows=int(r), cuda_unroll=int(u or 1),
                        **({"cuda_threads": int(t)} if t else {}))


def parse_fps_variant(text):
    """``auto`` / ``hostloop`` / ``nograph`` / ``sweep:INNER:DELTA`` -> :class:`GeodesicTuning`."""
    from canonforms.kernels.geodesic import GeodesicTuning

    sched, *rest = text.split(":")
    if sched == "auto":
        return GeodesicTuning()
    if sched == "hostloop":  # one host round trip a row
        return GeodesicTuning(device_fps=False)
    if sched == "nograph":  # device sampling, uncaptured (the loop condition read on the host)
        return GeodesicTuning(device_fps_graph=False)
    if sched == "sweep" and len(rest) == 2:  # the few-rows sweep settings
        return GeodesicTuning(few_rows_inner=int(rest[0]), few_rows_delta_edges=float(rest[1]))
    raise ValueError(f"fps variant {text!r}: auto, hostloop, nograph or sweep:INNER:DELTA")


def accelerated(mesh, n_landmarks, device, tuning):
    """Accelerated MDS as the ``accelerated_mds_*`` rows compute it, its geodesic solver built
    with ``tuning``."""
    from canonforms.canon import GeodesicSolver
    from canonforms.canon.mds import nystrom_mds
    from canonforms.canon.sampling import farthest_point_sampling

    solver = GeodesicSolver(mesh.vertices, mesh.faces, device=device, tuning=tuning)
    idx, DL = farthest_point_sampling(mesh.vertices, mesh.faces, n_landmarks, seed=0, solver=solver)
    np.square(DL, out=DL)
    return nystrom_mds(DL.T, np.asarray(idx, dtype=np.int64), 3)


def timeit(fn, repeat):
    """(median, min, max, last result) of ``repeat`` wall times (:func:`common.timed`)."""
    t = common.timed(fn, repeat)
    return t.median, t.min, t.max, t.out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="2000,5000,10000")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--iters", type=int, default=5, help="SMACOF updates per timed run")
    ap.add_argument("--peer-max-n", type=int, default=5000, help="largest n for the CPU peers")
    ap.add_argument("--nm-iters", type=int, default=3,
                    help="non-metric updates per timed run on a GPU (capped by --iters)")
    ap.add_argument("--nm-variants", choices=("all", "default"), default="all",
                    help="on a GPU, time every non-metric (form, isotonic) variant or only the default")
    ap.add_argument("--tag", default="", help="suffix for the result files (several runs on one device)")
    ap.add_argument("--large", action="store_true")
    ap.add_argument("--pass-variants", nargs="*", default=["r4u1", "r2u1", "r2u2", "r4u2", "r2u4", "r4u4",
                                                              "r8u1", "r8u2", "r4u1t128", "r4u2t512"],
                    help="CUDA Guttman pass forms timed with --large: rR[uU][tT] = R rows a block, "
                         "U columns a trip, T threads a block")
    ap.add_argument("--accelerated", action="store_true",
                    help="time accelerated MDS (10 and 20 landmarks) on a 10k-vertex mesh (also part of --large)")
    ap.add_argument("--large-parts", default="ls,classical,accelerated,classic",
                    help="with --large: which of LS-MDS at 15k (ls), classical scaling at 15k, accelerated MDS "
                         "at 10k and classic MDS end to end at 15k to run")
    ap.add_argument("--fps-variants", nargs="*", default=["auto"],
                    help="CUDA, with --accelerated/--large: farthest-point sampling settings timed end to end: "
                         "auto, hostloop (one host round trip a row), nograph (device sampling uncaptured), "
                         "sweep:INNER:DELTA (the few-rows sweep settings)")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results"))
    args = ap.parse_args()

    from canonforms.kernels.device import resolve_device
    from canonforms.kernels.smacof import GuttmanOperator, NonmetricOperator, SortedPairs
    import warp

    dev = resolve_device(args.device)
    sync = (lambda: warp.synchronize_device(dev.name)) if dev.is_warp else (lambda: None)
    try:
        from sklearn.manifold import smacof as sk_smacof
        import sklearn

        sk_version = sklearn.__version__
    except ImportError:
        sk_smacof, sk_version = None, None
        print("note: scikit-learn not installed: its columns are skipped")
    print(f"device {common.device_name(dev)}; warp {warp.__version__}; numpy {np.__version__}; "
          f"sklearn {sk_version}; canonforms {common.release_label()}")
    rows, notes = [], []
    it = args.iters

    cases = [(f"random n={n}", n, None) for n in map(int, args.sizes.split(","))]
    cases.append(("tube geodesics", None, (60, 34)))
    for label, n, mesh_shape in cases:
        if mesh_shape is not None:
            from canonforms.canon.geodesics import geodesic_distances

            mesh = tube_mesh(*mesh_shape)
            D = geodesic_distances(mesh.vertices, mesh.faces, method="fmm", device=args.device)
            np.fill_diagonal(D, 0.0)
            n = len(D)
            X0 = np.random.default_rng(0).uniform(size=(n, 3))
            label = f"tube geodesics n={n}"
        else:
            D, X0 = _problem(n)
        row = {"case": label, "n": n}
        t0 = time.perf_counter()
        op = GuttmanOperator(D, device=dev, max_iter=it)
        sync()
        row["upload_s"] = time.perf_counter() - t0
        op.run(X0, max_iter=1, rtol=0.0)  # compile / warm up
        med, lo, hi, (X, hist, k) = timeit(lambda: op.run(X0, max_iter=it, rtol=0.0, check_every=it + 1),
                                           args.repeat)
        row["ours_metric_ms"] = 1e3 * med / (it + 1)  # it updates + the final stress pass
        row["ours_metric_spread_ms"] = [1e3 * lo / (it + 1), 1e3 * hi / (it + 1)]
        row["ours_metric_stress1"] = float(np.sqrt(hist[-1, 0] / hist[-1, 1]))
        # non-metric: the one-off pair sort + upload, then (run with `nm_it` updates - run with 0) / nm_it,
        # so that every timed update includes one isotonic regression and one Guttman pass
        variants = [(None, None)]
        nm_it = it
        if not dev.is_cpu:
            # fewer updates on a GPU: a single-thread or host PAVA over ~10^7 groups takes ~1 s an update
            nm_it = min(it, args.nm_iters)
            if args.nm_variants == "all":
                # time every (form, isotonic) choice so that the defaults can be set from measurements
                variants += [(f, i) for f in (("pairs", "matrix") if dev.is_warp else ("matrix",))
                             for i in (("device", "host", "parallel") if dev.is_warp else ("device", "host"))]
        t0 = time.perf_counter()
        pairs = SortedPairs(np.ascontiguousarray(D, dtype=np.float32))
        row["ours_nonmetric_sort_s"] = time.perf_counter() - t0
        for form, iso in variants:
            t0 = time.perf_counter()
            nm = NonmetricOperator(D, device=dev, max_iter=nm_it, form=form, isotonic=iso,
                                   pairs=pairs if form is not None else None)
            sync()
            setup = time.perf_counter() - t0
            nm.run(X0, max_iter=1, rtol=0.0)  # compile / warm up
            rep = args.repeat if form is None else min(args.repeat, 2)
            med0, *_ = timeit(lambda: nm.run(X0, max_iter=0, rtol=0.0, check_every=nm_it + 1), rep)
            med, lo, hi, (Xn, hist_nm, _) = timeit(
                lambda: nm.run(X0, max_iter=nm_it, rtol=0.0, check_every=nm_it + 1), rep)
            key = "ours_nonmetric" if form is None else f"ours_nonmetric[{nm.form}/{nm.isotonic}]"
            if form is None:
                # the whole setup: validation, pair sort, uploads
                row["ours_nonmetric_setup_s"] = setup
                row["ours_nonmetric_form"] = f"{nm.form}/{nm.isotonic}"
            row[f"{key}_ms"] = 1e3 * (med - med0) / nm_it
            row[f"{key}_spread_ms"] = [1e3 * (lo - med0) / nm_it, 1e3 * (hi - med0) / nm_it]
            row[f"{key}_stress1"] = float(np.sqrt(hist_nm[-1, 0] / hist_nm[-1, 1]))
            del nm
        del pairs
        for c in [c for c in row if c.startswith("ours_nonmetric[") and c.endswith("_stress1")]:
            # every variant runs the same algorithm: same Stress-1 up to float32 rounding
            # (the default variant may run more updates on a GPU: compare only at equal counts)
            if nm_it == it and abs(row[c] - row["ours_nonmetric_stress1"]) > 1e-4 * row["ours_nonmetric_stress1"]:
                raise SystemExit(f"{label}: {c} = {row[c]} differs from the default variant")
        if n <= args.peer_max_n:
            med, lo, hi, (_, s1) = timeit(lambda: numpy_smacof(D, X0, it), 1)
            row["numpy_metric_ms"] = 1e3 * med / it
            row["numpy_metric_stress1"] = s1
            if sk_smacof is not None:
                kw = dict(n_components=3, init=X0, n_init=1, n_jobs=None, max_iter=it, verbose=0, eps=0.0,
                          random_state=0, return_n_iter=False, normalized_stress=True)
                med, lo, hi, (_, s1) = timeit(lambda: sk_smacof(D, metric=True, **kw), 1)
                row["sklearn_metric_ms"] = 1e3 * med / it
                row["sklearn_metric_stress1"] = float(s1)
                med, lo, hi, (_, s1) = timeit(lambda: sk_smacof(D, metric=False, **kw), 1)
                row["sklearn_nonmetric_ms"] = 1e3 * med / it
                if nm_it != it:
                    # the check compares equal update counts (ours ran nm_it on a GPU)
                    s1 = sk_smacof(D, metric=False, **dict(kw, max_iter=nm_it))[1]
                row["sklearn_nonmetric_stress1"] = float(s1)
                row["nonmetric_check_updates"] = nm_it
            ref = row.get("sklearn_metric_stress1", row["numpy_metric_stress1"])
            if abs(row["ours_metric_stress1"] - ref) > 1e-4 * ref:
                # a failed check is reported loudly next to the time, and the run goes on
                notes.append(f"CHECK FAILED {label}: metric Stress-1 {row['ours_metric_stress1']} != peer {ref}")
                print(notes[-1])
            if "sklearn_nonmetric_stress1" in row:
                r = row["ours_nonmetric_stress1"] / row["sklearn_nonmetric_stress1"]
                if not 0.99 <= r <= 1.0 + 1e-6:
                    notes.append(f"CHECK FAILED {label}: non-metric Stress-1 ratio {r} to scikit-learn")
                    print(notes[-1])
        else:
            notes.append(f"{label}: CPU peers skipped (n > --peer-max-n)")
        for kind in ("metric", "nonmetric"):
            for peer in ("sklearn", "numpy"):
                if f"{peer}_{kind}_ms" in row:
                    row[f"speedup_vs_{peer}_{kind}"] = row[f"{peer}_{kind}_ms"] / row[f"ours_{kind}_ms"]
        print(json.dumps(row))
        rows.append(row)
        del op

    large = {}
    parts = set(args.large_parts.split(","))
    if args.large and parts & {"ls", "classical"}:
        D, X0 = _problem(15000)
        from canonforms.kernels.smacof import SmacofTuning

        cases = []
        if "ls" in parts:
            cases = [("float32", SmacofTuning()), ("float32_precise", SmacofTuning(fast_math=False))]
            if dev.is_cuda:
                cases += [(f"float32_{v}", parse_pass_variant(v)) for v in args.pass_variants]
        for label, tuning in cases:
            # float32_precise: the pass without fast math; float32_rRuUtT: the CUDA pass with R rows a
            # block, U columns a trip and T threads a block (kernels.smacof.guttman_pass_kernel)
            if label != "float32" and not dev.is_cuda:
                continue
            try:
                op = GuttmanOperator(D, device=dev, max_iter=100, tuning=tuning)
                op.run(X0, max_iter=1, rtol=0.0)
                # check_every = 101: the 101 passes are queued without a host synchronisation in between
                med, lo, hi, (X, hist, k) = timeit(
                    lambda: op.run(X0, max_iter=100, rtol=0.0, check_every=101), args.repeat)
            except Exception as exc:  # one failing variant must not cost the rest of the run
                notes.append(f"{label}: FAILED {exc!r}"[:300])
                print(notes[-1], flush=True)
                continue
            tag16 = "" if label == "float32" else "_" + label
            large[f"ls_mds_100_iter_n15000{tag16}_s"] = [med, lo, hi]
            large[f"ls_mds_100_iter_n15000{tag16}_stress1"] = [float(np.sqrt(hist[-1, 0] / hist[-1, 1]))] * 3
            print(f"  LS-MDS 100 it n=15000 {label}: {med:.4f} s", flush=True)
            del op
        if dev.is_warp and "classical" in parts:
            # classical scaling alone with D already on the device (the classic_mds GPU path), vs host eigsh
            from canonforms.canon.mds import classical_scaling

            Dw = warp.array(D.astype(np.float32), dtype=warp.float32, device=dev.name)
            Xd = classical_scaling(Dw, 3, device=dev.name, solver="subspace")  # compiles the kernels
            med, lo, hi, Xd = timeit(lambda: classical_scaling(Dw, 3, device=dev.name, solver="subspace"),
                                     args.repeat)
            large["classical_scaling_device_n15000_s"] = [med, lo, hi]
            t0 = time.perf_counter()
            Xh = classical_scaling(D, 3, solver="eigsh")
            th = time.perf_counter() - t0
            large["classical_scaling_host_eigsh_n15000_s"] = [th] * 3
            large["classical_scaling_device_n15000_speedup_vs_eigsh"] = [th / med] * 3
            # the three top eigenvalues of isotropic points are nearly equal: compare up to a rotation
            U, _, Vt = np.linalg.svd(Xd.T @ Xh)
            large["classical_scaling_device_n15000_procrustes_rel"] = [float(
                np.linalg.norm(Xd @ (U @ Vt) - Xh) / np.linalg.norm(Xh))] * 3
            del Dw
        del D
    if (args.large and "accelerated" in parts) or args.accelerated:
        from canonforms.canon import canonical_form

        m10 = tube_mesh(250, 40)  # 10,002 vertices
        fps_variants = args.fps_variants if dev.is_cuda else ["auto"]
        for fv in fps_variants:
            suffix = "" if fv == "auto" else "_" + fv.replace(":", "_").replace(".", "p")
            try:
                tuning = parse_fps_variant(fv)
                for meth, q in (("accelerated_mds_10", 10), ("accelerated_mds_20", 20)):
                    if fv == "auto":  # the registered row itself
                        run = lambda: canonical_form(m10, meth, device=args.device)  # noqa: E731
                        canonical_form(tube_mesh(30, 10), meth, device=args.device)  # compile outside the timing
                    else:
                        run = lambda: accelerated(m10, q, args.device, tuning)  # noqa: E731
                        accelerated(tube_mesh(30, 10), q, args.device, tuning)
                    med, lo, hi, _ = timeit(run, max(args.repeat, 3))
                    large[f"{meth}_n{m10.n_vertices}{suffix}_s"] = [med, lo, hi]
                    print(f"  {meth} n={m10.n_vertices} fps {fv}: {med * 1e3:.1f} ms", flush=True)
            except Exception as exc:  # one failing variant must not cost the rest of the run
                notes.append(f"accelerated fps {fv}: FAILED {exc!r}"[:300])
                print(notes[-1], flush=True)
    if args.large and "classic" in parts:
        from canonforms.canon import canonical_form

        m15 = tube_mesh(375, 40)  # 15,002 vertices
        canonical_form(tube_mesh(30, 10), "classic_mds", device=args.device)  # compile outside the timing
        med, lo, hi, _ = timeit(lambda: canonical_form(m15, "classic_mds", device=args.device), 3)
        large[f"classic_mds_end_to_end_n{m15.n_vertices}_s"] = [med, lo, hi]
    if large:
        print(json.dumps(large))

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stamp = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    meta = {"date": stamp, "device": dev.name, "host": common.cpu_model(),
            # the card by name: runs on two kinds of card must not be compared as one
            "card": common.device_name(dev), "canonforms": common.release_label(),
            "warp": warp.__version__, "numpy": np.__version__, "sklearn": sk_version,
            "iters": it, "repeat": args.repeat, "notes": notes,
            # this project's CPU box is shared: the load says how far absolute times are inflated
            "loadavg_1min_at_end": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}
    tag = dev.name.replace(":", "") + args.tag
    (out / f"bench_smacof_{tag}.json").write_text(json.dumps({"meta": meta, "rows": rows, "large": large},
                                                             indent=2))
    cols = ["case", "ours_metric_ms", "sklearn_metric_ms", "numpy_metric_ms", "speedup_vs_sklearn_metric",
            "ours_nonmetric_ms", "sklearn_nonmetric_ms", "speedup_vs_sklearn_nonmetric",
            "ours_metric_stress1", "ours_nonmetric_stress1", "sklearn_nonmetric_stress1", "upload_s",
            "ours_nonmetric_setup_s"]
    vcols = sorted({c for r in rows for c in r if c.startswith("ours_nonmetric[") and c.endswith("_ms")})
    cols += vcols
    lines = [f"# SMACOF per-iteration timings ({dev.name}: {meta['card']}, {stamp})", "",
             f"warp {warp.__version__}, numpy {np.__version__}, scikit-learn {sk_version}; "
             f"{it} updates a run, median of {args.repeat}; ms per iteration; "
             f"load average at the end {meta['loadavg_1min_at_end']}.", "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = []
        for c in cols:
            v = r.get(c, "-")
            cells.append(f"{v:.4g}" if isinstance(v, float) else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    for k, v in large.items():
        if k.endswith("_stress1"):
            lines.append(f"- {k}: {v[0]:.6g}")
        else:
            lines.append(f"- {k}: median {v[0]:.4g} s (min {v[1]:.4g}, max {v[2]:.4g})")
    for nline in notes:
        lines.append(f"- note: {nline}")
    (out / f"bench_smacof_{tag}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
