"""Probe (not a benchmark of record): what a device CG iteration costs at 10k / 50k on CUDA.

    python tools/probe_cg_launches.py [sizes]

1. The conformal factor's CG (kernels.sparse_solve.DeviceSystem.solve) for block sizes 128-1024
   (the module's _BLOCK, patched here), and a two-launch form of the same iteration (defined here:
   the new direction p = z + beta p_old is formed inside the product launch, each neighbour's
   entry recomputed from z and the previous direction, which sits in the other of two buffers).
2. The launch floor: a graph of 150 empty launches over n threads.
3. The sparse-SMACOF CG (canon.sparse_mds.sparse_smacof, solver="cg") for SparseSmacofTuning
   block_dim 128-1024, with and without CUDA graphs.
"""
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from bench_euclidean import star_mesh  # noqa: E402

import canonforms.canon.conformal as conf  # noqa: E402
import canonforms.kernels.sparse_solve as ss  # noqa: E402
from canonforms.canon.methods.euclidean import (BETA_NORMALISED, BETA_RANDOM, euclidean_pairs,  # noqa: E402
                                                feature_points)
from canonforms.canon.sparse_mds import sparse_smacof  # noqa: E402
from canonforms.kernels.sparse_pairs import SparseSmacofTuning  # noqa: E402

wp = ss.wp
f64 = wp.float64
DEV = sys.argv[2] if len(sys.argv) > 2 else "cuda:0"
GPU = DEV.startswith("cuda")
BLOCKS = (128, 256, 512, 1024) if GPU else (1,)


@wp.kernel
def _apply2(off: wp.array(dtype=wp.int32), col: wp.array(dtype=wp.int32), val: wp.array(dtype=wp.float64),
            diag: wp.array(dtype=wp.float64), Z: wp.array(dtype=wp.float64), Pold: wp.array(dtype=wp.float64),
            Pnew: wp.array(dtype=wp.float64), Q: wp.array(dtype=wp.float64), pq: wp.array(dtype=wp.float64),
            rz: wp.array(dtype=wp.vec2d), latest: int):
    blk, lane = wp.tid()
    n = Z.shape[0]
    nb = pq.shape[0]
    B = wp.block_dim()
    den = ss._sum_rz(rz, 1 - latest)
    beta = wp.float64(0.0)
    if den > wp.float64(0.0):
        beta = ss._sum_rz(rz, latest) / den
    s = wp.float64(0.0)
    i = blk * B + lane
    while i < n:
        p = Z[i] + beta * Pold[i]
        q = diag[i] * p
        for k in range(off[i], off[i + 1]):
            j = col[k]
            q += val[k] * (Z[j] + beta * Pold[j])
        Pnew[i] = p
        Q[i] = q
        s += p * q
        i += nb * B
    t = wp.tile_sum(wp.tile(s))
    if lane == 0:
        pq[blk] = wp.tile_extract(t, 0)


@wp.kernel
def _start2(off: wp.array(dtype=wp.int32), col: wp.array(dtype=wp.int32), val: wp.array(dtype=wp.float64),
            diag: wp.array(dtype=wp.float64), b: wp.array(dtype=wp.float64), X: wp.array(dtype=wp.float64),
            R: wp.array(dtype=wp.float64), Z: wp.array(dtype=wp.float64), P1: wp.array(dtype=wp.float64),
            rz: wp.array(dtype=wp.vec2d)):
    # r = b - A x, z = r / diag, the "previous direction" P1 = 0; (r.z, r.r) into both buffers (beta = 1 times 0)
    blk, lane = wp.tid()
    n = X.shape[0]
    nb = rz.shape[0] // 2
    B = wp.block_dim()
    s = wp.vec2d(wp.float64(0.0), wp.float64(0.0))
    i = blk * B + lane
    while i < n:
        r = b[i] - ss._row(off, col, val, diag, X, i)
        z = r / diag[i]
        R[i] = r
        Z[i] = z
        P1[i] = wp.float64(0.0)
        s += wp.vec2d(r * z, r * r)
        i += nb * B
    t = wp.tile_sum(wp.tile(s, preserve_type=True))
    if lane == 0:
        v = wp.tile_extract(t, 0)
        rz[blk] = v
        rz[nb + blk] = v


MB = wp.constant(128)


@wp.func
def _tsum(rz: wp.array2d(dtype=wp.vec2d), buf: int):
    # the block sums of buffer buf, loaded by the whole block and added as a tree (past nb: zeros)
    return wp.tile_extract(wp.tile_sum(wp.tile_load(rz, shape=(1, MB), offset=(buf, 0))), 0)[0]


