"""Per-model time of the liu and yusuf rows at 1.5k, 5k and 15k vertices.

    python bench/bench_unfold.py --device cpu            # 1.5k, 5k, 15k
    python bench/bench_unfold.py --device cuda --quick   # 1.5k, 5k (the GPU batch; no Warp CPU kernel is compiled)

Correctness first (one kernel ascent step and one projection sweep against
the float64 numpy reference on the chosen device), warm-up outside the
timing, median of repeats.  Writes bench/results/bench_unfold_<device>.md/.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import statistics
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from tqdm import tqdm

from canonforms.canon import canonical_form
from canonforms.canon.meshops import icosphere
from canonforms.canon.quality import edge_length_distortion
from canonforms.canon.unfold import edge_constraints, host_step, host_sweep
from canonforms.kernels.unfold import UnfoldKernel, UnfoldTuning
from canonforms.retrieval.synthetic import generate_model

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import cpu_model  # noqa: E402  (bench/common.py)


def _check(device):
    V, F = icosphere(2)
    X = V + 0.05 * np.random.default_rng(0).standard_normal(V.shape)
    c = edge_constraints(V, F)
    A = sp.csr_matrix((len(V), len(V)))
    K = UnfoldKernel(X, A, None, *c.csr(len(V)), device=device, tuning=UnfoldTuning(host_on_cpu=False))
    K.step(0.05, 1.0)
    K.project(1, 1.5)
    ref = host_sweep(host_step(X, A, None, 1.0, 0.05), c, 1.5)
    err = float(np.abs(K.positions() - ref).max())
    if err > 1e-5:
        raise SystemExit(f"kernel disagrees with the numpy reference on {device}: {err:.2e}")
    return err


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--quick", action="store_true", help="1.5k and 5k vertices only, one repeat")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    sizes = (1500, 5000) if args.quick else (1500, 5000, 15000)
    repeats = 1 if args.quick else args.repeats
    err = _check(args.device)
    meshes = {n: generate_model("humanoid", 0, 0, n_vertices=n) for n in tqdm(sizes, desc="meshes")}
    for meth in ("yusuf", "liu"):  # warm-up: kernel builds, caches
        canonical_form(meshes[sizes[0]], meth, device=args.device)
    rows = []
    for n, m in meshes.items():
        for meth in ("yusuf", "liu"):
            ts = []
            for _ in tqdm(range(repeats if n < 15000 else 1), desc=f"{meth} {m.n_vertices}", leave=False):
                t0 = time.perf_counter()
                f = canonical_form(m, meth, device=args.device)
                ts.append(time.perf_counter() - t0)
            rows.append(dict(method=meth, n=m.n_vertices, seconds=statistics.median(ts), repeats=len(ts),
                             edge_mean=edge_length_distortion(m, f)["mean"]))
            print(rows[-1], flush=True)
    out = Path("bench/results")
    out.mkdir(parents=True, exist_ok=True)
    tag = args.device.replace(":", "")
    head = (f"# bench_unfold ({time.strftime('%Y-%m-%d', time.gmtime())})\n\ndevice {args.device}; CPU {cpu_model()};"
            f" kernel check max |kernel - numpy| = {err:.1e}; command `python bench/bench_unfold.py --device"
            f" {args.device}{' --quick' if args.quick else ''}`\n\n| method | vertices | s / model (median) | repeats |"
            " mean edge distortion |\n|---|---|---|---|---|\n")
    body = "".join(f"| {r['method']} | {r['n']} | {r['seconds']:.2f} | {r['repeats']} | {r['edge_mean']:.3f} |\n"
                   for r in rows)
    (out / f"bench_unfold_{tag}.md").write_text(head + body)
    (out / f"bench_unfold_{tag}.json").write_text(json.dumps(dict(device=args.device, cpu=cpu_model(), rows=rows), indent=1))
    print(head + body)


if __name__ == "__main__":
    main()
