#!/usr/bin/env python3
"""Micro-benchmark: CM-BOF descriptors per model and clock matching per pair.

    python bench/bench_cmbof.py                                  # CPU (Warp CPU kernels)
    python bench/bench_cmbof.py --device cuda --sizes 60,1200 --repeat 3
    python bench/bench_cmbof.py --device cuda --cross 300,1200            # query set vs set

Full settings (66 views of 256 x 256, 1500-word random codebook, SIFT cap 200
a view):

* **descriptors**, on the built-in data set (``load_dataset("synthetic")``,
  else the synthetic generator, else generated bumpy spheres when neither is
  importable, e.g. without scikit-image): ``CMBOF(symmetries=48)
  .fit_transform`` per model, split into pose / render / SIFT (rendered
  views) / SIFT (mirrored views, only needed for 48 symmetries) /
  histograms; median, min and max over the models.  Also one ~30k-triangle
  mesh (a bumpy uv sphere): render and the whole descriptor, median of
  ``--repeat``.
* **quality**: NN FT ST E DCG of the data set's distance matrix with 24 and
  48 symmetries (when the data set has classes and the metrics exist).
* **matching**: all pairs of ``N`` shapes for each ``N`` in ``--sizes``
  (descriptors resampled from the data set's), clock matching on ``--device``
  for 24 and 48 symmetries, median of ``--repeat``; the peer is the numpy
  :func:`clock_match_reference` on the first ``--ref-size`` shapes: the
  kernel is checked against it first (max abs difference) and the speed
  reported as the ratio of their per-pair times.
* **query vs set**: ``--cross NA,NB`` query shapes against a set
  (``CMBOF.distances(A, B)``, the ``Na * Nb``-pair kernel), next to the
  all-pairs kernel on the stacked sets that the same matrix costs otherwise
  (``distances(concatenate([A, B]))[:Na, Na:]``), for 24 and 48 symmetries;
  checked first against the numpy ``clock_match_reference(A, perms, H_b=B)``
  on ``--ref-size`` shapes a side, and against the stacked block.

Writes ``bench_cmbof_<device>.json`` and ``.md`` under ``--out``.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))

import common  # noqa: E402
from common import bumps, device_name, icosphere, stats, uv_sphere_mesh, versions  # noqa: E402


def _need_cv2():
    try:
        import cv2  # noqa: F401
    except ImportError:
        sys.exit(
            "bench_cmbof: OpenCV (cv2) is not importable. CM-BOF's SIFT features need it:"
            " pip install opencv-python-headless (or carry its wheel to this machine)."
        )


# ----------------------------------------------------------------------------- meshes

def fallback_dataset(n_classes=6, per_class=5):
    """Bumpy spheres: a class is a bump pattern, its members jitter bump heights and stretch."""
    from canonforms.canon import Mesh

    V0, F = icosphere(4)
    meshes, labels = [], []
    for c in range(n_classes):
        for j in range(per_class):
            rng = np.random.default_rng(1000 * c + j)
            r = 1 + (bumps(V0, c) - 1) * (1 + 0.1 * rng.standard_normal())
            axes = np.array([1.0, 0.8, 0.6]) * (1 + 0.05 * rng.standard_normal(3))
            meshes.append(Mesh(V0 * r[:, None] * axes, F, name=f"bumpy{c}_{j}"))
            labels.append(f"bumpy{c}")
    return meshes, labels, "bumpy-spheres (generated: no synthetic data set importable)"


def dataset(n_models: int | None):
    try:
        from canonforms.retrieval import load_dataset

        ds = load_dataset("synthetic")
        meshes, labels, name = list(ds.meshes), list(ds.labels), "synthetic (load_dataset)"
    except Exception:  # noqa: BLE001 - any failure: fall back, and say which set was used
        try:
            from canonforms.retrieval.synthetic import generate

            meshes = generate()
            labels = [m.metadata["class"] for m in meshes]
            name = "synthetic (generate(): 10 classes x 2 subjects x 3 poses)"
        except Exception:  # noqa: BLE001
            meshes, labels, name = fallback_dataset()
    if n_models is not None and n_models < len(meshes):
        # keep whole classes spread: every k-th model
        idx = np.linspace(0, len(meshes) - 1, n_models).round().astype(int)
        meshes, labels = [meshes[i] for i in idx], [labels[i] for i in idx]
    return meshes, labels, name


def timed(fn, repeat):
    """(last result, :func:`common.stats` of the wall times) of ``repeat`` runs."""
    t = common.timed(fn, repeat)
    return t.out, stats(t.times)


def _view_distance_sum(Ha, Hb):
    """Summed CM-BOF view distance between two (k, K) histogram stacks, views paired in order."""
    mn = np.minimum(Ha, Hb).sum(1)
    mx = np.maximum(Ha.sum(1), Hb.sum(1))
    return float(np.where(mx > 0, 1.0 - mn / np.where(mx > 0, mx, 1.0), 0.0).sum())


def sift_thread_scaling(mesh, resolution, dev, repeat):
    """Wall and CPU seconds of SIFT on one model's 66 views for several thread counts.

    ``n_jobs`` Python threads over the views (each with one OpenCV thread, the
    default of :func:`sift_descriptors` when ``n_jobs > 1``), and ``n_jobs=1``
    with OpenCV's own threading left at its default (all cores).
    """
    import cv2

    from canonforms.kernels.raster import render_depth
    from canonforms.retrieval.features import sift_descriptors
    from canonforms.retrieval.pose import pose_normalise
    from canonforms.retrieval.views import view_directions, view_frames

    posed, _ = pose_normalise(mesh, device=dev)
    depth = render_depth(posed.V, posed.F, view_directions(), resolution=resolution, device=dev,
                         up=view_frames()[:, 1])
    ncpu = os.cpu_count() or 1
    jobs = sorted({j for j in (1, 2, 4, 8, 16, 32, ncpu) if j <= ncpu})
    ref = sift_descriptors(depth, max_features=200, n_jobs=1)
    rows = []
    for j in jobs:
        for cv_threads in ((1, ncpu) if j == 1 else (1,)):
            prev = cv2.getNumThreads()
            cv2.setNumThreads(cv_threads)
            try:
                walls, cpus = [], []
                for _ in range(max(repeat, 3)):
                    t0, c0 = time.perf_counter(), time.process_time()
                    out = sift_descriptors(depth, max_features=200, n_jobs=j)
                    walls.append(time.perf_counter() - t0)
                    cpus.append(time.process_time() - c0)
            finally:
                cv2.setNumThreads(prev)
            same = all(np.array_equal(a, b) for a, b in zip(out, ref))
            rows.append({"n_jobs": j, "opencv_threads": cv_threads if j == 1 else 1, "wall": stats(walls),
                         "cpu": stats(cpus), "same_as_serial": same})
            print(f"SIFT 66 views, {j} threads (OpenCV threads {rows[-1]['opencv_threads']}):"
                  f" wall {rows[-1]['wall']['median'] * 1e3:.0f} ms, CPU {rows[-1]['cpu']['median'] * 1e3:.0f} ms,"
                  f" same as serial: {same}", flush=True)
    return rows


def cross_matching(H, Na, Nb, dev, repeat, nref, codebook):
    """Query set vs set: the ``Na * Nb``-pair kernel against the stacked all-pairs kernel.

    ``H (N, 132, K)`` descriptors resampled into ``A (Na, ...)`` and
    ``B (Nb, ...)``; times ``CMBOF.distances(A, B)`` (cross) and
    ``CMBOF.distances(concatenate([A, B]))[:Na, Na:]`` (stacked) for 24 and 48
    symmetries, after checking the cross kernel against the numpy reference
    on the first ``nref`` shapes of each side and the stacked block.
    """
    from canonforms.kernels.clockmatch import clock_match, clock_match_reference
    from canonforms.retrieval.cmbof import CMBOF, mirror_permutations
    from canonforms.retrieval.views import rotation_permutations

    rng = np.random.default_rng(1)
    A = np.ascontiguousarray(H[rng.integers(0, len(H), Na)])
    B = np.ascontiguousarray(H[rng.integers(0, len(H), Nb)])
    rot = rotation_permutations().astype(np.int32)
    qa, qb = A[:min(nref, Na)], B[:min(nref, Nb)]
    err = {
        "24": float(np.abs(clock_match(qa[:, :66], rot, H_b=qb[:, :66], device=dev)
                           - clock_match_reference(qa[:, :66], rot, H_b=qb[:, :66])).max()),
        "mirror": float(np.abs(clock_match(qa, mirror_permutations(), H_b=qb, device=dev)
                               - clock_match_reference(qa, mirror_permutations(), H_b=qb)).max()),
    }
    out = {"Na": Na, "Nb": Nb, "reference_shapes": [len(qa), len(qb)], "max_abs_diff_vs_reference": err}
    for sym in (24, 48):
        cm = CMBOF(symmetries=sym, device=dev, progress=False)
        cm.codebook_ = codebook
        As, Bs = (A[:, :66], B[:, :66]) if sym == 24 else (A, B)
        AB = np.concatenate([As, Bs])
        cm.distances(As[:2], Bs[:3])  # compile outside the timed region
        Dc, tc = timed(lambda: cm.distances(As, Bs), repeat)
        Ds, ts = timed(lambda: cm.distances(AB)[:Na, Na:], repeat)
        out[str(sym)] = {"cross": tc, "stacked": ts, "speedup": ts["median"] / tc["median"],
                         "cross_per_pair_s": tc["median"] / (Na * Nb),
                         "max_abs_diff_vs_stacked": float(np.abs(Dc - Ds).max())}
        print(f"query vs set {Na} x {Nb}, {sym} symmetries: cross {tc['median']:.3f} s"
              f" (min {tc['min']:.3f}, max {tc['max']:.3f}), stacked {ts['median']:.3f} s"
              f" (min {ts['min']:.3f}, max {ts['max']:.3f}): {out[str(sym)]['speedup']:.2f}x;"
              f" max |cross - stacked| {out[str(sym)]['max_abs_diff_vs_stacked']:.2g}", flush=True)
    print(f"query vs set vs numpy reference ({len(qa)} x {len(qb)} shapes): max |diff| {err}", flush=True)
    return out


def pose_scorer_timing(mesh, dev, repeat, ks=(512, 16)):
    """numpy ``_scores`` vs the device ``ProjectedAreaScorer`` on one mesh's area-weighted normals (float32)."""
    from canonforms.kernels.pose import ProjectedAreaScorer
    from canonforms.retrieval.rectilinearity import _scores, _spread_rotations

    V, F = mesh.V, mesh.F
    N = (0.5 * np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])).astype(np.float32)
    sc = ProjectedAreaScorer(N, dev)
    out = {"n_faces": int(len(F)), "k": {}}
    for k in ks:
        R = _spread_rotations(k)
        ref, t_np = timed(lambda: _scores(N, R), max(repeat, 5))
        got = sc.scores(R)  # compile / warm up outside the timed region
        _, t_dev = timed(lambda: sc.scores(R), max(repeat, 5))
        out["k"][str(k)] = {"numpy_s": t_np, "device_s": t_dev, "speedup": t_np["median"] / t_dev["median"],
                            "max_rel_diff": float(np.max(np.abs(got / ref - 1)))}
        print(f"pose scores, {len(F)} faces x {k} rotations: numpy {t_np['median'] * 1e3:.3f} ms,"
              f" {dev} scorer {t_dev['median'] * 1e3:.3f} ms ({out['k'][str(k)]['speedup']:.1f}x),"
              f" max rel diff {out['k'][str(k)]['max_rel_diff']:.1e}", flush=True)
    return out


