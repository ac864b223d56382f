"""MDS from a few distance rows: FastMap, Nyström classical scaling, landmark MDS.

* :func:`fastmap` -- Faloutsos & Lin's FastMap from pivot rows only (the
  ``fast_mds`` row).
* :func:`nystrom_mds` -- Shamai, Zibulevsky & Kimmel's Nyström classical
  scaling from a few columns (``accelerated_mds_10/20``).
* :func:`landmark_mds` -- de Silva & Tenenbaum's landmark MDS (extends an
  embedding of landmarks to every point; constrained MDS uses it).

None of them needs the full ``(n, n)`` matrix: the cost is ``O(n q)`` in the
number ``q`` of rows used.  Re-exported by :mod:`canonforms.canon.mds`, which
shares the two helpers below.
"""

from __future__ import annotations

import numpy as np

__all__ = ["fastmap", "nystrom_mds", "landmark_mds"]


def _check_n_components(n_components, n):
    if not isinstance(n_components, (int, np.integer)) or n_components < 1:
        raise ValueError(f"n_components must be a positive integer, got {n_components!r}")
    if n_components > n:
        raise ValueError(f"n_components = {n_components} exceeds the number of points {n}")
    return int(n_components)


def _fix_signs(X):
    # eigenvectors have no sign: make each column's largest-magnitude entry positive (deterministic)
    idx = np.argmax(np.abs(X), axis=0)
    s = np.sign(X[idx, np.arange(X.shape[1])])
    s[s == 0] = 1.0
    return X * s


# ----------------------------------------------------------------------------- FastMap


def fastmap(dist_fn, n: int, n_components: int = 3, *, n_pivot_iter: int = 2, random_state=None):
    """FastMap (Faloutsos & Lin 1995) from the distance rows of its pivots only.

    Parameters
    ----------
    dist_fn : callable
        ``dist_fn(sources) -> (len(sources), n)`` distances from the given
        vertices to all ``n`` (e.g. single-source geodesics).  Called with one
        source at a time; each row is requested at most once.
    n : int
        Number of points.
    n_components : int
    n_pivot_iter : int
        Rounds of the pivot heuristic per dimension: start at a random point
        (the first dimension) or the previous dimension's pivot ``b``, take
        the farthest point ``a`` (residual distance), then the farthest from
        ``a`` as ``b``; each further round re-picks ``a`` farthest from ``b``
        and ``b`` farthest from ``a``.  The default 2 is a choice (the paper
        says "a few"); about ``2 * n_pivot_iter`` rows a dimension.
    random_state : None, int or numpy.random.Generator

    Returns
    -------
    X : (n, n_components) float64
        ``x_i = (d_ai^2 + d_ab^2 - d_bi^2) / (2 d_ab)`` on residual distances
        ``d'^2 = d^2 - sum of squared coordinate differences so far``.

    Notes
    -----
    Residual squared distances can go negative on non-Euclidean (geodesic)
    input; they are clipped at 0, the usual FastMap practice.  A dimension
    whose pivots coincide (all residuals 0) gets zero coordinates.
    """
    n = int(n)
    if n < 2:
        raise ValueError(f"fastmap needs at least 2 points, got n = {n}")
    k = _check_n_components(n_components, n)
    if n_pivot_iter < 1:
        raise ValueError(f"n_pivot_iter must be >= 1, got {n_pivot_iter}")
    rng = random_state if isinstance(random_state, np.random.Generator) else np.random.default_rng(random_state)
    rows: dict[int, np.ndarray] = {}

    def row_sq(p, X, c):
        # residual squared distances from p to all points after c coordinates
        if p not in rows:
            r = np.asarray(dist_fn(np.array([p])), dtype=np.float64).reshape(-1)
            if r.shape != (n,):
                raise ValueError(f"dist_fn must return (1, {n}) rows, got {r.size} values")
            if not np.all(np.isfinite(r)):
                raise ValueError("dist_fn returned NaN/inf (disconnected mesh? use finite_distances)")
            rows[p] = r
        r2 = rows[p] ** 2
        if c:
            r2 = r2 - ((X[p, :c][None, :] - X[:, :c]) ** 2).sum(axis=1)
        return np.clip(r2, 0.0, None)

    X = np.zeros((n, k))
    b = int(rng.integers(n))
    for c in range(k):
        rb = row_sq(b, X, c)
        for _ in range(n_pivot_iter):
            a = int(np.argmax(rb))
            ra = row_sq(a, X, c)
            b = int(np.argmax(ra))
            rb = row_sq(b, X, c)
        dab2 = ra[b]
        if dab2 <= 0:
            break  # every residual distance is 0: the remaining coordinates are 0
        X[:, c] = (ra + dab2 - rb) / (2.0 * np.sqrt(dab2))
    return X


# ----------------------------------------------------------------------------- Nyström and landmark MDS


