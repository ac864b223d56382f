#!/usr/bin/env python3
"""Retrieval-stage cost of extra codebook seeds (bench/run.py --seeds): 1 vs 3 codebooks a framework.

    OMP_NUM_THREADS=1 python bench/bench_seed_cost.py [--models 34] [--device cpu]

Each framework describes the forms once and fits one codebook a seed, so the
cost of a seed beyond the first is ``(t3 - t1) / 2``; the ratio to ``t1``
scales the default run's per-method retrieval seconds (docs/perf_bench.md).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from benchmark.data import stratified_limit  # noqa: E402


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--models", type=int, default=34)
    p.add_argument("--device", default="cpu")
    a = p.parse_args()
    from canonforms.retrieval import CMBOF, SpatialPyramid3D, load_dataset

    ds = load_dataset("synthetic", progress=False)
    ds = ds.subset(stratified_limit(ds.labels, a.models))
    makers = {"cmbof": lambda k: CMBOF(device=a.device, progress=False, n_codebooks=k),
              "3dsp": lambda k: SpatialPyramid3D(device=a.device, progress=False, resolution=128, n_codebooks=k)}
    for name, make in makers.items():
        t = {}
        for k in (1, 3):
            t0 = time.perf_counter()
            make(k).distance_matrix(ds.meshes)
            t[k] = time.perf_counter() - t0
            print(f"{name} {len(ds)} models n_codebooks {k}: {t[k]:.1f} s", flush=True)
        extra = (t[3] - t[1]) / 2
        print(f"{name}: a seed beyond the first {extra:.1f} s = {extra / t[1]:.2f} of the one-seed run", flush=True)


if __name__ == "__main__":
    main()
