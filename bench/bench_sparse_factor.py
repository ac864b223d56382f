"""Sparse symmetric factorisations: SuperLU's symmetric mode against its default partial pivoting.

    python bench/bench_sparse_factor.py                  # humanoid 5k, 15k; icosphere 10k, 40k
    python bench/bench_sparse_factor.py --repeat 5

The matrices are the ones the library factors: the graph Laplacian of a
humanoid's edges plus Liu's LLE penalty, shifted by ``-mu I`` (the global
step of :func:`canonforms.canon.unfold_global.distance_local_global`); the
clamped cotangent Laplacian shifted the same way (Yusuf's ARAP global step);
and the cotangent Laplacian plus a small mass term on icospheres (the
conformal factor and heat-method systems).  For each matrix and each of
SuperLU's default (``splu(A, permc_spec=...)``) and
:func:`canonforms.canon.operators.symmetric_factor` with the two orderings:
factor time (median of ``--repeat``), the time of one solve with three
right-hand sides, the fill ``nnz(L)``, and the relative residual, which is
checked (``<= 1e-9``) before anything is reported.  Host-only (scipy);
writes ``bench/results/bench_sparse_factor_cpu.md`` and ``.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from tqdm import tqdm

from canonforms.canon.operators import cotan_laplacian, mass_matrix, symmetric_factor
from canonforms.canon.unfold import edge_constraints, lle_penalty, lle_weights, normalise_rms
from canonforms.retrieval.synthetic import generate_model

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, cpu_model, icosphere, timed, versions  # bench/common.py

def _matrices():
    out = {}
    for nv in (5000, 15000):
        m = generate_model("humanoid", 0, 0, n_vertices=nv)
        X, _ = normalise_rms(np.asarray(m.vertices, np.float64))
        F = np.asarray(m.faces)
        n = len(X)
        i, j = edge_constraints(X, F).pairs.T
        W = sp.coo_matrix((np.ones(2 * len(i)), (np.r_[i, j], np.r_[j, i])), shape=(n, n)).tocsr()
        S = sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W + lle_penalty(lle_weights(X, F), 1.0)
        out[f"humanoid {n}: edges + LLE - mu I"] = (S - 1e-4 * sp.identity(n)).tocsc()
        L = cotan_laplacian(X, F).tocsr()
        off = L - sp.diags(L.diagonal())
        off.data = np.minimum(off.data, 0.0)  # clamped negative cotangent weights, as the ARAP step does
        L = sp.diags(-np.asarray(off.sum(axis=1)).ravel()) + off
        out[f"humanoid {n}: clamped cotan - mu I"] = (L - 1e-4 * sp.identity(n)).tocsc()
    for level in (5, 6):
        V, F = icosphere(level)
        out[f"icosphere {len(V)}: cotan + 1e-3 M"] = (cotan_laplacian(V, F) + 1e-3 * mass_matrix(V, F)).tocsc()
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    variants = {
        "splu default, MMD_AT_PLUS_A": lambda A: spla.splu(A, permc_spec="MMD_AT_PLUS_A"),
        "symmetric_factor, MMD_AT_PLUS_A": lambda A: symmetric_factor(A, ordering="MMD_AT_PLUS_A",
                                                                        pivot_threshold=0.1),
        "symmetric_factor, COLAMD": lambda A: symmetric_factor(A, ordering="COLAMD", pivot_threshold=0.1),
    }
    rows = []
    for name, A in tqdm(_matrices().items(), desc="matrices"):
        b = np.random.default_rng(0).standard_normal((A.shape[0], 3))
        for vname, fac in variants.items():
            lu = fac(A)
            x = lu.solve(b)
            res = float(np.abs(A @ x - b).max() / np.abs(b).max())
            if res > 1e-9:
                raise SystemExit(f"{vname} on {name}: relative residual {res:.2e}")
            tf = timed(lambda fac=fac, A=A: fac(A), args.repeat)
            ts = timed(lambda lu=lu, b=b: lu.solve(b), max(args.repeat, 5))
            rows.append({"matrix": name, "variant": vname, "factor_s": tf.median, "solve_s": ts.median,
                         "factor_min_s": tf.min, "factor_max_s": tf.max, "nnz_L": int(lu.L.nnz), "residual": res})
    lines = [f"# Sparse symmetric factorisations (host), CPU {cpu_model()}", "",
             "| matrix | variant | factor s (median, min-max) | solve s (3 rhs) | nnz(L) | residual |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {r['matrix']} | {r['variant']} | {r['factor_s']:.4f} ({r['factor_min_s']:.4f}-{r['factor_max_s']:.4f})"
              f" | {r['solve_s']:.4f} | {r['nnz_L']:,} | {r['residual']:.1e} |" for r in rows]
    text = "\n".join(lines) + "\n"
    print(text)
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "bench_sparse_factor_cpu.md").write_text(text)
    (RESULTS / "bench_sparse_factor_cpu.json").write_text(json.dumps({"cpu": cpu_model(), "versions": versions(),
                                                                          "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