# ----------------------------------------------------------------------------- main

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default=None,
                    help="comma-separated N for all-pairs matching (default 20,60 on the CPU, 60,300,1200 on cuda)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results"))
    ap.add_argument("--n-models", type=int, default=None, help="use at most this many data-set models")
    ap.add_argument("--ref-size", type=int, default=8, help="shapes for the numpy reference check")
    ap.add_argument("--resolution", type=int, default=256)
    ap.add_argument("--n-words", type=int, default=1500)
    ap.add_argument("--big-faces", type=int, default=30000)
    ap.add_argument("--cross", default=None,
                    help="NA,NB for query-vs-set matching (default 20,60 on the CPU, 300,1200 on cuda)")
    args = ap.parse_args(argv)
    _need_cv2()
    import cv2

    from canonforms.kernels.clockmatch import clock_match, clock_match_reference
    from canonforms.kernels.raster import render_depth
    from canonforms.retrieval.cmbof import CMBOF, mirror_permutations
    from canonforms.retrieval.pose import pose_normalise
    from canonforms.retrieval.views import rotation_permutations, view_directions, view_frames

    dev = args.device
    sizes = [int(s) for s in (args.sizes or ("60,300,1200" if dev.startswith("cuda") else "20,60")).split(",")]
    dname = device_name(dev)
    print(f"device: {dname}", flush=True)
    report = {"date": _dt.datetime.now().isoformat(timespec="seconds"), "device": dev, "device_name": dname,
              "versions": {**versions("opencv-python-headless", "scikit-learn"), "opencv": cv2.__version__}, "settings": {"resolution": args.resolution, "n_words": args.n_words,
                                                   "codebook": "random", "max_features_per_view": 200}}

    meshes, labels, dsname = dataset(args.n_models)
    print(f"data set: {dsname}: {len(meshes)} models, {np.mean([m.n_faces for m in meshes]):.0f} faces on average",
          flush=True)
    report["dataset"] = {"name": dsname, "n_models": len(meshes),
                         "mean_faces": float(np.mean([m.n_faces for m in meshes]))}

    # warm-up: compile the kernels outside the timed region
    warm = CMBOF(resolution=128, n_words=8, symmetries=48, device=dev, progress=False)
    warm.distances(warm.fit_transform(meshes[:2]))

    # --- descriptors on the data set
    # pipeline=False: each mesh's stages timed alone (latency); the pipelined throughput follows
    cm = CMBOF(resolution=args.resolution, n_words=args.n_words, symmetries=48, device=dev, progress=False,
               pipeline=False)
    t0 = time.perf_counter()
    H = cm.fit_transform(meshes)
    t_fit = time.perf_counter() - t0
    tim = {k: stats(v) for k, v in cm.timings_.items() if isinstance(v, list) and not k.startswith("cpu_")}
    tim["descriptor_24"] = stats([cm.timings_["descriptor"][i] - cm.timings_["sift_mirror"][i]
                                  for i in range(len(meshes))])
    cpu_tim = {k[4:]: stats(v) for k, v in cm.timings_.items() if k.startswith("cpu_")}
    cpu_tim["descriptor_24"] = stats([cm.timings_["cpu_descriptor"][i] - cm.timings_["cpu_sift_mirror"][i]
                                      for i in range(len(meshes))])
    feats = H[:, :66].sum(-1)
    report["descriptors"] = {"per_model": tim, "per_model_cpu": cpu_tim, "fit_transform_total_s": t_fit,
                             "features_per_view_mean": float(feats.mean()),
                             "empty_views_fraction": float((feats == 0).mean()),
                             "pose_methods": {m: sum(p.method == m for p in cm.poses_) for m in ("pca", "rectilinearity")}}
    print(f"descriptors: {t_fit:.1f} s for {len(meshes)} models; per model median "
          + ", ".join(f"{k} {v['median'] * 1e3:.1f} ms" for k, v in tim.items()), flush=True)

    # --- throughput: the next meshes posed and rendered while the SIFT threads describe the last ones
    thr = {}
    for sym in (24, 48):
        cmt = CMBOF(resolution=args.resolution, n_words=args.n_words, symmetries=sym, device=dev, progress=False)
        cmt.codebook_ = cm.codebook_
        Ht = cmt.transform(meshes)
        same = bool(np.array_equal(Ht, H if sym == 48 else H[:, :66]))
        thr[str(sym)] = {"per_model_s": cmt.timings_["descriptor_throughput"], "same_descriptors": same}
        print(f"pipelined throughput, {sym} symmetries: {cmt.timings_['descriptor_throughput'] * 1e3:.1f} ms a model"
              f" (same descriptors as serial: {same})", flush=True)
    report["descriptors"]["throughput"] = thr

    # --- 48 symmetries with the mirrored views' descriptors permuted instead of recomputed
    cmp_ = CMBOF(resolution=args.resolution, n_words=args.n_words, symmetries=48, device=dev, progress=False,
                 mirror_features="permute", pipeline=False)
    cmp_.codebook_ = cm.codebook_
    Hp = cmp_.transform(meshes)
    tim_p = {k: stats(v) for k, v in cmp_.timings_.items() if isinstance(v, list) and not k.startswith("cpu_")}
    report["descriptors"]["per_model_permute"] = tim_p
    report["descriptors"]["permute_vs_recompute_mirror_rows"] = {
        "summed_view_distance_median": float(np.median([
            _view_distance_sum(H[i, 66:], Hp[i, 66:]) for i in range(len(meshes))])),
        "summed_view_distance_between_models_median": float(np.median([
            _view_distance_sum(H[i, 66:], H[(i + 1) % len(meshes), 66:]) for i in range(len(meshes))])),
    }
    print("48 symmetries, permuted mirror descriptors: per model median "
          + ", ".join(f"{k} {v['median'] * 1e3:.1f} ms" for k, v in tim_p.items()), flush=True)

    # --- SIFT thread scaling on one model's 66 views
    report["sift_threads"] = sift_thread_scaling(meshes[0], args.resolution, dev, args.repeat)

    # --- one ~30k-triangle mesh
    big = uv_sphere_mesh(args.big_faces)
    posed, _ = pose_normalise(big, device=dev)
    dirs, up = view_directions(), view_frames()[:, 1]
    render_depth(posed.V, posed.F, dirs, resolution=args.resolution, device=dev, up=up)
    _, t_render = timed(lambda: render_depth(posed.V, posed.F, dirs, resolution=args.resolution, device=dev, up=up),
                        max(args.repeat, 3))
    cm24 = CMBOF(resolution=args.resolution, n_words=args.n_words, symmetries=24, device=dev, progress=False)
    cm24.codebook_ = cm.codebook_
    _, t_desc = timed(lambda: cm24.transform([big]), args.repeat)
    big_parts = {k: v[0] for k, v in cm24.timings_.items() if isinstance(v, list)}
    report["big_mesh"] = {"n_faces": big.n_faces, "render_66_s": t_render, "descriptor_24_s": t_desc,
                          "last_split_s": big_parts}
    print(f"{big.n_faces}-triangle mesh: render 66 views {t_render['median'] * 1e3:.1f} ms,"
          f" whole descriptor {t_desc['median'] * 1e3:.0f} ms", flush=True)
    report["pose_scores"] = pose_scorer_timing(big, dev, args.repeat)

    # --- quality on the data set
    D48 = cm.distances(H)
    D24 = cm24.distances(H[:, :66])
    D48p = cmp_.distances(Hp)
    report["quality"] = {}
    try:
        from canonforms.retrieval import evaluate

        if len(set(labels)) > 1:
            for name, D in (("24", D24), ("48", D48), ("48 permuted mirror", D48p)):
                s = evaluate(D, labels)
                report["quality"][name] = {k: float(getattr(s, k)) for k in ("nn", "ft", "st", "e", "dcg")}
                print(f"quality, {name} symmetries: {s}", flush=True)
    except (ImportError, ValueError) as exc:  # no metrics, or too few models a class (--n-models)
        print(f"quality: skipped ({exc})", flush=True)

    # --- matching: correctness against the numpy reference first
    rng = np.random.default_rng(0)
    nref = min(args.ref_size, len(meshes))
    Hr = np.ascontiguousarray(H[:nref])
    rot = rotation_permutations().astype(np.int32)
    mir = mirror_permutations()
    D_ref24, t_ref24 = timed(lambda: clock_match_reference(Hr[:, :66], rot), 1)
    D_ref_m, t_ref_m = timed(lambda: clock_match_reference(Hr, mir), 1)
    D_dev24 = clock_match(np.ascontiguousarray(Hr[:, :66]), rot, device=dev)
    D_dev_m = clock_match(Hr, mir, device=dev)
    err = {"24": float(np.abs(D_dev24 - D_ref24).max()), "mirror": float(np.abs(D_dev_m - D_ref_m).max())}
    print(f"clock matching vs numpy reference ({nref} shapes): max |diff| {err}", flush=True)
    _, t_dev24_small = timed(lambda: clock_match(np.ascontiguousarray(Hr[:, :66]), rot, device=dev), args.repeat)
    ref_pp = t_ref24["median"] / nref**2
    match = {"reference_n": nref, "max_abs_diff_vs_reference": err,
             "reference_per_pair_s_24": ref_pp, "reference_per_pair_s_mirror": t_ref_m["median"] / nref**2,
             "device_per_pair_s_24_at_reference_n": t_dev24_small["median"] / nref**2, "sizes": {}}
    for N in sizes:
        idx = rng.integers(0, len(H), N)
        HN = np.ascontiguousarray(H[idx])
        HN66 = np.ascontiguousarray(HN[:, :66])
        clock_match(HN66[:2], rot, device=dev)
        _, t24 = timed(lambda: clock_match(HN66, rot, device=dev), args.repeat)
        _, tm = timed(lambda: clock_match(HN, mir, device=dev), args.repeat)
        row = {"24": t24, "48": {"median": t24["median"] + tm["median"]},
               "per_pair_24_s": t24["median"] / N**2, "per_pair_48_s": (t24["median"] + tm["median"]) / N**2,
               "speedup_vs_numpy_24": ref_pp / (t24["median"] / N**2)}
        match["sizes"][str(N)] = row
        print(f"matching N={N}: 24 symmetries {t24['median']:.3f} s (min {t24['min']:.3f}, max {t24['max']:.3f}),"
              f" 48 symmetries {row['48']['median']:.3f} s; per pair {row['per_pair_24_s'] * 1e6:.2f} us"
              f" = {row['speedup_vs_numpy_24']:.0f}x numpy", flush=True)
    report["matching"] = match
    na, nb = (int(x) for x in (args.cross or ("300,1200" if dev.startswith("cuda") else "20,60")).split(","))
    report["cross"] = cross_matching(H, na, nb, dev, args.repeat, min(args.ref_size, 4), cm.codebook_)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = dev.replace(":", "")
    (out / f"bench_cmbof_{tag}.json").write_text(json.dumps(report, indent=2))
    (out / f"bench_cmbof_{tag}.md").write_text(markdown(report))
    print(f"wrote {out / f'bench_cmbof_{tag}.md'}")


