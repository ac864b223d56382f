"""Tune ``kappa`` of yusuf and ``alpha`` of liu on the built-in data set.

    python bench/tune_unfold.py --method yusuf --param kappa --values 0.1,0.3,0.6,0.9
    python bench/tune_unfold.py --method liu --param alpha --values 0.1,1,10

For every value: CM-BOF FT/DCG over 3 codebook seeds (mean ± spread), edge
error and pose residual, as bench/tuning.py says (``--set k=v`` fixes other
keywords of the row).  Writes ``bench/results/tune_<method>.md`` / ``.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tuning import run_grid  # noqa: E402  (bench/tuning.py)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", choices=("yusuf", "liu"), default="yusuf")
    ap.add_argument("--param", default=None, help="default: kappa for yusuf, alpha for liu")
    ap.add_argument("--values", default=None)
    ap.add_argument("--set", action="append", default=[], help="k=v: another keyword of the row, fixed")
    ap.add_argument("--variant", default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--codebooks", type=int, default=3)
    ap.add_argument("--no-cmbof", action="store_true", help="edge error and pose residual only")
    ap.add_argument("--skip-original", action="store_true",
                    help="no CM-BOF of the originals (the same for every method: bench/results/tune_euclidean_*)")
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args()
    param = args.param or ("kappa" if args.method == "yusuf" else "alpha")
    values = args.values or ("0.1,0.3,0.6,0.9" if param == "kappa" else "0.1,1,10")
    fixed = {k: float(v) for k, v in (s.split("=", 1) for s in args.set)}
    run_grid(args.method, param, [float(v) for v in values.split(",")], device=args.device, variant=args.variant,
             n_codebooks=args.codebooks, cmbof=not args.no_cmbof, out=args.out, fixed=fixed,
             command="python " + " ".join(sys.argv), score_original=not args.skip_original)


if __name__ == "__main__":
    main()
