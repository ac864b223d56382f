"""Benchmark of the 3D spatial pyramid framework: 3D SURF descriptor time a model, all-pairs matching.

    python bench/bench_spatial_pyramid.py --device cpu
    python bench/bench_spatial_pyramid.py --device cuda --quick      # < 2 min, no Warp CPU kernel

1. Correctness first: the device pipeline's features of a small mesh against
   the numpy twins (same keypoints, descriptors to 1e-4), and the device
   matching against the host's exact sparse product on 100 pyramids.
2. Descriptor time of one ~30k-triangle mesh on the 256^3 grid (stages:
   voxelise, integral volume, detect, describe), warm-up outside the timing,
   median and spread of the repeats; the numpy twins on the same mesh as the
   peer (``--peer``; skipped with ``--quick``).
3. All-pairs matching of 1,200 pyramids (200 words, levels 0-2, 300
   keypoints a shape drawn at random): the device kernel, and the host sparse
   product as the peer.

Writes bench/results/bench_spatial_pyramid_<device>.md and .json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402  (bench/common.py)
from common import cpu_model  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def bumpy_mesh(n_u=150, n_v=100, seed=0):
    """A closed bumpy sphere of ``2 n_u (n_v - 1)`` triangles (uv grid with poles)."""
    from canonforms.canon import Mesh

    rng = np.random.default_rng(seed)
    u = np.linspace(0, 2 * np.pi, n_u, endpoint=False)
    v = np.linspace(0, np.pi, n_v + 1)[1:-1]
    U, W = np.meshgrid(u, v, indexing="ij")
    P = np.stack([np.sin(W) * np.cos(U), np.sin(W) * np.sin(U), np.cos(W)], -1).reshape(-1, 3)
    P = np.concatenate([P, [[0, 0, 1], [0, 0, -1]]])
    C = rng.normal(size=(8, 3))
    C /= np.linalg.norm(C, axis=1, keepdims=True)
    r = 1 + (rng.uniform(0.2, 0.5, 8) * np.exp(-((P[:, None] - C[None]) ** 2).sum(-1) / 0.08)).sum(1)
    V = P * r[:, None] * [1.0, 0.7, 0.5]
    nv = n_v - 1
    idx = np.arange(n_u * nv).reshape(n_u, nv)
    a, b = idx, np.roll(idx, -1, axis=0)
    F = [np.stack([a[:, :-1], b[:, :-1], b[:, 1:]], -1).reshape(-1, 3),
         np.stack([a[:, :-1], b[:, 1:], a[:, 1:]], -1).reshape(-1, 3)]
    north, south = n_u * nv, n_u * nv + 1
    F.append(np.stack([np.full(n_u, north), b[:, 0], a[:, 0]], 1))
    F.append(np.stack([np.full(n_u, south), a[:, -1], b[:, -1]], 1))
    return Mesh(V, np.concatenate(F).astype(np.int64), name="bumpy30k")


def timed(fn, repeats):
    """(last result, wall times) of ``repeats`` runs (:func:`common.timed`)."""
    t = common.timed(fn, repeats)
    return t.out, t.times


def fake_pyramids(sp, n, rng, keypoints=300):
    from canonforms.retrieval.surf3d import Surf3DFeatures

    vocab = rng.normal(size=(sp.n_words, 162)).astype(np.float32)
    feats = []
    for _ in range(n):
        k = int(rng.integers(keypoints // 2, 3 * keypoints // 2))
        feats.append(Surf3DFeatures(points=rng.uniform(-0.9, 0.9, (k, 3)) * [1, 0.6, 0.4], sigma=np.ones(k),
                                    response=np.ones(k), descriptors=rng.normal(size=(k, 162)).astype(np.float32),
                                    timings={}))
    csr, w, _ = sp._pyramids(feats, vocab)
    return [(csr, w)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu", help="cpu | cuda[:i] | opencl[:i]")
    p.add_argument("--quick", action="store_true", help="fewer repeats, no numpy peer for the descriptor")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--shapes", type=int, default=1200, help="pyramids in the all-pairs matching")
    p.add_argument("--resolution", type=int, default=256)
    p.add_argument("--out", default=str(ROOT / "bench" / "results"))
    args = p.parse_args(argv)

    from tqdm.auto import tqdm

    from canonforms.kernels import resolve_device
    from canonforms.kernels.histmatch import intersection_matrix_host
    from canonforms.retrieval import SpatialPyramid3D
    from canonforms.retrieval.pose import normalise, pca_rotation
    from canonforms.retrieval.surf3d import Surf3DParams, surf3d_features

    dev = resolve_device(args.device)
    repeats = args.repeats or (3 if args.quick else 5)
    print(f"device {dev.name}; CPU {cpu_model()} ({os.cpu_count()} cores)", flush=True)
    res = {"date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), "device": dev.name,
           "cpu": cpu_model(), "cores": os.cpu_count(), "command": " ".join([Path(sys.argv[0]).name] + sys.argv[1:])}
    try:
        import warp

        res["warp"] = warp.__version__
        if not dev.is_cpu and dev.is_warp:
            res["gpu"] = warp.get_device(dev.name).name
    except Exception:  # the record is informative only
        pass

    # 1. correctness: device pipeline vs the numpy twins on a small mesh, small grid
    small = bumpy_mesh(40, 30, seed=1)
    m, _, _ = normalise(small)
    V = m.V @ pca_rotation(m.V, m.F).T
    ps = Surf3DParams(resolution=64, base_step=1, octaves=2)
    ref = surf3d_features(V, m.F, params=ps, device=dev, host=True)
    got = surf3d_features(V, m.F, params=ps, device=dev)
    ok = got.points.shape == ref.points.shape and np.allclose(got.points, ref.points, atol=1e-5) \
        and np.allclose(got.descriptors, ref.descriptors, atol=1e-4)
    print(f"correctness: {got.points.shape[0]} keypoints, device == numpy twins: {ok}", flush=True)
    res["correct_features"] = bool(ok)

    # 2. descriptor time of a ~30k-triangle mesh on the full grid
    mesh = bumpy_mesh()
    m, _, _ = normalise(mesh)
    V = m.V @ pca_rotation(m.V, m.F).T
    params = Surf3DParams(resolution=args.resolution)
    surf3d_features(V, m.F, params=params, device=dev)  # warm-up: kernel compile, first allocations
    stages, cpu_s = [], []
    for _ in tqdm(range(repeats), desc="descriptor", leave=False):
        c0 = time.process_time()
        f = surf3d_features(V, m.F, params=params, device=dev)
        cpu_s.append(time.process_time() - c0)
        stages.append(f.timings)
    tot = [s["total"] for s in stages]
    res["descriptor"] = {
        "triangles": int(mesh.F.shape[0]), "resolution": args.resolution, "keypoints": int(f.points.shape[0]),
        "median_s": float(np.median(tot)), "min_s": float(np.min(tot)), "max_s": float(np.max(tot)),
        "process_cpu_median_s": float(np.median(cpu_s)),
        "stages_median_s": {k: float(np.median([s[k] for s in stages])) for k in stages[0]},
    }
    print(f"descriptor ({mesh.F.shape[0]} triangles, {args.resolution}^3): median {np.median(tot):.3f} s"
          f" [{np.min(tot):.3f}, {np.max(tot):.3f}] (process CPU {np.median(cpu_s):.3f} s),"
          f" {f.points.shape[0]} keypoints;"
          f" stages {res['descriptor']['stages_median_s']}", flush=True)
    # the same with the other orientation setting (default on: local frames, descriptors in them)
    import dataclasses

    po = dataclasses.replace(params, orientation=not params.orientation)
    surf3d_features(V, m.F, params=po, device=dev)  # warm-up
    st_o = [surf3d_features(V, m.F, params=po, device=dev).timings for _ in range(repeats)]
    res["descriptor_orientation_" + ("on" if po.orientation else "off")] = o_res = \
        {k: float(np.median([s[k] for s in st_o])) for k in st_o[0]}
    o_label = f"descriptor, orientation {'on' if po.orientation else 'off'}"
    print(f"{o_label}: median {o_res['total']:.3f} s (describe {o_res['describe']:.3f} s)", flush=True)
    if not args.quick:
        _, tp = timed(lambda: surf3d_features(V, m.F, params=params, device=dev, host=True), 1)
        res["descriptor"]["numpy_twins_s"] = tp[0]
        print(f"numpy twins after the voxeliser (peer): {tp[0]:.3f} s", flush=True)

    # 3. all-pairs matching
    rng = np.random.default_rng(0)
    sp = SpatialPyramid3D(device=dev.name, progress=False)
    small_desc = fake_pyramids(sp, 100, rng)
    D_dev = sp.distances(small_desc)
    (csr, w), = small_desc
    K = intersection_matrix_host(csr, w)
    s = np.sqrt(np.diag(K))
    D_ref = 1 - K / np.outer(s, s)
    np.fill_diagonal(D_ref, 0)
    ok_m = bool(np.allclose(D_dev, D_ref, atol=1e-5))
    print(f"correctness: matching on the device == host sparse product: {ok_m}", flush=True)
    res["correct_matching"] = ok_m
    desc = fake_pyramids(sp, args.shapes, rng)
    sp.distances(desc)  # warm-up
    c0 = time.process_time()
    _, tm = timed(lambda: sp.distances(desc), repeats)
    res["matching"] = {"shapes": args.shapes, "pairs": args.shapes**2, "median_s": float(np.median(tm)),
                       "process_cpu_mean_s": (time.process_time() - c0) / repeats,
                       "min_s": float(np.min(tm)), "max_s": float(np.max(tm))}
    print(f"all-pairs matching of {args.shapes} pyramids: median {np.median(tm):.3f} s", flush=True)
    if not dev.is_cpu:
        t0 = time.perf_counter()
        (csr, w), = desc
        intersection_matrix_host(csr, w)
        th = time.perf_counter() - t0
        res["matching"]["host_sparse_s"] = th
        print(f"host sparse product (peer): {th:.3f} s (x{th / np.median(tm):.1f})", flush=True)

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tag = dev.name.replace(":", "")
    (out / f"bench_spatial_pyramid_{tag}.json").write_text(json.dumps(res, indent=2))
    md = [f"# bench_spatial_pyramid on {dev.name}", "", f"- date: {res['date']}", f"- CPU: {res['cpu']}"
          f" ({res['cores']} cores)", f"- GPU: {res.get('gpu', '-')}", f"- command: `{res['command']}`", "",
          "| what | median s | min | max |", "| --- | --- | --- | --- |",
          f"| descriptor, {res['descriptor']['triangles']} triangles, {args.resolution}^3,"
          f" orientation {'on' if params.orientation else 'off'}"
          f" ({res['descriptor']['keypoints']} keypoints) | {res['descriptor']['median_s']:.3f}"
          f" | {res['descriptor']['min_s']:.3f} | {res['descriptor']['max_s']:.3f} |",
          f"| {o_label} | {o_res['total']:.3f} | - | - |",
          f"| all-pairs matching, {args.shapes} shapes | {res['matching']['median_s']:.3f}"
          f" | {res['matching']['min_s']:.3f} | {res['matching']['max_s']:.3f} |", "",
          f"process CPU seconds (the machine may be shared): descriptor"
          f" {res['descriptor']['process_cpu_median_s']:.3f}, matching {res['matching']['process_cpu_mean_s']:.3f}", "",
          f"stages (median s): {res['descriptor']['stages_median_s']}", "",
          f"correct: features {res['correct_features']}, matching {res['correct_matching']}"]
    if "numpy_twins_s" in res["descriptor"]:
        md.append(f"numpy twins after the voxeliser: {res['descriptor']['numpy_twins_s']:.3f} s")
    if "host_sparse_s" in res["matching"]:
        md.append(f"host sparse matching: {res['matching']['host_sparse_s']:.3f} s")
    (out / f"bench_spatial_pyramid_{tag}.md").write_text("\n".join(md) + "\n")
    print(f"wrote {out}/bench_spatial_pyramid_{tag}.md/.json")
    return 0 if (ok and ok_m) else 1


if __name__ == "__main__":
    sys.exit(main())
