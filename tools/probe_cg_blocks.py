"""Probe (not a benchmark of record): the device CGs' block size on one device, at 10k and 50k.

    python tools/probe_cg_blocks.py [sizes] [device]

1. The conformal factor's CG (kernels.sparse_solve, two launches an iteration): iterations, time
   and microseconds an iteration at the launch shape it picks.
2. The sparse-SMACOF CG of both Euclidean rows for SparseSmacofTuning(cg_block_dim = 0 (the rule),
   128 .. 1024), with and without CUDA graphs: time, steps and final stress.
"""
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
import canonforms.canon.conformal as conf
from bench_euclidean import star_mesh
from canonforms.canon.methods.euclidean import BETA_NORMALISED, BETA_RANDOM, euclidean_pairs, feature_points
from canonforms.canon.sparse_mds import sparse_smacof
from canonforms.kernels._reduce import cg_launch_shape
from canonforms.kernels.device import warp
from canonforms.kernels.sparse_pairs import SparseSmacofTuning

wp = warp()
DEV = sys.argv[2] if len(sys.argv) > 2 else "cuda:0"
GPU = DEV.startswith("cuda")


def med(f, reps=7):
    f()
    ts = []
    for _ in range(reps):
        wp.synchronize_device(DEV)
        t0 = time.perf_counter()
        out = f()
        wp.synchronize_device(DEV)
        ts.append(time.perf_counter() - t0)
    return np.median(ts) * 1e3, out


if __name__ == "__main__":
    sizes = [int(s) for s in sys.argv[1].split(",")] if len(sys.argv) > 1 else [10000, 50000]
    for n in sizes:
        mesh = star_mesh(n)
        V0, F = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        c = V0.mean(0)
        V = (V0 - c) / np.max(np.linalg.norm(V0 - c, axis=1))
        topo = conf.edge_topology(F, len(V))
        got = {}
        real_solve = conf._device_solve

        def grab(cs, rhs, keep, rtol):
            got.update(cs=cs, rhs=rhs)
            return real_solve(cs, rhs, keep, rtol)

        conf._device_solve = grab
        phi = conf.conformal_factor(V, F, topology=topo, device=DEV, solver="cg")
        conf._device_solve = real_solve
        sysm, rhs = got["cs"].system, got["rhs"]
        b = wp.array(rhs, dtype=wp.float64, device=DEV)
        X = wp.zeros(len(rhs), dtype=wp.float64, device=DEV)

        def solve():
            X.zero_()
            return sysm.solve(b, X, rtol=1e-10, maxiter=len(rhs), check_every=50, bnorm=float(np.linalg.norm(rhs)))

        t, (its, res) = med(solve)
        print(f"n={len(V)} conformal CG {cg_launch_shape(len(rhs), GPU)}: {t:.2f} ms, {its} it, "
              f"{t / its * 1e3:.1f} us/it, residual {res:.1e}", flush=True)
        t, _ = med(lambda: conf.conformal_factor(V, F, topology=topo, device=DEV, solver="cg"))
        print(f"n={len(V)} conformal_factor whole: {t:.2f} ms", flush=True)
        for normalised, beta in ((False, BETA_RANDOM), (True, BETA_NORMALISED)):
            idx, _ = feature_points(V, F, pad=not normalised, seed=0, phi=phi, topology=topo)
            P_, d_, w_ = euclidean_pairs(V, F, idx, conf.normalise_factor(phi), beta=beta, normalised=normalised,
                                         topology=topo)
            ref = sparse_smacof(P_, d_, w_, V, solver="factor", device=DEV)
            for B in ((0, 128, 256, 512, 1024) if GPU else (0,)):
                for graph in ((False, True) if GPU else (False,)):
                    tun = SparseSmacofTuning(cg_block_dim=B, cuda_graph=graph)
                    t, r = med(lambda: sparse_smacof(P_, d_, w_, V, solver="cg", device=DEV, tuning=tun,
                                                     connected=True), reps=5)
                    print(f"n={len(V)} smacof {'norm' if normalised else 'rand'} cg_block_dim {B} graph {graph}: "
                          f"{t:.2f} ms, steps {r.n_iter} (factor {ref.n_iter}), stress/factor "
                          f"{r.stress / ref.stress:.6f}, setup {r.timings['setup'] * 1e3:.1f} "
                          f"iterations {r.timings['iterations'] * 1e3:.1f}", flush=True)
