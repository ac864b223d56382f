#!/usr/bin/env python3
"""A short GPU check of the end-to-end figures (for a lent machine with little time left).

    python3 bench/gpu_quick.py --device cuda --out $OUT

Times, after one warm-up each: all-pairs geodesics of a 10k-vertex icosphere
through the public API (schedule "auto", float64 and float32 results on the
host), classic MDS of a 15k-vertex bent tube end to end (geodesics +
classical scaling), and CM-BOF descriptors of the built-in data set's first
models (pipelined throughput and per-model latency, 24 symmetries).  Prints
one JSON object and writes it to ``--out/gpu_quick_<device>.json``.  The
micro-benchmarks (bench_geodesics.py, bench_smacof.py, bench_cmbof.py) are
the full measurements; this is their quick subset.  ``--device-paths``
switches on, for the run, the CUDA paths that once waited for a GPU check
(device classical scaling, device pose scores; both on by default since an
H100 run on 2026-12-13, so the flag now only names the result file).
"""
import argparse
import datetime
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_cmbof import timed  # noqa: E402  (median / min / max of repeats)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--out", default="bench/results")
    ap.add_argument("--models", type=int, default=24)
    ap.add_argument("--parts", default="geodesics,classic,cmbof")
    ap.add_argument("--device-paths", action="store_true",
                    help="switch on the CUDA paths that wait for a GPU check (canon.mds.SUBSPACE_ON_CUDA,"
                         " retrieval.pose.DEVICE_SCORER_ON_CUDA) for this run; results get the suffix _device")
    args = ap.parse_args()
    if args.device_paths:
        import canonforms.canon.mds as mds
        import canonforms.retrieval.pose as pose

        mds.SUBSPACE_ON_CUDA = True
        pose.DEVICE_SCORER_ON_CUDA = True
    import warp as wp

    from canonforms.canon import canonical_form, geodesic_distances
    from canonforms.canon.meshops import icosphere

    dev = args.device
    parts = args.parts.split(",")
    wp.init()
    r = {"date": datetime.datetime.now().isoformat(timespec="seconds"), "device": dev,
         "device_paths": bool(args.device_paths),
         "device_name": wp.get_device(dev).name if dev.startswith("cuda") else "cpu", "warp": wp.__version__}
    if "geodesics" in parts:
        V, F = icosphere(5)  # 10,242 vertices
        geodesic_distances(*icosphere(2), device=dev)
        for dt in (np.float64, np.float32):
            _, t = timed(lambda: geodesic_distances(V, F, device=dev, dtype=dt), 3)
            r[f"geodesics_all_pairs_n{len(V)}_{np.dtype(dt).name}_s"] = t
            print(json.dumps({f"geodesics {np.dtype(dt).name}": t}), flush=True)
    if "classic" in parts:
        from bench_smacof import tube_mesh

        canonical_form(tube_mesh(30, 10), "classic_mds", device=dev)
        m15 = tube_mesh(375, 40)
        _, t = timed(lambda: canonical_form(m15, "classic_mds", device=dev), 2)
        r[f"classic_mds_end_to_end_n{m15.n_vertices}_s"] = t
        print(json.dumps({"classic_mds": t}), flush=True)
    if "cmbof" in parts:
        from canonforms.retrieval import CMBOF, load_dataset

        ds = load_dataset("synthetic", progress=False)
        meshes = list(ds.meshes)[: args.models]
        warm = CMBOF(resolution=128, n_words=8, device=dev, progress=False)
        warm.fit(meshes[:2])
        cm = CMBOF(device=dev, progress=False).fit(meshes)
        cm.transform(meshes)
        r["cmbof_throughput_24_s"] = cm.timings_["descriptor_throughput"]
        lat = CMBOF(device=dev, progress=False, pipeline=False)
        lat.codebook_ = cm.codebook_
        lat.transform(meshes[:8])
        r["cmbof_latency_24_s"] = {k: float(np.median(lat.timings_[k]))
                                   for k in ("pose", "render", "sift", "histogram", "descriptor")}
        print(json.dumps({"cmbof": [r["cmbof_throughput_24_s"], r["cmbof_latency_24_s"]]}), flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    suffix = "_device" if args.device_paths else ""
    (out / f"gpu_quick_{dev.replace(':', '')}{suffix}.json").write_text(json.dumps(r, indent=2))
    print(json.dumps(r))


if __name__ == "__main__":
    main()
