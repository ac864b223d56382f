"""Probe: SortedPairs.host_isotonic (the CUDA non-metric row's host step) on the first built-in model.

    python tools/probe_host_isotonic.py TAG    # prints the times of 8 fits, saves the fit to /tmp/iso_TAG.npy
"""
import numpy as np, time, sys
from canonforms.retrieval import load_dataset
from canonforms.canon.geodesics import geodesic_distances
from canonforms.kernels.smacof.nonmetric import SortedPairs
ds = load_dataset("synthetic")
m = ds.meshes[0]
D = geodesic_distances(m.vertices, m.faces, device="cpu")
D = np.asarray(D, np.float32)
P = SortedPairs(D)
print("n", P.n, "pairs", P.n_pairs, "groups", P.n_groups, "starts None", P.starts is None)
rng = np.random.default_rng(0)
gs = (P.group_delta * P.counts()[:] * (1 + 0.1 * rng.standard_normal(P.n_groups))).astype(np.float32)
ts = []
for _ in range(8):
    t = time.perf_counter(); f = P.host_isotonic(gs); ts.append(time.perf_counter() - t)
print("host_isotonic ms", np.round(np.array(ts) * 1e3, 1))
np.save("/tmp/iso_%s.npy" % sys.argv[1], f)
