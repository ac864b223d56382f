"""How hard a generated set is: distances between poses, subjects, classes and plans.

The calibration report of the built-in sets: the mean similarity-aligned
Procrustes distance (:func:`canonforms.canon.quality.pose_residual`: the
best similarity, mirror allowed, RMS residual over the RMS radius) between
pairs of models of one plan generated with shared connectivity
(``remesh=False``, so vertex ``i`` is the same body point on both), by kind
of pair:

``same subject, other pose``
    What a pose costs.
``other subject, same pose``
    What a body costs (``synthetic_humans``: poses are shared).
``same class, other subject`` / ``same plan, other class``
    Body variation inside a class and between classes of one plan
    (``synthetic``: poses are drawn per model, so these pairs differ in pose too).
``other plan``
    No correspondence exists: only the correspondence-free distance below.

Next to it, for every kind, a correspondence-free distance
(:func:`icp_residual`: similarity ICP, symmetric nearest-neighbour RMS over
the RMS radius), so that pairs across plans can be compared with the rest.
"""

from __future__ import annotations

from itertools import combinations, product

import numpy as np

from ...canon.procrustes import procrustes
from ...canon.quality import pose_residual

__all__ = ["icp_residual", "calibration", "format_calibration", "calibrate"]


def icp_residual(a, b, *, iters: int = 15, n_points: int = 600, seed: int = 0) -> float:
    """Correspondence-free shape distance: similarity ICP, then symmetric nearest-neighbour RMS.

    ``b``'s vertices are aligned to ``a``'s by iterated closest points with
    a similarity transform (scale fitted, mirror allowed, as
    :func:`~canonforms.canon.quality.pose_residual`), started from the 8
    sign choices of the principal axes; the result is the RMS of the
    nearest-neighbour distances both ways, over the RMS radius of ``a``.
    ``n_points`` vertices of each (seeded) are used.  A local optimiser:
    an upper bound on the best alignment's residual.
    """
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    A = np.asarray(getattr(a, "vertices", a), float)
    B = np.asarray(getattr(b, "vertices", b), float)
    A = A[rng.choice(len(A), min(n_points, len(A)), replace=False)]
    B = B[rng.choice(len(B), min(n_points, len(B)), replace=False)]
    ca, cb = A.mean(0), B.mean(0)
    A0, B0 = A - ca, B - cb
    ra, rb = np.sqrt((A0 ** 2).sum(1).mean()), np.sqrt((B0 ** 2).sum(1).mean())
    Ua = np.linalg.eigh(A0.T @ A0)[1]
    Ub = np.linalg.eigh(B0.T @ B0)[1]
    ta = cKDTree(A0)
    best = np.inf
    for signs in product((1.0, -1.0), repeat=3):
        X = (ra / rb) * B0 @ (Ua @ np.diag(signs) @ Ub.T).T
        for _ in range(iters):
            _, idx = ta.query(X)
            X = procrustes(A0[idx], B0, scale=True, reflection=True).apply(B0)
        d1 = ta.query(X)[0]
        d2 = cKDTree(X).query(A0)[0]
        best = min(best, float(np.sqrt(0.5 * ((d1 ** 2).mean() + (d2 ** 2).mean())) / ra))
    return best


def _kind(i, j, meta, shared_poses):
    a, b = meta[i], meta[j]
    if a["plan"] != b["plan"]:
        return "other plan"
    if a["subject_id"] == b["subject_id"]:
        return "same subject, other pose" if a["pose"] != b["pose"] else None
    if shared_poses and a["pose"] == b["pose"]:
        return "other subject, same pose"
    if shared_poses:
        return None  # other subject and other pose: neither a pose nor a body alone
    return "same class, other subject" if a["class"] == b["class"] else "same plan, other class"


