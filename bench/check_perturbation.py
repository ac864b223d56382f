"""How far a retrieval row moves when its shapes move by rounding error: the framework's own noise floor.

    python bench/check_perturbation.py                          # CM-BOF and 3DSP on the synthetic originals
    python bench/check_perturbation.py --frameworks cmbof --draws 4 --scale 1e-13
    python bench/check_perturbation.py --frameworks pose --draws 3   # CM-BOF's pose normalisation alone

Runs each retrieval framework (class defaults, ``--seeds`` codebook seeds,
``random_state=0``) on the built-in ``synthetic`` data set as loaded, and
again on ``--draws`` copies whose vertex coordinates are each multiplied by
``1 + scale * N(0, 1)`` (default ``1e-13``: the size of the differences two
factorisations of the same system leave in a canonical form).  For each run
it prints NN, FT and DCG (``canonforms.retrieval.metrics.evaluate``) per seed
and their mean, and at the end the largest change of the mean over the
perturbed runs.  A difference between two rows of a table that is smaller
than that change is not a ranking.  ``pose`` runs CM-BOF's pose normalisation
(:func:`~canonforms.retrieval.pose.pose_normalise`, class defaults) alone and
reports, per draw, the shapes whose posed vertices moved by more than 1e-9
and those whose candidate (PCA or rectilinearity) changed.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import perturbed  # bench/common.py


def _poses(ds, args):
    from canonforms.retrieval.pose import pose_normalise

    ref = [pose_normalise(m, device=args.device) for m in ds.meshes]
    for draw in range(1, args.draws + 1):
        moved, switched = [], []
        for m, (a, pa) in zip(perturbed(ds.meshes, draw, args.scale), ref):
            b, pb = pose_normalise(m, device=args.device)
            d = float(np.abs(a.V - b.V).max())
            if pa.method != pb.method:
                switched.append(f"{m.name} ({pa.method} -> {pb.method})")
            elif d > 1e-9:
                moved.append((d, m.name))
        worst = max(moved)[0] if moved else 0.0
        print(f"pose draw {draw}: {len(moved)} of {len(ref)} shapes moved by more than 1e-9 (largest {worst:.1e}), "
              f"{len(switched)} switched candidate" + (": " + ", ".join(switched) if switched else ""), flush=True)


def main(argv=None):
    from canonforms.retrieval.cmbof import CMBOF
    from canonforms.retrieval.datasets import load_dataset
    from canonforms.retrieval.metrics import evaluate
    from canonforms.retrieval.spatial_pyramid import SpatialPyramid3D

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frameworks", default="cmbof,3dsp")
    ap.add_argument("--draws", type=int, default=2)
    ap.add_argument("--scale", type=float, default=1e-13)
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    classes = {"cmbof": CMBOF, "3dsp": SpatialPyramid3D}
    ds = load_dataset("synthetic")
    print(f"synthetic: {len(ds.meshes)} models, {ds.meshes[0].n_vertices} vertices (first); scale {args.scale:g}")
    for key in (k.strip() for k in args.frameworks.split(",") if k.strip()):
        if key == "pose":
            _poses(ds, args)
            continue
        if key not in classes:
            raise SystemExit(f"unknown framework {key!r} (cmbof, 3dsp, pose)")
        means = []
        for draw in range(args.draws + 1):
            meshes = ds.meshes
            if draw:
                meshes = perturbed(meshes, draw, args.scale)
            t0 = time.perf_counter()
            fw = classes[key](device=args.device, progress=False, random_state=0, n_codebooks=args.seeds)
            fw.distance_matrix(meshes)
            scores = [evaluate(D, ds.labels) for D in fw.distance_matrices_]
            row = {k: np.array([float(getattr(s, k)) for s in scores]) for k in ("nn", "ft", "dcg")}
            means.append({k: float(v.mean()) for k, v in row.items()})
            per_seed = "  ".join(f"{k.upper()} " + " ".join(f"{x:.3f}" for x in v) + f" (mean {v.mean():.3f})"
                                 for k, v in row.items())
            print(f"{key} {'unperturbed' if draw == 0 else f'draw {draw}'}: {per_seed}  "
                  f"[{time.perf_counter() - t0:.0f} s]", flush=True)
        if args.draws:
            moved = {k: max(abs(m[k] - means[0][k]) for m in means[1:]) for k in ("nn", "ft", "dcg")}
            print(f"{key}: largest change of the mean over {args.draws} draws: "
                  + ", ".join(f"{k.upper()} {v:.3f}" for k, v in moved.items()))


if __name__ == "__main__":
    main()
