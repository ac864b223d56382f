"""Probe (not a benchmark of record): the host stages of a CUDA Euclidean row at 10k, medians of 60.

    python tools/probe_euclidean_host.py                 # this tree
    PYTHONPATH=DIR python tools/probe_euclidean_host.py  # DIR/canonforms -> another checkout

Prints one JSON line of milliseconds: the edge topology with everything the rows read from it,
feature_points, euclidean_pairs and PairCSR.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_euclidean import star_mesh
from canonforms.canon.conformal import conformal_factor, edge_topology, normalise_factor
from canonforms.canon.methods.euclidean import BETA_RANDOM, euclidean_pairs, feature_points
from canonforms.kernels.sparse_pairs import PairCSR

m = star_mesh(10000); V0 = np.asarray(m.vertices); F = np.asarray(m.faces); n = len(V0)
c = V0.mean(0); V = (V0 - c) / np.max(np.linalg.norm(V0 - c, axis=1))
phi = conformal_factor(V, F)
def t(f, reps=60):
    f(); ts = []
    for _ in range(reps):
        t0 = time.perf_counter(); f(); ts.append(time.perf_counter() - t0)
    return np.median(ts) * 1e3
def topo_all():
    tp = edge_topology(F, n); tp.components; tp.vertex_corners; tp.boundary; tp.neighbour_edges
    return tp
topo = topo_all()
idx, _ = feature_points(V, F, pad=True, phi=phi, topology=topo)
P, d, w = euclidean_pairs(V, F, idx, normalise_factor(phi), beta=BETA_RANDOM, normalised=False, topology=topo)
out = {"edge topology (with components, 1-ring, corners by vertex, boundary)": t(topo_all),
       "feature_points": t(lambda: feature_points(V, F, pad=True, phi=phi, topology=topo)),
       "euclidean_pairs": t(lambda: euclidean_pairs(V, F, idx, normalise_factor(phi), beta=BETA_RANDOM, normalised=False, topology=topo)),
       "PairCSR": t(lambda: PairCSR(P, d, w, n))}
print(json.dumps(out))