@wp.kernel
def _apply2t(off: wp.array(dtype=wp.int32), col: wp.array(dtype=wp.int32), val: wp.array(dtype=wp.float64),
             diag: wp.array(dtype=wp.float64), Z: wp.array(dtype=wp.float64), Pold: wp.array(dtype=wp.float64),
             Pnew: wp.array(dtype=wp.float64), Q: wp.array(dtype=wp.float64), pq: wp.array(dtype=wp.float64),
             rz: wp.array2d(dtype=wp.vec2d), latest: int):
    blk, lane = wp.tid()
    n = Z.shape[0]
    nb = pq.shape[0]
    B = wp.block_dim()
    den = _tsum(rz, 1 - latest)
    num = _tsum(rz, latest)
    beta = wp.float64(0.0)
    if den > wp.float64(0.0):
        beta = num / den
    s = wp.float64(0.0)
    i = blk * B + lane
    while i < n:
        p = Z[i] + beta * Pold[i]
        q = diag[i] * p
        for k in range(off[i], off[i + 1]):
            j = col[k]
            q += val[k] * (Z[j] + beta * Pold[j])
        Pnew[i] = p
        Q[i] = q
        s += p * q
        i += nb * B
    t = wp.tile_sum(wp.tile(s))
    if lane == 0:
        pq[blk] = wp.tile_extract(t, 0)


@wp.kernel
def _update2t(pq: wp.array(dtype=wp.float64), rz: wp.array2d(dtype=wp.vec2d), old: int,
              diag: wp.array(dtype=wp.float64), P: wp.array(dtype=wp.float64), Q: wp.array(dtype=wp.float64),
              X: wp.array(dtype=wp.float64), R: wp.array(dtype=wp.float64), Z: wp.array(dtype=wp.float64)):
    blk, lane = wp.tid()
    n = P.shape[0]
    nb = pq.shape[0]
    B = wp.block_dim()
    den = wp.tile_extract(wp.tile_sum(wp.tile_load(pq, shape=MB)), 0)
    num = _tsum(rz, old)
    alpha = wp.float64(0.0)
    if den > wp.float64(0.0):
        alpha = num / den
    s = wp.vec2d(wp.float64(0.0), wp.float64(0.0))
    i = blk * B + lane
    while i < n:
        X[i] = X[i] + alpha * P[i]
        r = R[i] - alpha * Q[i]
        z = r / diag[i]
        R[i] = r
        Z[i] = z
        s += wp.vec2d(r * z, r * r)
        i += nb * B
    t = wp.tile_sum(wp.tile(s, preserve_type=True))
    if lane == 0:
        rz[1 - old, blk] = wp.tile_extract(t, 0)


@wp.kernel
def _start2t(off: wp.array(dtype=wp.int32), col: wp.array(dtype=wp.int32), val: wp.array(dtype=wp.float64),
             diag: wp.array(dtype=wp.float64), b: wp.array(dtype=wp.float64), X: wp.array(dtype=wp.float64),
             R: wp.array(dtype=wp.float64), Z: wp.array(dtype=wp.float64), P1: wp.array(dtype=wp.float64),
             rz: wp.array2d(dtype=wp.vec2d)):
    blk, lane = wp.tid()
    n = X.shape[0]
    nb = rz.shape[1]
    B = wp.block_dim()
    s = wp.vec2d(wp.float64(0.0), wp.float64(0.0))
    i = blk * B + lane
    while i < n:
        r = b[i] - ss._row(off, col, val, diag, X, i)
        z = r / diag[i]
        R[i] = r
        Z[i] = z
        P1[i] = wp.float64(0.0)
        s += wp.vec2d(r * z, r * r)
        i += nb * B
    t = wp.tile_sum(wp.tile(s, preserve_type=True))
    if lane == 0:
        v = wp.tile_extract(t, 0)
        rz[0, blk] = v
        rz[1, blk] = v


@wp.kernel
def _empty(a: wp.array(dtype=wp.float64)):
    i = wp.tid()
    if i < 0:
        a[0] = wp.float64(1.0)


