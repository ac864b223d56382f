"""Visual vocabularies drawn from a descriptor pool by content: independent of order, stable to rounding.

Both frameworks build their vocabulary from the descriptors pooled over the
fitted shapes.  Drawing rows by *position* in that pool (``rng.choice``,
positional k-means++) makes the vocabulary depend on the order of the input
meshes, and worse, on rounding: one shape whose descriptors move in their last
bit reorders the pool and redraws every word.  Every draw here is keyed by the
rows' content instead.

Row keys
    :func:`row_keys` hashes each row *quantised* to ``KEY_BITS`` bits below
    its largest magnitude: entry ``x`` of a row whose largest magnitude lies in
    ``[2^(e-1), 2^e)`` becomes the integer ``rint(x * 2^(KEY_BITS - e))``, and
    the key hashes these integers and ``e``.  The key depends on the values,
    not the dtype; integer-valued rows of at most ``KEY_BITS`` significant
    bits (SIFT's 8) are quantised exactly.  A float row keeps its key unless
    one of its entries crosses a rounding boundary, with probability about
    ``|dx| / 2^(e - KEY_BITS)`` an entry.  Equal rows have equal keys; rows
    equal to within the quantum do too (near-duplicates, drawn together).

Canonical order (:func:`order_free_rows`)
    Rows sorted by key, ties by their bytes: the pool depends only on its
    multiset of rows, and a row that moves by rounding stays in place.

Uniform draw (:func:`content_sample`)
    Bottom-``k`` sampling: the ``k`` rows of smallest
    ``splitmix64(key ^ splitmix64(seed))``.  Changing, adding or removing one
    row changes the sample by at most that row.

k-means (:func:`content_kmeans`)
    k-means++ seeding (Arthur & Vassilvitskii 2007: each next centre drawn
    with probability proportional to ``D(x)^2``, the squared distance to the
    nearest centre so far) as an exponential race: at step ``j`` row ``i``
    gets ``E_ij / D_i^2`` with ``E_ij = -log U_ij`` and ``U_ij`` in ``(0, 1)``
    from ``splitmix64`` of the row's key, the seed and ``j``; the smallest
    wins.  The minimum of independent ``Exp(1) / D_i^2`` is row ``i`` with
    probability ``D_i^2 / sum D^2``, exactly k-means++'s law, but the draw is
    a function of the rows' contents: picks change only where a changed row
    would win.  Rows at distance 0 from a centre (duplicates) are never
    picked again.  Lloyd iterations follow (``scipy.cluster.vq.kmeans2`` from
    those centres), continuous in the data away from assignment ties.
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np

__all__ = ["KEY_BITS", "content_kmeans", "content_sample", "order_free_rows", "row_keys"]

#: bits of each row's key below its largest magnitude (relative quantum ``2^-KEY_BITS``)
KEY_BITS = 12

_ROWS = 32768  # rows hashed at a time (bounds the (rows, d) int64 temporary)
_MASK = 2**64 - 1


def _as_pool(X, name="X") -> np.ndarray:
    X = np.asarray(X)
    if X.ndim != 2:
        raise ValueError(f"{name} must be (M, d), got shape {X.shape}")
    if X.dtype.kind not in "fiub":
        raise ValueError(f"{name} must be numeric, got dtype {X.dtype}")
    if X.dtype.kind == "f" and not np.isfinite(X).all():
        raise ValueError(f"{name} holds NaN or infinite values (row {int(np.flatnonzero(~np.isfinite(X).all(1))[0])})")
    return X


def _splitmix64(x: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser, element-wise on ``uint64`` (a bijection that scatters every bit)."""
    x = x + np.uint64(0x9E3779B97F4A7C15)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return x ^ (x >> np.uint64(31))


def _mix(seed: int) -> np.uint64:
    return _splitmix64(np.array([int(seed) & _MASK], dtype=np.uint64))[0]


