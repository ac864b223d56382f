"""Probe (not a benchmark of record): where a 10k Euclidean row's time goes on one device.

    python tools/probe_euclidean_profile.py [cuda|cpu] [n] [repeats]

Prints the median wall time of each row over ``repeats`` runs (after a warm-up), its stage split
(the ``stats`` of :func:`canonforms.canon.methods.euclidean.euclidean_embedding`), and a cProfile of
the same runs: the 30 largest functions by own time and by cumulative time.
"""
import cProfile
import io
import pstats
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_euclidean import star_mesh
from canonforms.canon.methods.euclidean import BETA_NORMALISED, BETA_RANDOM, euclidean_embedding

dev = sys.argv[1] if len(sys.argv) > 1 else "cuda"
n = int(sys.argv[2]) if len(sys.argv) > 2 else 10000
repeats = int(sys.argv[3]) if len(sys.argv) > 3 else 10
solver = "cg" if dev.startswith("cuda") else "auto"
mesh = star_mesh(n)
for normalised, beta in ((False, BETA_RANDOM), (True, BETA_NORMALISED)):
    name = "normalised" if normalised else "random"
    run = lambda st=None: euclidean_embedding(mesh, beta=beta, normalised=normalised, device=dev,
                                               solver=solver, stats=st)
    run(), run()
    ts, stages = [], []
    for _ in range(repeats):
        st = []
        t0 = time.perf_counter()
        run(st)
        ts.append(time.perf_counter() - t0)
        stages.append(st[0]["seconds"])
    split = {k: np.median([s[k] for s in stages]) * 1e3 for k in stages[0]}
    print(f"n={len(mesh.vertices)} {name}: median {np.median(ts) * 1e3:.1f} ms (min {min(ts) * 1e3:.1f}); "
          + ", ".join(f"{k} {v:.1f}" for k, v in split.items()), flush=True)
    prof = cProfile.Profile()
    prof.enable()
    for _ in range(repeats):
        run()
    prof.disable()
    for key in ("tottime", "cumulative"):
        s = io.StringIO()
        pstats.Stats(prof, stream=s).sort_stats(key).print_stats(30)
        print(f"--- {name}, by {key} ({repeats} runs) ---")
        print("\n".join(line for line in s.getvalue().splitlines() if line.strip())[:9000], flush=True)
