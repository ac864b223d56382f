"""Every model of the built-in data set through some rows: a finite form with the input's faces, or a failure.

    python bench/check_rows_on_dataset.py --methods constrained_mds,lian,skeleton --variants clean,noise,topo_noise

Loads ``load_dataset("synthetic", variant=...)`` (the data set as shipped:
every model re-meshed on its own) and runs ``canonical_form`` of each
method on each model; a model where it raises, returns non-finite vertices
or other faces is a failure (listed).  Exit status 1 when any failed.
"""

from __future__ import annotations

import argparse

import numpy as np


def main(argv=None):
    from tqdm import tqdm

    from canonforms.canon import canonical_form
    from canonforms.retrieval.datasets import load_dataset

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--methods", default="constrained_mds,lian,skeleton")
    ap.add_argument("--variants", default="clean,noise,topo_noise")
    ap.add_argument("--device", default=None)
    args = ap.parse_args(argv)
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    fails, n = [], 0
    for v in [v.strip() for v in args.variants.split(",") if v.strip()]:
        ds = load_dataset("synthetic", variant=None if v == "clean" else v, progress=False)
        for m in tqdm(ds.meshes, desc=v):
            for meth in methods:
                n += 1
                try:
                    f = canonical_form(m, meth, device=args.device)
                    if not (f.vertices.shape == m.vertices.shape and np.array_equal(f.faces, m.faces)
                            and np.isfinite(f.vertices).all()):
                        raise RuntimeError("form is not finite or lost the input's faces")
                except Exception as exc:  # recorded, not fatal: the run lists every failure
                    fails.append(f"{v} {m.name} {meth}: {type(exc).__name__}: {exc}")
    print(f"checked {n} forms ({', '.join(methods)}), failures: {len(fails)}")
    for f in fails:
        print("-", f)
    return 1 if fails else 0


if __name__ == "__main__":
    raise SystemExit(main())
