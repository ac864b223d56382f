"""Tune ``beta`` of the Euclidean canonical forms on the built-in data set.

    python bench/tune_euclidean.py --method euclidean_random --betas 1,3,10,30 [--no-cmbof]

For every ``beta``: CM-BOF FT/DCG over 3 codebook seeds (mean ± spread), edge
error and pose residual, as bench/tuning.py says.  Writes
``bench/results/tune_<method>.md`` / ``.json``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from tuning import run_grid  # noqa: E402  (bench/tuning.py)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--method", default="euclidean_random")
    ap.add_argument("--betas", default="1,3,10,30")
    ap.add_argument("--variant", default=None)
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--codebooks", type=int, default=3)
    ap.add_argument("--no-cmbof", action="store_true", help="edge error and pose residual only")
    ap.add_argument("--out", default="bench/results")
    args = ap.parse_args()
    run_grid(args.method, "beta", [float(b) for b in args.betas.split(",")], device=args.device,
             variant=args.variant, n_codebooks=args.codebooks, cmbof=not args.no_cmbof, out=args.out,
             command="python " + " ".join(sys.argv))


if __name__ == "__main__":
    main()