def markdown(r) -> str:
    v = r["versions"]
    L = [f"# CM-BOF benchmark ({r['date']})", "",
         f"Device: {r['device_name']}; CPU {v['cpu']}. numpy {v['numpy']}, scipy {v['scipy']},"
         f" warp {v['warp-lang']}, OpenCV {v['opencv']}, Python {v['python']}, {v['cpu_count']} CPU cores.", "",
         f"Settings: {r['settings']['resolution']}x{r['settings']['resolution']} views, "
         f"{r['settings']['n_words']} random words, at most {r['settings']['max_features_per_view']} SIFT features a view.",
         "", f"## Descriptors per model: {r['dataset']['name']}, {r['dataset']['n_models']} models,"
         f" {r['dataset']['mean_faces']:.0f} faces on average", "",
         "| stage | median ms | min ms | max ms | CPU median ms (all threads) | median ms, mirror permuted |",
         "| --- | ---: | ---: | ---: | ---: | ---: |"]
    d = r["descriptors"]
    def ms(x):
        return f"{x['median'] * 1e3:.1f}" if x else ""

    for k, s in d["per_model"].items():
        c = d.get("per_model_cpu", {}).get(k)
        p = d.get("per_model_permute", {}).get(k)
        L.append(f"| {k} | {ms(s)} | {s['min'] * 1e3:.1f} | {s['max'] * 1e3:.1f} | {ms(c)} | {ms(p)} |")
    if d.get("throughput"):
        L += ["", "Pipelined (`CMBOF(pipeline=True)`, the default: the next meshes posed and rendered while the"
              " SIFT threads describe the previous ones), wall time a model over the whole set: "
              + "; ".join(f"{k} symmetries {v['per_model_s'] * 1e3:.1f} ms (descriptors equal to serial:"
                          f" {v['same_descriptors']})" for k, v in d["throughput"].items()) + "."]
    L += ["", f"SIFT features a view: {d['features_per_view_mean']:.1f} on average,"
          f" {100 * d['empty_views_fraction']:.1f}% empty views; poses chosen: {d['pose_methods']}."
          " `descriptor` includes the mirrored views' SIFT (48 symmetries); `descriptor_24` leaves it out;"
          " the last column derives the mirrored views' descriptors by the bin permutation (no second SIFT run).", ""]
    if "permute_vs_recompute_mirror_rows" in d:
        q = d["permute_vs_recompute_mirror_rows"]
        L += [f"Mirrored-view histograms, permuted vs recomputed: summed view distance median"
              f" {q['summed_view_distance_median']:.1f} of 66 (between consecutive models:"
              f" {q['summed_view_distance_between_models_median']:.1f}).", ""]
    if r.get("sift_threads"):
        L += ["## SIFT on one model's 66 views: thread scaling", "",
              "| threads | OpenCV threads | wall median ms | CPU median ms | same as serial |",
              "| ---: | ---: | ---: | ---: | --- |"]
        for row in r["sift_threads"]:
            L.append(f"| {row['n_jobs']} | {row['opencv_threads']} | {row['wall']['median'] * 1e3:.1f} |"
                     f" {row['cpu']['median'] * 1e3:.1f} | {row['same_as_serial']} |")
        L.append("")
    b = r["big_mesh"]
    L += [f"## One {b['n_faces']}-triangle mesh", "",
          f"Render 66 views: median {b['render_66_s']['median'] * 1e3:.1f} ms"
          f" (min {b['render_66_s']['min'] * 1e3:.1f}, max {b['render_66_s']['max'] * 1e3:.1f}); whole descriptor"
          f" (pose + render + SIFT + histograms, 24 symmetries): median {b['descriptor_24_s']['median'] * 1e3:.0f} ms;"
          " last split: " + ", ".join(f"{k} {x * 1e3:.0f} ms" for k, x in b["last_split_s"].items()) + ".", ""]
    ps = r.get("pose_scores")
    if ps:
        L += [f"Rectilinearity scores (`_scores`, float32) on its {ps['n_faces']} faces, numpy vs the device"
              " `ProjectedAreaScorer`: " + "; ".join(
                  f"{k} rotations {x['numpy_s']['median'] * 1e3:.3f} ms vs {x['device_s']['median'] * 1e3:.3f} ms"
                  f" ({x['speedup']:.1f}x, max rel diff {x['max_rel_diff']:.1e})" for k, x in ps["k"].items())
              + ".", ""]
    if r["quality"]:
        L += ["## Retrieval quality on the data set", "", "| symmetries | NN | FT | ST | E | DCG |",
              "| --- | ---: | ---: | ---: | ---: | ---: |"]
        for k, q in r["quality"].items():
            L.append(f"| {k} | {q['nn']:.3f} | {q['ft']:.3f} | {q['st']:.3f} | {q['e']:.3f} | {q['dcg']:.3f} |")
        L.append("")
    m = r["matching"]
    L += ["## All-pairs clock matching", "",
          f"Checked against numpy `clock_match_reference` on {m['reference_n']} shapes: max |diff|"
          f" {m['max_abs_diff_vs_reference']['24']:.2g} (24), {m['max_abs_diff_vs_reference']['mirror']:.2g}"
          f" (mirror half of 48). numpy reference: {m['reference_per_pair_s_24'] * 1e6:.0f} us a pair (24).", "",
          "| N | 24 sym. median s | min s | max s | 48 sym. s | us a pair (24) | x numpy (24) |",
          "| ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for N, row in m["sizes"].items():
        t = row["24"]
        L.append(f"| {N} | {t['median']:.3f} | {t['min']:.3f} | {t['max']:.3f} | {row['48']['median']:.3f} |"
                 f" {row['per_pair_24_s'] * 1e6:.2f} | {row['speedup_vs_numpy_24']:.0f} |")
    c = r.get("cross")
    if c:
        e = c["max_abs_diff_vs_reference"]
        L += ["", f"## Query set vs set: {c['Na']} queries x {c['Nb']} shapes", "",
              f"`CMBOF.distances(A, B)` (the {c['Na']} x {c['Nb']}-pair kernel) against the all-pairs kernel on"
              f" the stacked {c['Na'] + c['Nb']} shapes (`distances(concatenate([A, B]))[:Na, Na:]`)."
              f" Checked against numpy `clock_match_reference(A, perms, H_b=B)` on {c['reference_shapes'][0]} x"
              f" {c['reference_shapes'][1]} shapes: max |diff| {e['24']:.2g} (24), {e['mirror']:.2g} (mirror).", "",
              "| symmetries | cross median s | min s | max s | stacked median s | min s | max s | stacked / cross |"
              " us a pair (cross) | max abs(cross - stacked) |",
              "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
        for sym in ("24", "48"):
            x = c[sym]
            L.append(f"| {sym} | {x['cross']['median']:.3f} | {x['cross']['min']:.3f} | {x['cross']['max']:.3f} |"
                     f" {x['stacked']['median']:.3f} | {x['stacked']['min']:.3f} | {x['stacked']['max']:.3f} |"
                     f" {x['speedup']:.2f} | {x['cross_per_pair_s'] * 1e6:.2f} | {x['max_abs_diff_vs_stacked']:.2g} |")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    main()