def nystrom_mds(R_sq, landmark_idx, n_components: int = 3):
    """Nyström classical scaling from a few columns (Shamai et al. 2015, Procedure 1).

    Parameters
    ----------
    R_sq : (n, q) float array
        Squared distances from every point to the ``q`` landmarks (columns of
        the squared distance matrix).
    landmark_idx : (q,) int array
        The landmarks' indices: ``R_sq[landmark_idx]`` is the landmark block ``S``.
    n_components : int

    Returns
    -------
    Z : (n, n_components) float64

    Notes
    -----
    Procedure 1 as written: ``S = U Lambda U^T`` restricted to its
    ``n1 = round(q / 2)`` largest eigenvalues *in magnitude* (a squared
    distance matrix has one large positive eigenvalue and large negative
    ones; "largest" by magnitude is what keeps the best rank-``n1`` Nyström
    approximation ``D2 ~ R U Lambda^-1 U^T R^T``); thin QR ``J R U = Q W``;
    the ``n_components`` largest eigenpairs ``(V2, Lambda2)`` of
    ``-1/2 W Lambda^-1 W^T``; ``Z = Q V2 Lambda2^(1/2)``.  Non-positive
    eigenvalues give zero columns.  Signs are fixed as in :func:`classical_scaling`.
    """
    R = np.asarray(R_sq, dtype=np.float64)
    if R.ndim != 2:
        raise ValueError(f"R_sq must be (n, q), got shape {R.shape}")
    n, q = R.shape
    idx = _check_landmarks(R, "R_sq", landmark_idx, q, n)
    k = _check_n_components(n_components, q)
    S = R[idx]  # (q, q)
    S = 0.5 * (S + S.T)
    lam, U = np.linalg.eigh(S)
    n1 = max(k, int(round(q / 2)))
    keep = np.argsort(np.abs(lam))[::-1][:n1]
    lam, U = lam[keep], U[:, keep]
    lam_floor = np.abs(lam).max() * 1e-12
    keep = np.abs(lam) > lam_floor  # drop null directions: Lambda^-1 must exist
    lam, U = lam[keep], U[:, keep]
    n1 = lam.size
    if n1 == 0:  # every landmark distance zero: nothing to embed
        return np.zeros((n, k))
    # (J R U)^T as an (n1, n) C array: the centring is a fast row mean, and its transpose is
    # the Fortran-ordered (n, n1) matrix LAPACK factors without a copy
    JRUt = U.T @ R.T
    JRUt -= JRUt.mean(axis=1, keepdims=True)
    # thin QR with numpy's LAPACK (scipy's own OpenBLAS pool would spin two more threads,
    # which on a 2-core host slowed the geodesic marches that follow by 10-30%)
    Q, W = np.linalg.qr(JRUt.T)  # Q (n, n1)
    M = -0.5 * (W / lam[None, :]) @ W.T
    M = 0.5 * (M + M.T)
    w2, V2 = np.linalg.eigh(M)
    order = np.argsort(w2)[::-1][:k]
    w2, V2 = w2[order], V2[:, order]
    Z = Q @ (V2 * np.sqrt(np.clip(w2, 0.0, None))[None, :])
    if Z.shape[1] < k:
        Z = np.hstack([Z, np.zeros((n, k - Z.shape[1]))])
    return _fix_signs(Z)


def _check_landmarks(M, name, landmark_idx, q, n):
    """Validate ``q`` distinct landmark indices into ``n`` points and the landmark rows ``M``."""
    idx = np.asarray(landmark_idx)
    if idx.shape != (q,) or idx.dtype.kind not in "iu":
        raise ValueError(f"landmark_idx must be ({q},) int, got shape {idx.shape} dtype {idx.dtype}")
    if idx.min() < 0 or idx.max() >= n or np.unique(idx).size != q:
        raise ValueError(f"landmark_idx must be {q} distinct indices in [0, {n})")
    # two fast reductions instead of an isfinite mask: min is NaN if any entry is NaN
    if M.size and not (M.min() >= 0 and M.max() < np.inf):
        raise ValueError(f"{name} must be finite and non-negative")
    return idx


def landmark_mds(D_landmarks, landmark_idx, n_components: int = 3):
    """Landmark MDS (de Silva & Tenenbaum 2004): classical scaling of landmarks, triangulation of the rest.

    Parameters
    ----------
    D_landmarks : (q, n) float array
        Distances (not squared) from each landmark to all ``n`` points.
    landmark_idx : (q,) int array
        The landmarks' indices (``D_landmarks[:, landmark_idx]`` is the
        landmark-landmark block).
    n_components : int

    Returns
    -------
    X : (n, n_components) float64
        ``x_a = -1/2 L# (delta_a - mean_delta)`` with ``L#`` the pseudo-inverse
        transpose of the landmarks' classical-scaling embedding; the landmarks
        land on their own classical-scaling positions.

    Notes
    -----
    Dimensions with a non-positive landmark eigenvalue get zero coordinates.
    The optional final PCA alignment of de Silva & Tenenbaum is not applied
    (the embedding's axes are the landmark eigenvectors).
    """
    DL = np.asarray(D_landmarks, dtype=np.float64)
    if DL.ndim != 2:
        raise ValueError(f"D_landmarks must be (q, n), got shape {DL.shape}")
    q, n = DL.shape
    idx = _check_landmarks(DL, "D_landmarks", landmark_idx, q, n)
    k = _check_n_components(n_components, q)
    Delta = DL[:, idx] ** 2  # (q, q)
    Delta = 0.5 * (Delta + Delta.T)
    mu = Delta.mean(axis=1)  # mean column of the landmark block
    B = -0.5 * (Delta - mu[:, None] - mu[None, :] + mu.mean())
    w, V = np.linalg.eigh(B)
    order = np.argsort(w)[::-1][:k]
    w, V = w[order], V[:, order]
    pos = w > np.abs(w).max() * 1e-12
    Lsharp = np.zeros((k, q))
    Lsharp[pos] = (V[:, pos] / np.sqrt(w[pos])[None, :]).T
    X = -0.5 * (Lsharp @ (DL**2 - mu[:, None])).T  # (n, k)
    return _fix_signs(X)