def solve2(system, b, x, *, rtol, maxiter, check_every, bnorm, B, tiles=False):
    d, n = system.device, system.n
    nb = int(min(ss._MAX_BLOCKS, -(-n // B)))
    R, Z, Q = (wp.zeros(n, dtype=f64, device=d) for _ in range(3))
    P = [wp.zeros(n, dtype=f64, device=d) for _ in range(2)]
    pq = wp.zeros(nb, dtype=f64, device=d)
    rz = wp.zeros((2, nb) if tiles else 2 * nb, dtype=wp.vec2d, device=d)
    A = [system.offsets, system.columns, system.values, system.diag]

    def rnorm(buf):
        return float(np.sqrt(abs(np.sum(rz.numpy().reshape(2 * nb, 2)[buf * nb:(buf + 1) * nb, 1]))))

    kw = {"block_dim": B, "device": d, "record_cmd": True}
    ap, up, st = (_apply2t, _update2t, _start2t) if tiles else (_apply2, ss._cg_update, _start2)
    cmds = [[wp.launch_tiled(ap, dim=[nb], inputs=A + [Z, P[1 - par], P[par], Q, pq, rz, par], **kw),
             wp.launch_tiled(up, dim=[nb], inputs=[pq, rz, par, system.diag, P[par], Q, x, R, Z], **kw)]
            for par in (0, 1)]
    start = wp.launch_tiled(st, dim=[nb], inputs=A + [b, x, R, Z, P[1], rz], **kw)
    start.launch()
    tol = rtol * bnorm
    done, res, graphs = 0, rnorm(0), {}
    while res > tol and np.isfinite(res) and done < maxiter:
        key = done % 2
        if not GPU:
            for k in range(done, done + check_every):
                for c in cmds[k % 2]:
                    c.launch()
        elif key not in graphs:
            with wp.ScopedCapture(device=d) as cap:
                for k in range(done, done + check_every):
                    for c in cmds[k % 2]:
                        c.launch()
            graphs[key] = cap.graph
        if GPU:
            wp.capture_launch(graphs[key])
        done += check_every
        res = rnorm(done % 2)
    return done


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
            got.update(cs=cs, rhs=rhs, keep=keep, rtol=rtol)
            return real_solve(cs, rhs, keep, rtol)

        conf._device_solve = grab
        phi = conf.conformal_factor(V, F, topology=topo, device=DEV, solver="cg")
        conf._device_solve = real_solve
        cs, rhs = got["cs"], got["rhs"]
        sysm = cs.system
        bnorm = float(np.linalg.norm(rhs))
        b = wp.array(rhs, dtype=f64, device=DEV)
        ref = None
        for B in BLOCKS:
            ss._BLOCK = B
            X = wp.zeros(len(rhs), dtype=f64, device=DEV)

            def lib():
                X.zero_()
                return sysm.solve(b, X, rtol=1e-10, maxiter=len(rhs), check_every=50, bnorm=bnorm)[0]

            t, its = med(lib)
            x1 = X.numpy()
            ref = x1 if ref is None else ref
            X2 = wp.zeros(len(rhs), dtype=f64, device=DEV)

            def two():
                X2.zero_()
                return solve2(sysm, b, X2, rtol=1e-10, maxiter=len(rhs), check_every=50, bnorm=bnorm, B=B)

            t2, its2 = med(two)
            x2 = X2.numpy()
            X3 = wp.zeros(len(rhs), dtype=f64, device=DEV)

            def two_t():
                X3.zero_()
                return solve2(sysm, b, X3, rtol=1e-10, maxiter=len(rhs), check_every=50, bnorm=bnorm, B=B, tiles=True)

            t3, its3 = med(two_t)
            x3 = X3.numpy()
            span = np.ptp(ref)
            print(f"n={n} conformal CG block {B}: 3-launch {t:.2f} ms ({its} it, {t / its * 1e3:.1f} us/it); "
                  f"2-launch {t2:.2f} ms ({its2} it, {t2 / its2 * 1e3:.1f} us/it); "
                  f"2-launch tile sums {t3:.2f} ms ({its3} it, {t3 / its3 * 1e3:.1f} us/it, |x-x3|/range "
                  f"{np.max(np.abs(x3 - x1)) / np.ptp(ref):.1e}); |x2-x3|/range "
                  f"{np.max(np.abs(x2 - x1)) / span:.1e}, |x3(B)-x3(128)|/range {np.max(np.abs(x1 - ref)) / span:.1e}",
                  flush=True)
        ss._BLOCK = 256 if GPU else ss._BLOCK
        A0 = wp.zeros(1, dtype=f64, device=DEV)
        if GPU:
            with wp.ScopedCapture(device=DEV) as cap:
                for _ in range(150):
                    wp.launch(_empty, dim=n, inputs=[A0], device=DEV)
            t, _ = med(lambda: wp.capture_launch(cap.graph))
            print(f"n={n} floor: graph of 150 empty launches {t:.3f} ms ({t / 150 * 1e3:.2f} us a launch)", flush=True)
        t, _ = med(lambda: conf.conformal_factor(V, F, topology=topo, device=DEV))
        print(f"n={n} conformal_factor whole (block 256): {t:.2f} ms", flush=True)
        for normalised, beta in ((False, BETA_RANDOM), (True, BETA_NORMALISED)):
            idx, _ = feature_points(V, F, pad=not normalised, seed=0, phi=phi, topology=topo)
            P_, d_, w_ = euclidean_pairs(V, F, idx, conf.normalise_factor(phi), beta=beta, normalised=normalised,
                                         topology=topo)
            for B in BLOCKS:
                for graph in ((False, True) if GPU else (False,)):
                    tun = SparseSmacofTuning(block_dim=B, cuda_graph=graph)
                    t, r = med(lambda: sparse_smacof(P_, d_, w_, V, solver="cg", device=DEV, tuning=tun,
                                                     connected=True), reps=5)
                    print(f"n={n} smacof {'norm' if normalised else 'rand'} block {B} graph {graph}: {t:.2f} ms, "
                          f"steps {r.n_iter}, stress {r.stress:.6g}, setup {r.timings['setup'] * 1e3:.1f} "
                          f"iterations {r.timings['iterations'] * 1e3:.1f}", flush=True)
