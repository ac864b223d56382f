"""Retrieval scores of a dissimilarity matrix: the Princeton Shape Benchmark measures.

``evaluate(D, labels)`` takes ``D (N, N)`` (row ``i``: dissimilarities from
query ``i`` to every model) and the class of each model, and returns
nearest neighbour (NN), first tier (FT), second tier (ST), E-measure (E),
discounted cumulative gain (DCG) and a precision-recall curve, as defined
in the PSB (Shilane et al. 2004) and in ``shared/methods.md``.

Definitions (``C`` = size of the query's class, ``R = C - 1`` relevant models):

- ranking: every model but the query, by increasing ``D[q, j]``; ties are
  broken by model index (a stable sort), so results are deterministic.
- NN: 1 if the first result is in the class, else 0.
- FT: relevant results among the top ``R``, over ``R``.
- ST: relevant results among the top ``2R``, over ``R``.
- E: with ``h`` relevant results in the top 32, ``P = h/32``, ``Rc = h/R``,
  ``E = 2/(1/P + 1/Rc) = 2h/(32 + R)``; 0 when ``h = 0``.  ``P`` keeps the
  denominator 32 even when fewer than 32 models exist (the PSB definition).
- DCG: ``G_1 + sum_{i>=2} G_i / log2(i)`` over the whole ranked list
  (``G_i = 1`` if result ``i`` is relevant), divided by the ideal value
  ``1 + sum_{i=2}^{R} 1/log2(i)``.
- precision-recall: at recall levels ``0.05, 0.10, ..., 1.00``, the
  precision at the rank where the query's recall first reaches the level
  (``k = ceil(level * R)`` relevant results seen, precision = ``k / rank``),
  no interpolation; averaged over queries.

Queries whose class has a single model have no relevant result (``R = 0``):
FT, ST, E, DCG and recall are undefined there, and, as in the PSB tools,
such queries are skipped entirely (NN included).  They are ``NaN`` in the
per-query arrays and counted in ``n_skipped``.  All averages are micro
averages over the evaluated queries.

``+inf`` in ``D`` means "infinitely far" and is allowed (such models rank
last, by index); NaN and ``-inf`` raise ``ValueError``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

__all__ = ["RetrievalScores", "evaluate", "precision_recall_plot", "METRIC_NAMES", "PoseConfusion", "pose_confusion"]

#: the scalar measures, in the paper's column order
METRIC_NAMES = ("nn", "ft", "st", "e", "dcg")
_LABELS = {"nn": "NN", "ft": "FT", "st": "ST", "e": "E", "dcg": "DCG"}


def _json_float(x: float):
    x = float(x)
    return x if math.isfinite(x) else None


@dataclass(frozen=True, eq=False)
class RetrievalScores:
    """PSB retrieval scores of one dissimilarity matrix.

    Attributes
    ----------
    nn, ft, st, e, dcg : float
        Micro averages over the evaluated queries, in [0, 1].
    per_query : dict of str -> (N,) float64
        ``"nn", "ft", "st", "e", "dcg"`` for every query; NaN for skipped ones.
    per_class : dict of class -> dict of str -> float
        Means of the five measures over the class's queries, plus
        ``"n_models"``; NaN measures for single-model classes.
    pr_recall : (L,) float64
        Recall levels (``L = pr_levels``, default 20: 0.05 ... 1).
    pr_precision : (L,) float64
        Mean precision at each recall level.
    n_models : int
    n_queries : int
        Queries evaluated.
    n_skipped : int
        Queries skipped because their class has one model.
    """

    nn: float
    ft: float
    st: float
    e: float
    dcg: float
    per_query: Mapping[str, np.ndarray]
    per_class: Mapping[Any, Mapping[str, float]]
    pr_recall: np.ndarray
    pr_precision: np.ndarray
    n_models: int
    n_queries: int
    n_skipped: int

    def as_dict(self) -> dict:
        """Everything at full precision, JSON-serialisable (NaN becomes ``None``)."""
        return {
            **{k: float(getattr(self, k)) for k in METRIC_NAMES},
            "n_models": self.n_models,
            "n_queries": self.n_queries,
            "n_skipped": self.n_skipped,
            "pr_recall": [float(x) for x in self.pr_recall],
            "pr_precision": [float(x) for x in self.pr_precision],
            "per_query": {k: [_json_float(x) for x in v] for k, v in self.per_query.items()},
            "per_class": {
                str(c): {k: (_json_float(v) if k != "n_models" else int(v)) for k, v in d.items()}
                for c, d in self.per_class.items()
            },
        }

    def as_row(self, *, percent: bool = False) -> dict[str, str]:
        """``{"NN": "0.95", "FT": ..., "ST": ..., "E": ..., "DCG": ...}``, two decimals.

        ``percent=True`` gives percentages (``"95.00"``).
        """
        f = 100.0 if percent else 1.0
        return {_LABELS[k]: f"{f * getattr(self, k):.2f}" for k in METRIC_NAMES}

    def __str__(self) -> str:
        row = "  ".join(f"{k} {v}" for k, v in self.as_row().items())
        skipped = f", {self.n_skipped} skipped (class of one)" if self.n_skipped else ""
        return f"{row}  ({self.n_queries} queries{skipped})"


def _check(D, labels) -> tuple[np.ndarray, np.ndarray, list]:
    D = np.asarray(D)
    if D.dtype.kind not in "fiu" or D.dtype == np.bool_:
        raise ValueError(f"D must be a real (N, N) matrix, got dtype {D.dtype}")
    if D.ndim != 2 or D.shape[0] != D.shape[1]:
        raise ValueError(f"D must be square (N, N), got shape {D.shape}")
    N = D.shape[0]
    if N < 2:
        raise ValueError(f"D must hold at least 2 models, got {N}")
    if np.isnan(D).any():
        r, c = np.argwhere(np.isnan(D))[0]
        raise ValueError(f"D contains {int(np.isnan(D).sum())} NaN value(s), first at ({r}, {c})")
    if np.isneginf(D).any():
        r, c = np.argwhere(np.isneginf(D))[0]
        raise ValueError(f"D contains -inf, first at ({r}, {c}); dissimilarities must be > -inf")
    lab = list(labels)
    if len(lab) != N:
        raise ValueError(f"labels has {len(lab)} entries for a {N}x{N} matrix")
    classes: dict = {}
    codes = np.empty(N, dtype=np.int64)
    for i, c in enumerate(lab):
        key = c.item() if isinstance(c, np.generic) else c
        codes[i] = classes.setdefault(key, len(classes))
    return D, codes, list(classes)


def evaluate(D, labels: Sequence, *, pr_levels: int = 20) -> RetrievalScores:
    """PSB retrieval scores of a dissimilarity matrix.

    Parameters
    ----------
    D : (N, N) array_like of float
        ``D[q, j]``: dissimilarity of model ``j`` to query ``q`` (need not be
        symmetric; the diagonal is ignored).  ``+inf`` allowed.
    labels : sequence of length N
        Class of each model (any hashable values).
    pr_levels : int
        Number of recall levels ``1/L, 2/L, ..., 1`` (20 in the PSB).

    Returns
    -------
    RetrievalScores

    Raises
    ------
    ValueError
        Non-square or non-real ``D``, NaN or ``-inf`` in ``D``, ``N < 2``,
        ``len(labels) != N``, or no class with two or more models.

    Notes
    -----
    See the module docstring for the exact definitions.  Cost: one
    ``N x N`` sort, ``O(N^2 log N)``.
    """
    D, codes, classes = _check(D, labels)
    L = int(pr_levels)
    if L < 1:
        raise ValueError(f"pr_levels must be >= 1, got {pr_levels}")
    N = D.shape[0]
    sizes = np.bincount(codes)
    R = sizes[codes] - 1  # (N,) relevant models per query
    valid = R > 0
    if not valid.any():
        raise ValueError("no class has two or more models: every query would be skipped")

    # a stable sort ranks ties by index; the query is then removed from its
    # own row (wherever it landed among the +inf ties), which leaves the
    # order of the others unchanged
    Dq = D.astype(np.float64)  # exact for float32, and ints below 2**53
    np.fill_diagonal(Dq, np.inf)
    order = np.argsort(Dq, axis=1, kind="stable")
    del Dq
    order = order[order != np.arange(N)[:, None]].reshape(N, N - 1)  # (N, N-1)
    rel = codes[order] == codes[:, None]  # (N, N-1) bool
    cum = np.cumsum(rel, axis=1)  # relevant results among the top k
    Rs = np.maximum(R, 1)  # skipped queries are masked out below
    rows = np.arange(N)
    M = N - 1

    def hits_at(k: np.ndarray) -> np.ndarray:
        k = np.minimum(k, M)
        return np.where(k > 0, cum[rows, np.maximum(k, 1) - 1], 0)

    nn = rel[:, 0].astype(np.float64)
    ft = hits_at(Rs) / Rs
    st = hits_at(2 * Rs) / Rs
    h32 = hits_at(np.full(N, 32))
    e = 2.0 * h32 / (32.0 + Rs)
    disc = np.ones(M)
    disc[1:] = 1.0 / np.log2(np.arange(2, M + 1))
    dcg = (rel * disc).sum(axis=1)
    ideal = np.cumsum(disc)[Rs - 1]
    dcg = dcg / ideal

    levels = np.arange(1, L + 1) / L
    prec = np.empty((N, L))
    for j, lv in enumerate(levels):
        # relevant results needed; the small slack stops 0.15 * 20 = 3.0000000000000004 asking for 4
        k = np.ceil(lv * Rs - 1e-9).astype(np.int64)
        rank = np.argmax(cum >= k[:, None], axis=1) + 1  # first rank with k relevant seen
        prec[:, j] = k / rank

    per_query = {}
    for name, arr in (("nn", nn), ("ft", ft), ("st", st), ("e", e), ("dcg", dcg)):
        a = np.where(valid, arr, np.nan).astype(np.float64)
        a.setflags(write=False)
        per_query[name] = a
    means = {k: float(np.mean(v[valid])) for k, v in per_query.items()}
    pr_precision = prec[valid].mean(axis=0)

    per_class = {}
    for ci, c in enumerate(classes):
        sel = codes == ci
        d = {k: (float(np.mean(v[sel])) if sizes[ci] > 1 else float("nan")) for k, v in per_query.items()}
        d["n_models"] = int(sizes[ci])
        per_class[c] = d

    pr_recall = levels.copy()
    pr_recall.setflags(write=False)
    pr_precision.setflags(write=False)
    return RetrievalScores(
        **means,
        per_query=per_query,
        per_class=per_class,
        pr_recall=pr_recall,
        pr_precision=pr_precision,
        n_models=int(N),
        n_queries=int(valid.sum()),
        n_skipped=int((~valid).sum()),
    )


@dataclass(frozen=True, eq=False)
class PoseConfusion:
    """How often a wrong nearest neighbour shares the query's pose (Pickup et al. 2018, Table 6).

    Attributes
    ----------
    fraction : float
        ``n_same_pose / n_wrong``; NaN when no nearest neighbour is wrong.
    n_wrong : int
        Queries whose nearest neighbour is of another class.
    n_same_pose : int
        Of those, the ones whose nearest neighbour has the query's pose.
    chance : float
        The fraction expected if each wrong neighbour were a uniformly random
        model of another class: the mean over queries of the share of
        other-class models in the query's pose.
    n_queries : int
    per_query : (N,) float64
        1 (wrong neighbour in the query's pose), 0 (wrong neighbour in
        another pose), NaN (right neighbour).
    """

    fraction: float
    n_wrong: int
    n_same_pose: int
    chance: float
    n_queries: int
    per_query: np.ndarray

    def as_dict(self) -> dict:
        """JSON-serialisable (NaN becomes ``None``)."""
        return {"fraction": _json_float(self.fraction), "n_wrong": self.n_wrong, "n_same_pose": self.n_same_pose,
                "chance": _json_float(self.chance), "n_queries": self.n_queries,
                "per_query": [_json_float(x) for x in self.per_query]}


def pose_confusion(D, labels: Sequence, poses: Sequence) -> PoseConfusion:
    """The fraction of wrong nearest neighbours that share the query's pose (the paper's Table 6).

    On data sets where every subject (class) is shown in the same poses
    (SHREC'14, ``synthetic_humans``), a retrieval that sees pose more than
    body shape returns another subject in the query's pose: a fraction near
    1 means the descriptor is dominated by pose, one near :attr:`PoseConfusion.chance`
    that the wrong answers are unrelated to pose.

    Parameters
    ----------
    D : (N, N) array_like of float
        As in :func:`evaluate` (the diagonal is ignored; ties go to the
        lower index, as there).
    labels : sequence of length N
        Class of each model.
    poses : sequence of length N
        Pose label of each model (any hashable values); models in the same
        pose share the label across classes.

    Returns
    -------
    PoseConfusion

    Raises
    ------
    ValueError
        As :func:`evaluate` for ``D`` and ``labels``; ``len(poses) != N``.
    """
    D, codes, _ = _check(D, labels)
    N = D.shape[0]
    pl = list(poses)
    if len(pl) != N:
        raise ValueError(f"poses has {len(pl)} entries for a {N}x{N} matrix")
    seen: dict = {}
    pcodes = np.array([seen.setdefault(p.item() if isinstance(p, np.generic) else p, len(seen)) for p in pl],
                      dtype=np.int64)
    Dq = D.astype(np.float64)
    np.fill_diagonal(Dq, np.inf)
    # argmin returns the first minimum: ties go to the lowest index, as evaluate's stable sort does
    # (a query whose row is all +inf gets index 0, or 1 for query 0: the same rule)
    nn = np.argmin(Dq, axis=1)
    nn = np.where(nn == np.arange(N), (np.arange(N) + 1) % N, nn)
    wrong = codes[nn] != codes
    same = pcodes[nn] == pcodes
    per_query = np.where(wrong, same.astype(np.float64), np.nan)
    n_wrong = int(wrong.sum())
    n_same = int((wrong & same).sum())
    other = codes[None, :] != codes[:, None]  # (N, N) models of another class
    share = (other & (pcodes[None, :] == pcodes[:, None])).sum(1) / np.maximum(other.sum(1), 1)
    return PoseConfusion(
        fraction=n_same / n_wrong if n_wrong else float("nan"),
        n_wrong=n_wrong,
        n_same_pose=n_same,
        chance=float(share.mean()),
        n_queries=N,
        per_query=per_query,
    )


def precision_recall_plot(scores_by_name: Mapping[str, RetrievalScores], path, *, title: str = "") -> Path:
    """Plot precision-recall curves of several methods into one PNG (or any matplotlib format).

    Parameters
    ----------
    scores_by_name : mapping of str -> RetrievalScores
        Legend label -> scores.
    path : str or os.PathLike
        Output file; the format follows the suffix.
    title : str

    Returns
    -------
    pathlib.Path
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    if not scores_by_name:
        raise ValueError("precision_recall_plot needs at least one set of scores")
    fig = Figure(figsize=(6.0, 4.5), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    for name, s in scores_by_name.items():
        if not isinstance(s, RetrievalScores):
            raise TypeError(f"{name!r}: expected RetrievalScores, got {type(s).__name__}")
        ax.plot(s.pr_recall, s.pr_precision, marker="o", markersize=3, label=str(name))
    ax.set_xlabel("recall")
    ax.set_ylabel("precision")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.05)
    ax.grid(True, alpha=0.3)
    if title:
        ax.set_title(title)
    ax.legend(fontsize="small", loc="lower left")
    fig.tight_layout()
    p = Path(os.fspath(path))
    fig.savefig(p)
    return p
