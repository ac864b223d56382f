"""3D spatial pyramids on the built-in set over grids and first-octave lattice steps.

    python bench/tune_spatial_pyramid.py original,classic_mds 128:2,128:1,96:1,64:1

For every row (registry key, or ``original``) and ``resolution:base_step``:
``SpatialPyramid3D(resolution, base_step, n_codebooks=3)`` on the forms of the
68 meshes of ``synthetic`` (device cpu), NN / FT / ST / DCG as mean +- sd over
codebook seeds 0-2, the median keypoint count a shape and the wall seconds of
the framework (forms excluded).  Prints one line a configuration.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from canonforms.canon import canonical_form
from canonforms.retrieval import evaluate, load_dataset
from canonforms.retrieval.spatial_pyramid import SpatialPyramid3D


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rows", help="comma-separated registry keys or 'original'")
    ap.add_argument("configs", help="comma-separated RESOLUTION:BASE_STEP")
    args = ap.parse_args()
    configs = [tuple(int(x) for x in c.split(":")) for c in args.configs.split(",")]
    ds = load_dataset("synthetic")
    labels = np.asarray(ds.labels)
    for meth in args.rows.split(","):
        forms = ds.meshes if meth == "original" else [canonical_form(m, meth, device="cpu") for m in ds.meshes]
        for res, step in configs:
            t0 = time.time()
            sp = SpatialPyramid3D(resolution=res, base_step=step, n_codebooks=3, device="cpu", progress=False,
                                  random_state=0)
            sp.distance_matrix(forms)
            scores = [evaluate(D, labels) for D in sp.distance_matrices_]
            kp = np.median([len(f.points) for f in sp.features_])
            cols = " ".join(f"{k} {np.mean([getattr(s, k) for s in scores]):.3f}"
                            f"+-{np.std([getattr(s, k) for s in scores]):.3f}" for k in ("nn", "ft", "st", "dcg"))
            print(meth, res, step, "kp", kp, cols, f"{time.time() - t0:.0f}s", flush=True)


if __name__ == "__main__":
    main()
