"""Probe: the three non-metric isotonic paths (host, single-thread device, parallel) on one built-in model, 30 updates.

    python tools/probe_nonmetric_paths.py     # Warp CPU; prints Stress-1, time and the difference to the host path
"""
import numpy as np, time
from canonforms.retrieval import load_dataset
from canonforms.canon.geodesics import geodesic_distances
from canonforms.kernels.smacof import NonmetricOperator, SortedPairs
ds = load_dataset("synthetic", progress=False) if 'progress' in load_dataset.__code__.co_varnames else load_dataset("synthetic")
m = ds.meshes[3]
D = np.asarray(geodesic_distances(m.vertices, m.faces, device="cpu"), np.float32)
P = SortedPairs(D)
rng = np.random.default_rng(0)
X0 = rng.normal(size=(len(D), 3))
out = {}
for iso in ("host", "device", "parallel"):
    op = NonmetricOperator(D, device="cpu", max_iter=30, isotonic=iso, pairs=P)
    t = time.perf_counter(); X, hist, k = op.run(X0, rtol=0.0); out[iso] = (X, hist)
    print(iso, "k", k, "stress1 %.6f" % np.sqrt(hist[-1, 0] / hist[-1, 1]), "%.2f s" % (time.perf_counter() - t))
for iso in ("device", "parallel"):
    print(iso, "vs host: max |dX| / max|X| = %.2e" % (np.abs(out[iso][0] - out["host"][0]).max() / np.abs(out["host"][0]).max()))
