"""3DSP retrieval with the content-keyed k-means++ race against scipy's positional k-means++, seed by seed.

    python bench/compare_vocabulary_seeding.py                 # synthetic originals, seeds 0-9
    python bench/compare_vocabulary_seeding.py --seeds 20 --scale 1e-13

The 3D SURF features of the built-in ``synthetic`` set are computed once
(class defaults of :class:`~canonforms.retrieval.spatial_pyramid.SpatialPyramid3D`);
then, for each seed, two vocabularies are fitted on the same pool (in its
canonical order): :func:`~canonforms.retrieval.vocabulary.content_kmeans`
and the peer ``scipy.cluster.vq.kmeans2(minit="++")``, the same number of
Lloyd iterations after either seeding.  Both draw from k-means++'s law, so
their NN / FT / DCG over many seeds should agree within the spread; the
table gives mean, sd and range over the seeds.  With ``--scale`` the features
are computed a second time from vertices multiplied by ``1 + scale N(0, 1)``
and the largest change of any seed's scores is reported for each seeding.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import perturbed  # bench/common.py


def _scores(fw, feats, vocab, labels):
    from canonforms.retrieval.metrics import evaluate

    fw.vocabularies_ = [vocab.astype(np.float32)]
    D = fw.distances(fw._describe(feats))
    s = evaluate(D, labels)
    return np.array([s.nn, s.ft, s.dcg], dtype=float)


def main(argv=None):
    from scipy.cluster.vq import kmeans2

    from canonforms.retrieval.datasets import load_dataset
    from canonforms.retrieval.spatial_pyramid import SpatialPyramid3D
    from canonforms.retrieval.vocabulary import content_kmeans, order_free_rows

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--scale", type=float, default=0.0, help="also perturb the vertices by this relative amount")
    ap.add_argument("--device", default="cpu")
    args = ap.parse_args(argv)
    ds = load_dataset("synthetic")
    fw = SpatialPyramid3D(device=args.device, progress=False)
    runs = [list(ds.meshes)]
    if args.scale > 0:
        runs.append(perturbed(ds.meshes, 1, args.scale))
    scores = {"content race": [], "scipy ++": []}
    for r, meshes in enumerate(runs):
        t0 = time.perf_counter()
        feats = fw._features(meshes)
        X = order_free_rows(np.concatenate([f.descriptors for f in feats if f.descriptors.shape[0]]))
        k = min(fw.n_words, np.unique(X, axis=0).shape[0])
        print(f"run {r}: {len(meshes)} shapes, pool {X.shape[0]} descriptors, {k} words "
              f"[features {time.perf_counter() - t0:.0f} s]", flush=True)
        per = {name: [] for name in scores}
        for seed in range(args.seeds):
            vocab = {"content race": content_kmeans(X, k, seed, iterations=fw.kmeans_iter),
                     "scipy ++": kmeans2(X.astype(np.float64), k, iter=fw.kmeans_iter, minit="++",
                                         seed=np.random.default_rng(seed))[0]}
            for name, V in vocab.items():
                per[name].append(_scores(fw, feats, V, ds.labels))
        for name, s in per.items():
            scores[name].append(np.array(s))
    print(f"\n3DSP on synthetic (originals), {args.seeds} seeds: mean +- sd [min, max]\n")
    print("| seeding | NN | FT | DCG |\n| --- | --- | --- | --- |")
    for name, s in scores.items():
        cells = [f"{s[0][:, j].mean():.3f} +- {s[0][:, j].std(ddof=1):.3f} [{s[0][:, j].min():.3f}, "
                 f"{s[0][:, j].max():.3f}]" for j in range(3)]
        print(f"| {name} | " + " | ".join(cells) + " |")
    if len(runs) > 1:
        print(f"\nlargest change of one seed's score under a {args.scale:g} perturbation:\n")
        print("| seeding | NN | FT | DCG |\n| --- | --- | --- | --- |")
        for name, s in scores.items():
            d = np.abs(s[1] - s[0]).max(0)
            print(f"| {name} | " + " | ".join(f"{x:.3f}" for x in d) + " |")


if __name__ == "__main__":
    main()
