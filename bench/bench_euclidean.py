"""Benchmark of the Euclidean canonical forms (rows euclidean_random / euclidean_normalised).

    python bench/bench_euclidean.py --device cpu
    python bench/bench_euclidean.py --device cuda --quick      # the GPU batch (< 90 s, no Warp CPU compile)
    python bench/bench_euclidean.py --device opencl

1. Correctness first: one sparse Guttman step on the device against a dense
   numpy step ``pinv(V) B(X) X`` with the same zero / non-zero weights (a
   162-vertex problem); the run stops if they differ.
2. Per-model time of ``euclidean_random`` (and ``euclidean_normalised``) at
   about 5k, 10k, 15k and 50k vertices: a six-spiked star (an icosphere with
   smooth spikes along the axes, simplified to the size), per stage
   (topology, conformal factor with curvature, features, SMACOF setup, iterations), for the
   solvers ``factor`` (host sparse LU), ``cg`` (device conjugate gradient,
   Warp devices) and on CUDA ``cg_graph`` (the same CG replayed as a CUDA
   graph, ``SparseSmacofTuning(cuda_graph=True)``).  Warm-up outside timing, median of ``--repeats``.
3. Peers on the same pair list and the same start: (a) the same algorithm
   with every operation in scipy.sparse on the host (B(X) built as a sparse
   matrix each step, the same LU), all sizes; (b) a dense-weight numpy SMACOF
   restricted to the same weights (scikit-learn's ``smacof`` takes no
   weights; this is its update ``X <- V+ B(X) X`` with dense ``W``, ``V``
   factored once by dense Cholesky), only where the dense matrices fit
   (n <= ``--dense-max``), a few steps timed and reported a step.

Writes ``bench/results/bench_euclidean_<device>.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg as la
import scipy.sparse as sp
from tqdm import tqdm

from canonforms.canon import Mesh, simplify
from canonforms.canon.mesh import unique_edges
from canonforms.canon.meshops import icosphere
from canonforms.canon.methods.euclidean import BETA_NORMALISED, BETA_RANDOM, euclidean_embedding
from canonforms.canon.sparse_mds import LaplacianSolver, sparse_guttman_step, weight_laplacian
from canonforms.kernels import resolve_device
from canonforms.kernels.sparse_smacof import PairCSR, SparseSmacofTuning

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model  # noqa: E402  (bench/common.py)

TIPS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])


def star_mesh(n: int) -> Mesh:
    """A six-spiked star simplified to about ``n`` vertices."""
    s = 5 if n <= 10242 else (6 if n <= 40962 else 7)
    V, F = icosphere(s)
    d = V / np.linalg.norm(V, axis=1, keepdims=True)
    r = 1.0 + 1.5 * np.max(np.clip(d @ TIPS.T, 0, 1) ** 8, axis=1)
    m = Mesh(d * r[:, None], F, f"star{n}")
    return m if abs(m.n_vertices - n) < 0.02 * n else simplify(m, n)


def correctness(device) -> float:
    rng = np.random.default_rng(0)
    V, F = icosphere(2)
    n = len(V)
    E = unique_edges(F)
    es = {tuple(e) for e in E.tolist()}
    c = rng.choice(n, 12, replace=False)
    a, b = np.triu_indices(12, 1)
    fp = np.array([p for p in np.sort(np.c_[c[a], c[b]], axis=1).tolist() if tuple(p) not in es])
    P = np.r_[E, fp]
    delta = np.r_[np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1), np.full(len(fp), 3.0)]
    w = rng.uniform(0.1, 2.0, len(P))
    w[::7] = 0.0
    X = V + 0.05 * rng.normal(size=V.shape)
    W = np.zeros((n, n))
    D = np.zeros((n, n))
    W[P[:, 0], P[:, 1]] = W[P[:, 1], P[:, 0]] = w
    D[P[:, 0], P[:, 1]] = D[P[:, 1], P[:, 0]] = delta
    dist = np.linalg.norm(X[:, None] - X[None], axis=2)
    Bm = -np.divide(W * D, dist, out=np.zeros_like(dist), where=dist > 0)
    np.fill_diagonal(Bm, 0.0)
    np.fill_diagonal(Bm, -Bm.sum(axis=1))
    ref = np.linalg.pinv(np.diag(W.sum(1)) - W) @ Bm @ X
    got, _ = sparse_guttman_step(P, delta, w, X, device=device)
    return float(np.abs(got - ref).max() / np.abs(ref).max())


def scipy_sparse_peer(csr: PairCSR, X0, max_iter, rtol):
    """The same sparse SMACOF with every operation in scipy.sparse on the host (float64)."""
    t0 = time.perf_counter()
    lin = LaplacianSolver(csr)
    i, j = csr.pairs[:, 0], csr.pairs[:, 1]
    dl, w = csr.pair_delta, csr.pair_weight
    n = csr.n
    t1 = time.perf_counter()
    X = X0.copy()
    hist = []
    for it in range(max_iter + 1):
        e = X[i] - X[j]
        d = np.sqrt(np.einsum("ij,ij->i", e, e))
        hist.append(float(np.dot(w, (dl - d) ** 2)))
        if it == max_iter or (it and hist[-2] / hist[-1] - 1 < rtol):
            break
        c = np.divide(w * dl, d, out=np.zeros_like(d), where=d > 0)
        B = sp.coo_matrix((np.r_[-c, -c], (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
        B = B - sp.diags(np.asarray(B.sum(axis=1)).ravel())
        X = lin.solve(B @ X)
    t2 = time.perf_counter()
    return {"setup": t1 - t0, "iterations": t2 - t1, "n_iter": len(hist) - 1, "stress": hist[-1]}


def dense_peer(csr: PairCSR, X0, steps):
    """Dense-weight numpy SMACOF restricted to the same weights: setup + ``steps`` Guttman steps."""
    n = csr.n
    t0 = time.perf_counter()
    W = weight_laplacian(csr).toarray()
    Wd = -W
    np.fill_diagonal(Wd, 0.0)
    Dl = np.zeros((n, n))
    P = csr.pairs
    Dl[P[:, 0], P[:, 1]] = Dl[P[:, 1], P[:, 0]] = csr.pair_delta
    # V pinned at vertex 0 (one connected pair graph), dense Cholesky once
    cho = la.cho_factor(W[1:, 1:])
    t1 = time.perf_counter()
    X = X0.copy()
    for _ in range(steps):
        G = X @ X.T
        sq = np.diag(G)
        dist = np.sqrt(np.maximum(sq[:, None] + sq[None, :] - 2 * G, 0.0))
        Bm = -np.divide(Wd * Dl, dist, out=np.zeros_like(dist), where=dist > 0)
        np.fill_diagonal(Bm, -Bm.sum(axis=1))
        Y = np.zeros_like(X)
        Y[1:] = la.cho_solve(cho, (Bm @ X)[1:])
        X = Y - Y.mean(axis=0)
    t2 = time.perf_counter()
    return {"setup": t1 - t0, "per_step": (t2 - t1) / steps, "steps": steps}


def conformal_peer(mesh: Mesh, device, repeats: int) -> dict:
    """The conformal factor on ``device``: this library's solve against Warp's own CG on the same system.

    Ours: :func:`conformal_factor` with ``solver="cg"`` (system assembled on the
    device, fused CG kernels, CUDA graphs).  Peer: the host assembly
    (``angle_defect``, ``vertex_areas``, ``cotan_laplacian``) and
    ``warp.optim.linear.cg`` with the diagonal preconditioner on a BSR copy, to
    the same relative residual ``1e-10``.  Median seconds of ``repeats`` runs after a warm-up.
    """
    import warp as wp
    import warp.optim.linear as wpl
    import warp.sparse as wps

    from canonforms.canon.conformal import angle_defect, conformal_factor, edge_topology
    from canonforms.canon.operators import cotan_laplacian, vertex_areas

    V, F = mesh.vertices, mesh.faces
    n = len(V)

    def ours():
        return conformal_factor(V, F, topology=edge_topology(F, n), solver="cg", device=device.name)

    def peer():
        K, A = angle_defect(V, F), vertex_areas(V, F)
        rhs = (K - K.sum() * A / A.sum())[1:]
        coo = cotan_laplacian(V, F).tocsr()[1:][:, 1:].tocoo()
        with wp.ScopedDevice(device.warp_name):
            Ad = wps.bsr_from_triplets(n - 1, n - 1, wp.array(coo.row.astype(np.int32), dtype=wp.int32),
                                       wp.array(coo.col.astype(np.int32), dtype=wp.int32),
                                       wp.array(coo.data, dtype=wp.float64), prune_numerical_zeros=False)
            x = wp.zeros(n - 1, dtype=wp.float64)
            it, _, _ = wpl.cg(Ad, wp.array(rhs, dtype=wp.float64), x, tol=1e-10, maxiter=n,
                              M=wpl.preconditioner(Ad, "diag"), check_every=25)
            phi = np.r_[0.0, x.numpy()]
        return phi - np.dot(A, phi) / A.sum()

    out = {}
    for name, fn in (("ours", ours), ("warp.optim.linear.cg", peer)):
        fn()  # warm-up: kernel builds, allocator
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            phi = fn()
            ts.append(time.perf_counter() - t0)
        out[name] = {"seconds": float(np.median(ts)), "phi": phi}
    a, b = out["ours"]["phi"], out["warp.optim.linear.cg"]["phi"]
    return {"n": n, "ours_s": out["ours"]["seconds"], "warp_cg_s": out["warp.optim.linear.cg"]["seconds"],
            "max_diff_rel_range": float(np.abs(a - b).max() / np.ptp(b))}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--sizes", default="5000,10000,15000,50000")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="one timed repeat, peers at 5k only")
    ap.add_argument("--solvers", default=None, help="comma list of factor,cg (default: both on Warp, factor else)")
    ap.add_argument("--dense-max", type=int, default=6000)
    ap.add_argument("--dense-steps", type=int, default=3)
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args()
    dev = resolve_device(args.device)
    repeats = 1 if args.quick else args.repeats
    gpu = dev.is_warp and not dev.is_cpu
    default = ["factor", "cg", "cg_graph"] if gpu else (["factor", "cg"] if dev.is_warp else ["factor"])
    solvers = args.solvers.split(",") if args.solvers else default
    sizes = [int(s) for s in args.sizes.split(",")]
    t_start = time.perf_counter()
    info = {"device": dev.name, "cpu": cpu_model(), "python": sys.version.split()[0],
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "command": " ".join(sys.argv),
            "load_average": os.getloadavg()}
    if dev.is_warp and not dev.is_cpu:
        import warp as wp

        info["gpu"] = wp.get_device(dev.name).name
    err = correctness(dev)
    info["correctness_rel_err"] = err
    print(f"device {dev.name}; CPU {info['cpu']}; correctness (sparse vs dense numpy step) rel err {err:.2e}")
    if not err < 1e-4:
        raise SystemExit("correctness check failed: the sparse step differs from the dense numpy step")
    rows = []
    warm = set()
    for n in tqdm(sizes, desc="sizes"):
        mesh = star_mesh(n)
        for method, normalised, beta in (("euclidean_random", False, BETA_RANDOM),
                                         ("euclidean_normalised", True, BETA_NORMALISED)):
            for solver in solvers:
                if solver.startswith("cg") and not dev.is_warp:
                    continue
                kw = {"solver": "cg" if solver.startswith("cg") else solver,
                      "tuning": SparseSmacofTuning(cuda_graph=solver == "cg_graph")}
                if not args.quick or (method, solver) not in warm:
                    # warm-up (kernel builds, allocator); --quick: once per method and solver
                    euclidean_embedding(mesh, beta=beta, normalised=normalised, device=dev, **kw)
                    warm.add((method, solver))
                runs = []
                for _ in range(repeats):
                    st = []
                    t0, c0 = time.perf_counter(), time.process_time()
                    euclidean_embedding(mesh, beta=beta, normalised=normalised, device=dev, stats=st, **kw)
                    runs.append((time.perf_counter() - t0, time.process_time() - c0, st[0]))
                runs.sort(key=lambda r: r[0])
                total, cpu_s, st = runs[len(runs) // 2]
                row = {"n": mesh.n_vertices, "method": method, "solver": solver, "seconds": total, "cpu_seconds": cpu_s,
                       "n_iter": st["n_iter"], "features": st["features"], "pairs": st["pairs"],
                       "stages": st["seconds"], "stress": st["stress"]}
                rows.append(row)
                print(json.dumps(row), flush=True)
        if method == "euclidean_normalised" and (not args.quick or n <= 5000):
            # peers on the last (normalised) problem: the same pairs, the same start
            from canonforms.canon.methods.euclidean import euclidean_pairs, feature_points
            from canonforms.canon.conformal import normalise_factor

            V = mesh.vertices - mesh.vertices.mean(axis=0)
            V = V / np.max(np.linalg.norm(V, axis=1))
            idx, phi = feature_points(V, mesh.faces, pad=False)
            P, dl, w = euclidean_pairs(V, mesh.faces, idx, normalise_factor(phi), beta=BETA_NORMALISED, normalised=True)
            csr = PairCSR(P, dl, w, len(V))
            peer = scipy_sparse_peer(csr, V, 100, 1e-3)
            rows.append({"n": mesh.n_vertices, "method": "euclidean_normalised", "solver": "scipy.sparse peer",
                         "seconds": peer["setup"] + peer["iterations"], "n_iter": peer["n_iter"],
                         "stages": {"smacof_setup": peer["setup"], "iterations": peer["iterations"]},
                         "stress": peer["stress"]})
            print(json.dumps(rows[-1]), flush=True)
            if mesh.n_vertices <= args.dense_max:
                dp = dense_peer(csr, V, args.dense_steps)
                rows.append({"n": mesh.n_vertices, "method": "euclidean_normalised", "solver": "dense numpy peer",
                             "seconds": None, "n_iter": None,
                             "stages": {"smacof_setup": dp["setup"], "per_step": dp["per_step"]}})
                print(json.dumps(rows[-1]), flush=True)
    cf_rows = []
    if gpu:
        for n in sizes:
            r = conformal_peer(star_mesh(n), dev, max(3, repeats))
            cf_rows.append(r)
            print(json.dumps(r), flush=True)
    info["total_seconds"] = time.perf_counter() - t_start
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"bench_euclidean_{dev.name.replace(':', '')}"
    (out / f"{stem}.json").write_text(json.dumps({"info": info, "rows": rows, "conformal": cf_rows}, indent=1))
    lines = [f"# Euclidean canonical forms, {dev.name}", "",
             f"{info['date']}; CPU {info['cpu']}" + (f"; GPU {info['gpu']}" if "gpu" in info else "")
             + f"; load average at start {info['load_average'][0]:.1f}", "",
             f"`{info['command']}`; correctness rel err {err:.1e}; median of {repeats}", "",
             "Times are wall-clock seconds; `cpu s` is the process CPU time of the same run (on a shared,"
             " loaded host it is closer to what an idle machine's wall clock would show).", "",
             "| n | method | solver | total s | cpu s | steps | s/step | topology | conformal | features | setup | iterations |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        s = r["stages"]
        f = lambda k: f"{s[k]:.3f}" if k in s else "-"  # noqa: E731
        per = (s["iterations"] / r["n_iter"]) if r.get("n_iter") else s.get("per_step")
        lines.append(f"| {r['n']} | {r['method']} | {r['solver']} | "
                     f"{'-' if r['seconds'] is None else format(r['seconds'], '.3f')} | "
                     f"{format(r['cpu_seconds'], '.3f') if r.get('cpu_seconds') is not None else '-'} | {r['n_iter'] or '-'} | "
                     f"{'-' if per is None else format(per, '.4f')} | {f('topology')} | {f('conformal_factor')} | "
                     f"{f('features')} | {f('smacof_setup')} | {f('iterations')} |")
    if cf_rows:
        lines += ["", "Conformal factor alone (median seconds; peer: host assembly + `warp.optim.linear.cg`):", "",
                  "| n | ours s | warp cg s | ratio | max diff / range |", "|---|---|---|---|---|"]
        lines += [f"| {r['n']} | {r['ours_s']:.4f} | {r['warp_cg_s']:.4f} | {r['warp_cg_s'] / r['ours_s']:.1f}x | "
                  f"{r['max_diff_rel_range']:.1e} |" for r in cf_rows]
    (out / f"{stem}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"total {info['total_seconds']:.1f} s")


if __name__ == "__main__":
    main()