def _quantised(B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(Q (rows, d) int64, e (rows,) int64)``: ``Q = rint(B * 2^(KEY_BITS - e))``, ``|row max|`` in ``[2^(e-1), 2^e)``."""
    if B.dtype.kind in "iub" and B.dtype.itemsize < 8:
        Bi = B.astype(np.int64)
        e = np.frexp(np.abs(Bi).max(1, initial=0).astype(np.float64))[1].astype(np.int64)
        if e.max(initial=0) <= KEY_BITS:  # exact as a left shift: the same integers as the float path
            return Bi << (KEY_BITS - e)[:, None], e
    B = B.astype(np.float64)
    e = np.frexp(np.abs(B).max(1, initial=0.0))[1].astype(np.int64)
    return np.rint(np.ldexp(B, (KEY_BITS - e)[:, None])).astype(np.int64), e


def row_keys(X) -> np.ndarray:
    """``(M,) uint64``: a hash of each row of ``X`` quantised to ``KEY_BITS`` bits below its largest magnitude.

    Raises
    ------
    ValueError
        ``X`` not 2-D, not numeric, or not finite.
    """
    return _keys(_as_pool(X))


def _keys(X: np.ndarray) -> np.ndarray:
    """:func:`row_keys` of a pool already checked by :func:`_as_pool`."""
    # fixed odd multipliers of a linear hash over the quantised entries (wrap-around is intended)
    # (the exponent is hashed too: rows x and 2x quantise to the same integers)
    W = np.random.default_rng(0x5EED).integers(1, 2**63 - 1, size=X.shape[1] + 1, dtype=np.uint64) | np.uint64(1)
    h = np.empty(X.shape[0], np.uint64)
    for s in range(0, X.shape[0], _ROWS):
        Q, e = _quantised(X[s:s + _ROWS])
        h[s:s + _ROWS] = (Q.view(np.uint64) * W[None, :-1]).sum(1, dtype=np.uint64) + e.view(np.uint64) * W[-1]
    return h


def order_free_rows(X, *, return_keys: bool = False):
    """The rows of ``X`` in a canonical order that depends only on their multiset.

    Sorted by :func:`row_keys`, ties by the row bytes, so the pool -- and every
    vocabulary drawn from it with a given seed -- is independent of the input
    order, and a row that changes below its key's quantum keeps its place.

    Parameters
    ----------
    X : (M, d) array
    return_keys : bool
        Also return the reordered rows' :func:`row_keys`, for the ``keys=`` of
        :func:`content_sample` and :func:`content_kmeans` (which then skip
        hashing the pool again).

    Returns
    -------
    Y : (M, d) array, same dtype
        A row permutation of ``X``; equal rows are adjacent.
    keys : (M,) uint64
        With ``return_keys``: ``row_keys(Y)``.
    """
    X = np.ascontiguousarray(_as_pool(X))
    if X.shape[0] < 2:
        return (X.copy(), _keys(X)) if return_keys else X.copy()
    h = _keys(X)
    order = np.argsort(h, kind="stable")
    hs = h[order]
    if np.any(hs[1:] == hs[:-1]):
        # equal keys (equal or near-equal rows, or a collision): order each run by the row bytes
        B = X.view(np.uint8).reshape(X.shape[0], -1)
        bounds = np.flatnonzero(np.concatenate([[True], hs[1:] != hs[:-1], [True]]))
        for a, b in pairwise(bounds):
            if b - a > 1:
                seg = order[a:b]
                order[a:b] = seg[np.lexsort(B[seg].T[::-1])]
    return (X[order], h[order]) if return_keys else X[order]


def _given_keys(keys, X: np.ndarray) -> np.ndarray:
    """``keys`` (from :func:`row_keys` or ``order_free_rows(..., return_keys=True)``) checked against the pool,
    or the pool's keys when None."""
    if keys is None:
        return _keys(X)
    keys = np.asarray(keys)
    if keys.dtype != np.uint64 or keys.shape != (X.shape[0],):
        raise ValueError(f"keys must be the pool's row_keys, a ({X.shape[0]},) uint64 array; got {keys.dtype} "
                         f"{keys.shape}")
    return keys


def content_sample(X, k: int, seed: int, *, keys=None) -> np.ndarray:
    """Indices of ``k`` rows of ``X`` drawn uniformly without replacement, by their content.

    The ``k`` rows of smallest ``splitmix64(row_keys(X) ^ splitmix64(seed))``
    (bottom-``k`` sampling: for a fixed seed every ``k``-subset of distinct
    keys is equally likely over the hash).  The sample does not depend on the
    order of the rows, and changing, adding or removing one row changes it by
    at most that row.  Equal keys: lower index first.  ``keys``: the rows'
    :func:`row_keys`, if already computed.

    Returns
    -------
    idx : (k,) int64, sorted
    """
    X = _as_pool(X)
    k = int(k)
    if not 0 <= k <= X.shape[0]:
        raise ValueError(f"cannot sample {k} of {X.shape[0]} rows")
    key = _splitmix64(_given_keys(keys, X) ^ _mix(seed))
    return np.sort(np.argsort(key, kind="stable")[:k])


def content_kmeans(X, k: int, seed: int, *, iterations: int = 20, keys=None) -> np.ndarray:
    """``(k, d) float64`` k-means centres of the rows of ``X``, k-means++ seeded by content.

    Parameters
    ----------
    X : (M, d) array
        The pool; at least ``k`` distinct rows.
    k : int
        Centres.
    seed : int
        Seeds the race of the k-means++ draws (same seed and rows, same centres).
    iterations : int
        Lloyd iterations after seeding (``scipy.cluster.vq.kmeans2``, which
        keeps an emptied cluster's centre where it was and warns); 0 returns
        the seeds.
    keys : (M,) uint64, optional
        The rows' :func:`row_keys`, if already computed.

    Raises
    ------
    ValueError
        Bad ``X``, ``k < 1``, or fewer than ``k`` distinct rows.
    """
    from scipy.cluster.vq import kmeans2

    X = np.ascontiguousarray(_as_pool(X), dtype=np.float64)
    k = int(k)
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    h = _given_keys(keys, X)
    s = _mix(seed)
    sq = np.einsum("ij,ij->i", X, X)
    D2 = np.full(X.shape[0], np.inf)
    picks = np.empty(k, np.int64)
    with np.errstate(divide="ignore"):
        for j in range(k):
            u = _splitmix64(h ^ _mix(int(s) + j))  # (s + j mod 2^64, in Python ints: no uint64 overflow warning)
            E = -np.log(((u >> np.uint64(11)).astype(np.float64) + 0.5) * 2.0**-53)  # Exp(1) > 0: U in (0, 1)
            race = E if j == 0 else E / D2  # D2 = 0 (a duplicate of a centre): never picked
            i = int(np.argmin(race))
            if not np.isfinite(race[i]):
                raise ValueError(f"cannot seed {k} centres: only {j} distinct rows in the pool")
            picks[j] = i
            d = sq - 2.0 * (X @ X[i]) + sq[i]
            # where the expansion is at its rounding (rows near X[i]), the exact distance: 0 only for duplicates
            near = np.flatnonzero(d <= 1e-12 * (sq + sq[i]))
            d[near] = ((X[near] - X[i]) ** 2).sum(1)
            np.minimum(D2, d, out=D2)
    if int(iterations) < 1:
        return X[picks]
    centres, _ = kmeans2(X, X[picks], iter=int(iterations), minit="matrix")
    return centres
