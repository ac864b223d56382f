"""Orthogonal Procrustes / Kabsch alignment of corresponding point sets.

Given two point sets ``A (n, d)`` and ``B (n, d)`` with known correspondence
(row ``i`` of one matches row ``i`` of the other) and optional non-negative
weights ``w (n,)``, find the transform ``T(x) = s R x + t`` that minimises
``sum_i w_i |A_i - T(B_i)|^2`` (Kabsch 1976; Umeyama 1991 for the scale).

With ``H = B0^T W A0`` (centred, weighted cross-covariance) and its SVD
``H = U S V^T``, the best orthogonal map is ``R = V U^T`` (``x -> R x``).
``R`` may then be a reflection (``det R = -1``): ``reflection=False`` (the
default) flips the sign of the smallest singular direction so that ``R`` is
a proper rotation (Kabsch's correction); ``reflection=True`` keeps the best
orthogonal map, rotation or reflection.  The optimal scale is
``s = trace(S D) / sum_i w_i |B0_i|^2`` (``D`` the sign correction).

Invariants: the returned ``R`` is orthogonal to float64 rounding; ``det R``
is ``+1`` unless ``reflection=True`` chose a reflection; ``align(A, A)`` is
the identity.  Degenerate input (all points of ``B`` at one place, or a
rank-deficient ``H``) still gives an orthogonal ``R`` (the SVD picks one of
the equally good maps) and ``s = 1``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Similarity", "procrustes", "procrustes_residual"]


@dataclass(frozen=True)
class Similarity:
    """``x -> scale * R x + t`` (rows: ``X @ R.T * scale + t``)."""

    R: np.ndarray  # (d, d) orthogonal
    t: np.ndarray  # (d,)
    scale: float = 1.0

    def apply(self, X: np.ndarray) -> np.ndarray:
        """Transform the rows of ``X (n, d)``."""
        return self.scale * np.asarray(X, dtype=np.float64) @ self.R.T + self.t

    @property
    def is_reflection(self) -> bool:
        return bool(np.linalg.det(self.R) < 0)


def _check_pair(A, B, weights):
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    if A.ndim != 2 or A.shape != B.shape:
        raise ValueError(f"procrustes needs two (n, d) arrays of one shape, got {A.shape} and {B.shape}")
    if len(A) == 0:
        raise ValueError("procrustes needs at least one point, got 0")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
        raise ValueError("procrustes got non-finite coordinates (NaN or inf)")
    if weights is None:
        w = np.full(len(A), 1.0 / len(A))
    else:
        w = np.asarray(weights, dtype=np.float64).reshape(-1)
        if w.shape != (len(A),) or not np.all(np.isfinite(w)) or np.any(w < 0) or w.sum() <= 0:
            raise ValueError(f"weights must be ({len(A)},) finite, non-negative, not all zero")
        w = w / w.sum()
    return A, B, w


def procrustes(A, B, *, weights=None, scale: bool = False, reflection: bool = False) -> Similarity:
    """The similarity (or rigid) transform carrying ``B`` onto ``A``.

    Parameters
    ----------
    A, B : (n, d) array_like
        Corresponding points; the result maps ``B`` onto ``A``.
    weights : (n,) array_like, optional
        Non-negative weights of the correspondences (default: equal).
    scale : bool
        Also fit a uniform scale (Umeyama); otherwise ``scale = 1``.
    reflection : bool
        Allow ``R`` to be a reflection (``det R = -1``) when that fits better.

    Returns
    -------
    Similarity
        ``T`` with ``T.apply(B)`` close to ``A``.
    """
    A, B, w = _check_pair(A, B, weights)
    ca, cb = w @ A, w @ B
    A0, B0 = A - ca, B - cb
    H = (B0 * w[:, None]).T @ A0  # (d, d)
    U, S, Vt = np.linalg.svd(H)
    d = np.ones(len(S))
    if not reflection and np.linalg.det(Vt.T @ U.T) < 0:
        d[-1] = -1.0  # Kabsch: flip the weakest direction to get a rotation
    R = Vt.T @ np.diag(d) @ U.T
    s = 1.0
    if scale:
        var_b = float(w @ (B0 ** 2).sum(axis=1))
        if var_b > 0:
            s = float((S * d).sum() / var_b)
    return Similarity(R=R, t=ca - s * R @ cb, scale=s)


def procrustes_residual(A, B, *, weights=None, scale: bool = False, reflection: bool = False,
                        normalise: bool = False) -> float:
    """Weighted RMS distance ``sqrt(sum_i w_i |A_i - T(B_i)|^2)`` after the best ``T``.

    ``normalise=True`` divides by the RMS radius of ``A`` about its centroid,
    so that the figure is independent of the size of the shape (the pose
    residual used across the benchmark).
    """
    A, B, w = _check_pair(A, B, weights)
    T = procrustes(A, B, weights=w, scale=scale, reflection=reflection)
    r = float(np.sqrt(w @ ((A - T.apply(B)) ** 2).sum(axis=1)))
    if normalise:
        size = float(np.sqrt(w @ ((A - w @ A) ** 2).sum(axis=1)))
        r = r / size if size > 0 else 0.0
    return r
