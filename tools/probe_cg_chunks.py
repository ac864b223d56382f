"""Probe (not a benchmark of record): sparse-SMACOF CG chunk length and tolerance at 10k/50k on one device."""
import sys, time
from pathlib import Path
import numpy as np
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_euclidean import star_mesh
from canonforms.canon.conformal import edge_topology, conformal_factor, normalise_factor
from canonforms.canon.methods.euclidean import feature_points, euclidean_pairs, BETA_RANDOM, BETA_NORMALISED
from canonforms.canon.sparse_mds import sparse_smacof
from canonforms.kernels.sparse_smacof import SparseSmacofTuning

dev = sys.argv[1] if len(sys.argv) > 1 else "cuda"
for n in (10000, 50000):
    m = star_mesh(n)
    V0 = np.asarray(m.vertices); F = np.asarray(m.faces)
    c = V0.mean(0); V = (V0 - c) / np.max(np.linalg.norm(V0 - c, axis=1))
    topo = edge_topology(F, len(V))
    phi = conformal_factor(V, F, topology=topo, device=dev)
    for normalised, beta in ((False, BETA_RANDOM), (True, BETA_NORMALISED)):
        idx, _ = feature_points(V, F, pad=not normalised, seed=0, phi=phi, topology=topo)
        P, d, w = euclidean_pairs(V, F, idx, normalise_factor(phi), beta=beta, normalised=normalised, topology=topo)
        ref = sparse_smacof(P, d, w, V, solver="factor", device=dev)
        rows = []
        for it, tol, graph in ((10, 0.03, False), (20, 0.03, False), (40, 0.03, False), (20, 0.03, True),
                               (40, 0.03, True), (20, 0.1, False), (10, None, False), (30, None, False)):
            tun = SparseSmacofTuning(cuda_graph=graph)
            sparse_smacof(P, d, w, V, solver="cg", device=dev, cg_iters=it, cg_tol=tol, tuning=tun)
            ts = []
            for _ in range(5):
                t0 = time.perf_counter()
                r = sparse_smacof(P, d, w, V, solver="cg", device=dev, cg_iters=it, cg_tol=tol, tuning=tun)
                ts.append(time.perf_counter() - t0)
            print(f"n={len(V)} {'norm' if normalised else 'rand'} cg_iters={it} tol={tol} graph={graph}: "
                  f"{np.median(ts)*1e3:.1f} ms (min {min(ts)*1e3:.1f}), steps {r.n_iter} (factor {ref.n_iter}), "
                  f"stress/factor {r.stress / ref.stress:.5f}, setup {r.timings['setup']*1e3:.1f} iters {r.timings['iterations']*1e3:.1f}",
                  flush=True)