def calibration(meshes, *, subject_ids, shared_poses: bool, max_pairs: int = 60, icp: bool = True,
                seed: int = 0) -> dict:
    """Mean distances by kind of pair (see the module docstring).

    Parameters
    ----------
    meshes : sequence of Mesh
        Generated models (metadata ``class``, ``plan``, ``pose``), of one
        plan with shared connectivity wherever Procrustes distances are wanted.
    subject_ids : sequence of str
        The subject of each model (unique across classes).
    shared_poses : bool
        Whether equal pose indices mean equal articulations (``synthetic_humans``).
    max_pairs : int
        At most this many pairs of each kind (a seeded sample).
    icp : bool
        Also compute :func:`icp_residual`.

    Returns
    -------
    dict
        ``kind -> {"pairs", "procrustes", "procrustes_sd", "icp", "icp_sd"}``
        (NaN where the kind has no correspondence or ``icp`` is off).
    """
    meta = [dict(m.metadata, subject_id=str(s)) for m, s in zip(meshes, subject_ids)]
    by_kind: dict = {}
    for i, j in combinations(range(len(meshes)), 2):
        k = _kind(i, j, meta, shared_poses)
        if k is not None:
            by_kind.setdefault(k, []).append((i, j))
    rng = np.random.default_rng(seed)
    out = {}
    for k, pairs in by_kind.items():
        if len(pairs) > max_pairs:
            pairs = [pairs[t] for t in np.sort(rng.choice(len(pairs), max_pairs, replace=False))]
        pr, ic = [], []
        for i, j in pairs:
            a, b = meshes[i], meshes[j]
            if a.n_vertices == b.n_vertices and np.array_equal(a.faces, b.faces):
                pr.append(pose_residual(a, b))
            if icp:
                ic.append(icp_residual(a, b))
        out[k] = {"pairs": len(pairs),
                  "procrustes": float(np.mean(pr)) if pr else float("nan"),
                  "procrustes_sd": float(np.std(pr)) if pr else float("nan"),
                  "icp": float(np.mean(ic)) if ic else float("nan"),
                  "icp_sd": float(np.std(ic)) if ic else float("nan")}
    return out


_ORDER = ("same subject, other pose", "other subject, same pose", "same class, other subject",
          "same plan, other class", "other plan")


def format_calibration(report: dict, title: str = "") -> str:
    """A Markdown table of :func:`calibration`'s result."""
    lines = ([f"{title}", ""] if title else []) + [
        "| pairs | n | Procrustes (mean ± sd) | ICP (mean ± sd) |", "| --- | --- | --- | --- |"]
    for k in _ORDER:
        if k in report:
            r = report[k]
            p = "-" if np.isnan(r["procrustes"]) else f"{r['procrustes']:.3f} ± {r['procrustes_sd']:.3f}"
            c = "-" if np.isnan(r["icp"]) else f"{r['icp']:.3f} ± {r['icp_sd']:.3f}"
            lines.append(f"| {k} | {r['pairs']} | {p} | {c} |")
    return "\n".join(lines)


def calibrate(which: str = "synthetic", *, size=None, max_pairs: int = 60, icp: bool = True, seed: int = 0,
              cache: bool = True) -> dict:
    """:func:`calibration` of a built-in set generated with shared connectivity (``remesh=False``).

    ``which``: ``"synthetic"`` or ``"synthetic_humans"``; ``size`` as in
    :func:`canonforms.retrieval.load_dataset` (``remesh`` is forced off).
    """
    from ..datasets import load_dataset

    if which not in ("synthetic", "synthetic_humans"):
        raise ValueError(f"calibrate: which must be 'synthetic' or 'synthetic_humans', got {which!r}")
    from .api import HUMAN_SIZES, SIZES

    if isinstance(size, str):
        named = SIZES if which == "synthetic" else HUMAN_SIZES
        if size not in named:
            raise ValueError(f"size must be one of {sorted(named)} or a dict, got {size!r}")
        size = named[size]
    size = dict(size or {}, remesh=False)
    ds = load_dataset(which, size=size, seed=seed, progress=False, cache=cache)
    return calibration(list(ds.meshes), subject_ids=ds.subjects, shared_poses=which == "synthetic_humans",
                       max_pairs=max_pairs, icp=icp, seed=seed)
