"""Rectilinearity pose: the rotation minimising a mesh's projected face area (Lian, Rosin and Sun 2010).

The second pose candidate of CM-BOF (:func:`canonforms.retrieval.pose.pose_normalise`):
the rotation ``R`` minimising the total projected face area on the three
coordinate planes, ``P(R) = sum_f A_f (|(R n_f)_x| + |(R n_f)_y| + |(R n_f)_z|)``
(``n_f`` unit normals), i.e. maximising the rectilinearity
``(sqrt(3) A / P - 1) / (sqrt(3) - 1)``.  ``P`` is piecewise linear in the
normals with many shallow local minima; the search (:func:`rectilinearity_rotation`)
goes coarse to fine: a fixed set of well-spread rotations scored in one matrix
product, a vectorised compass search from the best of them on a face subset,
and a polish on all faces by saddle-free Newton steps on smoothed objectives.
Scores within ``_TIE_RTOL`` (relative) are ties broken by a fixed order, and
the polish converges, so the pose moves by rounding when the shape does.

Conventions as in :mod:`canonforms.retrieval.pose`: the rows of ``R`` are the
new axes in the old coordinates; all rotations are proper.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from canonforms.canon.mesh import as_faces, as_vertices

__all__ = ["SCORERS", "PoseTuning", "projected_area", "rectilinearity", "rectilinearity_rotation"]

#: where the rectilinearity search scores its rotations: "auto" (the device's
#: kernel on the Warp CPU and OpenCL, and on CUDA with ``PoseTuning.device_scorer_on_cuda``;
#: numpy otherwise), "numpy", "device" (the kernel on whatever ``device`` is)
SCORERS = ("auto", "numpy", "device")

# rectilinearity search schedule: the subset compass search stops at this step
# (rad); the polish sharpens the smoothing through these deltas (relative to
# the mean face-normal length), each level's Newton iteration run to convergence
# (at most this many steps).  Sharper levels are ill-conditioned (the smoothed
# objective nearly piecewise linear): a rounding-level change of the shape moves
# their converged rotation by up to about 1e-6, against 1e-10 at 1e-4.
_SUBSET_MIN_STEP = 1e-2
_COARSE_FACES = 512  # faces of the subset that rank the candidates
_NEWTON_DELTAS = (1e-2, 1e-3, 1e-4)
_NEWTON_ITERS = 30
_NEWTON_HALVINGS = 12  # step halvings before a Newton level gives up
_NEWTON_EIG_FLOOR = 1e-3  # Hessian eigenvalues floored at this fraction of the largest (see _saddle_free_step)
_NEWTON_MAX_STEP = 2 * _SUBSET_MIN_STEP  # longest polish step (rad): the compass search left it within its step
# relative score gap below which the search's choices count as ties, broken by a fixed order: far
# above the float32 scores' rounding (about 1e-7), so a rounding-level change of the shape leaves
# every choice, and so the pose, as it was
_TIE_RTOL = 1e-5


def _check(V, F):
    V = as_vertices(V)
    F = as_faces(F, V.shape[0])
    if F.shape[0] == 0:
        raise ValueError("faces must be a non-empty (m, 3) array, got 0 faces")
    return V, F


def _areas(V, F):
    c = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # (m, 3), |c| = 2 A
    return c, 0.5 * np.linalg.norm(c, axis=1)


def projected_area(V, F, R=None) -> np.ndarray | float:
    """Total projected face area on the three coordinate planes after rotating by ``R``.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    R : (3, 3) or (k, 3, 3) float64, optional
        Rotations (identity when omitted).

    Returns
    -------
    P : float or (k,) float64
        ``sum_f A_f (|(R n_f)_x| + |(R n_f)_y| + |(R n_f)_z|)``; between the
        surface area ``A`` (all faces axis-aligned) and ``sqrt(3) A``.
    """
    V, F = _check(V, F)
    c, _ = _areas(V, F)
    return _projected_area(0.5 * c, R)


def _projected_area(N, R):
    if R is None:
        return float(np.abs(N).sum())
    R = np.asarray(R, dtype=np.float64)
    if R.ndim == 2:
        return float(np.abs(N @ R.T).sum())
    k = R.shape[0]
    # (m, 3) x (3, 3k) as three broadcast multiply-adds: BLAS is slow for an
    # inner dimension of 3 (and a batched einsum slower still)
    M = R.reshape(3 * k, 3).T  # (3, 3k)
    P = N[:, 0:1] * M[0]
    P += N[:, 1:2] * M[1]
    P += N[:, 2:3] * M[2]
    return np.abs(P).sum(axis=0).reshape(k, 3).sum(axis=1)


def rectilinearity(V, F, R=None) -> float:
    """Lian-Rosin-Sun rectilinearity of the mesh in the pose ``R`` (1 for a box, 0 at worst).

    ``(sqrt(3) A / P(R) - 1) / (sqrt(3) - 1)`` with ``A`` the surface area and
    ``P`` :func:`projected_area`; the shape's rectilinearity is its maximum over
    rotations (evaluate it at :func:`rectilinearity_rotation`).
    """
    V, F = _check(V, F)
    c, A = _areas(V, F)
    P = _projected_area(0.5 * c, R)
    return float((np.sqrt(3.0) * A.sum() / P - 1.0) / (np.sqrt(3.0) - 1.0))


def _rotvec_matrices(W: np.ndarray) -> np.ndarray:
    """Rodrigues' formula for a stack of rotation vectors ``W (k, 3)`` -> ``(k, 3, 3)``."""
    W = np.asarray(W, dtype=np.float64).reshape(-1, 3)
    th = np.sqrt((W * W).sum(1))
    K = np.zeros((W.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -W[:, 2], W[:, 1], -W[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = W[:, 2], -W[:, 1], W[:, 0]
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    # series below 1e-8 rad: sin(th)/th -> 1, (1 - cos th)/th^2 -> 1/2
    a = np.where(small, 1.0, np.sin(ths) / ths)
    b = np.where(small, 0.5, (1.0 - np.cos(ths)) / ths**2)
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def _rotvec_matrix(w: np.ndarray) -> np.ndarray:
    """Rodrigues' formula: the rotation by angle ``|w|`` about ``w / |w|``, ``(3, 3)``."""
    return _rotvec_matrices(np.asarray(w, dtype=np.float64)[None])[0]


@lru_cache(maxsize=8)
def _spread_rotations(k: int) -> np.ndarray:
    """``k`` deterministic, well-spread rotations ``(k, 3, 3)``: a Super-Fibonacci spiral on the unit quaternions.

    Alexa (2022), "Super-Fibonacci spirals": sample ``i`` is the quaternion
    ``(sqrt(s) sin(a), sqrt(s) cos(a), sqrt(1-s) sin(b), sqrt(1-s) cos(b))``
    with ``s = (i + 1/2) / k``, ``a = 2 pi i / phi``, ``b = 2 pi i / psi``;
    nearly as even as the best known SO(3) grids, and free of any seed.
    """
    phi = np.sqrt(2.0)
    psi = 1.533751168755204288118041
    i = np.arange(k, dtype=np.float64)
    s = (i + 0.5) / k
    r, R = np.sqrt(s), np.sqrt(1.0 - s)
    a, b = 2.0 * np.pi * i / phi, 2.0 * np.pi * i / psi
    w, x, y, z = r * np.sin(a), r * np.cos(a), R * np.sin(b), R * np.cos(b)
    M = np.empty((k, 3, 3))
    M[:, 0, 0] = 1 - 2 * (y * y + z * z)
    M[:, 0, 1] = 2 * (x * y - z * w)
    M[:, 0, 2] = 2 * (x * z + y * w)
    M[:, 1, 0] = 2 * (x * y + z * w)
    M[:, 1, 1] = 1 - 2 * (x * x + z * z)
    M[:, 1, 2] = 2 * (y * z - x * w)
    M[:, 2, 0] = 2 * (x * z - y * w)
    M[:, 2, 1] = 2 * (y * z + x * w)
    M[:, 2, 2] = 1 - 2 * (x * x + y * y)
    M.setflags(write=False)
    return M


@lru_cache(maxsize=1)
def _stencil() -> np.ndarray:
    """The 26 unit directions ``{-1, 0, 1}^3 \\ 0`` (normalised): the pattern-search moves, ``(26, 3)``."""
    D = np.array([d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)], dtype=np.float64)
    D /= np.linalg.norm(D, axis=1, keepdims=True)
    D.setflags(write=False)
    return D


def _scores(N, R):
    """Projected areas ``(k,)`` of the area-weighted normals ``N (m, 3)`` under the rotations ``R (k, 3, 3)``.

    In the dtype of ``N`` (float32 for the searches), summed in float64.  A
    few rotations: one matrix product.  Many: three broadcast multiply-adds
    over blocks of columns, single-threaded, not a BLAS product: a
    multi-threaded BLAS call on this skinny shape slows down several times
    when the cores are busy.
    """
    k = R.shape[0]
    M = R.reshape(3 * k, 3).T.astype(N.dtype)  # (3, 3k)
    if 3 * k <= 48:  # a few rotations (the polish): one small matrix product
        return np.abs(N @ M).sum(axis=0, dtype=np.float64).reshape(k, 3).sum(axis=1)
    out = np.empty(3 * k)
    x, y, z = N[:, 0:1], N[:, 1:2], N[:, 2:3]
    step = max(48, (1 << 18) // max(N.shape[0], 1))  # a block of about 1 MB
    for s in range(0, 3 * k, step):
        Mb = M[:, s : s + step]
        P = x * Mb[0]
        P += y * Mb[1]
        P += z * Mb[2]
        np.abs(P, out=P)
        out[s : s + step] = P.sum(axis=0, dtype=np.float64)
    return out.reshape(k, 3).sum(axis=1)


@dataclass(frozen=True)
class PoseTuning:
    """Where the pose search runs; passed as ``tuning=``, hashable.

    Attributes
    ----------
    device_scorer_on_cuda : bool
        ``scorer="auto"`` on CUDA scores the candidate rotations with the
        device kernel (:class:`canonforms.kernels.pose.ProjectedAreaScorer`)
        instead of numpy. On the Warp CPU and OpenCL ``"auto"`` always uses
        the kernel (faster than numpy's broadcast products there).
    """

    device_scorer_on_cuda: bool = True


def _use_device_scorer(device, scorer: str, tuning: PoseTuning | None = None) -> bool:
    """Whether the rotation scores go to :class:`canonforms.kernels.pose.ProjectedAreaScorer`."""
    if scorer not in SCORERS:
        raise ValueError(f"scorer must be one of {SCORERS}, got {scorer!r}")
    if scorer != "auto":
        return scorer == "device"
    from canonforms.kernels.device import resolve_device

    # the Warp CPU and OpenCL: one pass over the faces, faster than numpy's broadcast products
    dev = resolve_device(device)
    return dev.is_opencl or dev.is_cpu or (PoseTuning() if tuning is None else tuning).device_scorer_on_cuda


def _score_functions(N32, ranges, device, use_device: bool):
    """One ``R (k, 3, 3) -> (k,) float64`` scoring function per face range ``(a, b)`` of ``N32 (m, 3) float32``.

    numpy: :func:`_scores` on ``N32[a:b]``.  Device: ``N32`` is uploaded once
    and every range is scored there, same values up to the float64
    summation order (see :mod:`canonforms.kernels.pose`).
    """
    if not use_device:
        return [lambda R, P=N32[a:b]: _scores(P, R) for a, b in ranges]
    from canonforms.kernels.pose import ProjectedAreaScorer

    sc = ProjectedAreaScorer(N32, device)
    return [lambda R, a=a, b=b: sc.scores(R, a, b) for a, b in ranges]


def _pattern_search(N, R0, step, min_step, max_iter=200, score=None):
    """Vectorised compass search from each rotation of ``R0 (t, 3, 3)`` at once.

    Every iteration scores all 26 stencil moves ``exp(step d) R`` of every
    start in one product; a start moves to its best move when that lowers its
    score by more than ``_TIE_RTOL`` (relative), otherwise its step halves;
    moves within ``_TIE_RTOL`` of the best tie, and the first in stencil order
    wins.  It stops when the step is below ``min_step``.  Derivative-free: the
    objective is piecewise linear.
    ``score`` (``R (k, 3, 3) -> (k,)``, e.g. a device scorer holding ``N``)
    replaces ``_scores(N, R)``.
    """
    if score is None:
        score = lambda R: _scores(N, R)  # noqa: E731
    R = np.array(R0, dtype=np.float64)
    t = R.shape[0]
    f = score(R)
    h = np.full(t, float(step))
    D = _stencil()
    for _ in range(max_iter):
        live = np.nonzero(h >= min_step)[0]
        if live.size == 0:
            break
        moves = _rotvec_matrices((h[live, None, None] * D[None]).reshape(-1, 3)).reshape(live.size, 26, 3, 3)
        cand = moves @ R[live, None]  # (l, 26, 3, 3)
        fc = score(cand.reshape(-1, 3, 3)).reshape(live.size, 26)
        tie = _TIE_RTOL * np.abs(f[live])
        j = np.argmax(fc <= (fc.min(axis=1) + tie)[:, None], axis=1)  # first move tied with the best
        better = fc[np.arange(live.size), j] < f[live] - tie
        mv = live[better]
        R[mv] = cand[better, j[better]]
        f[mv] = fc[better, j[better]]
        h[live[~better]] *= 0.5
    return R, f


def _saddle_free_step(H, g):
    """``-|H|^-1 g`` with the eigenvalues of ``|H|`` floored, the step at most ``_NEWTON_MAX_STEP`` long.

    ``|H| = V diag(max(|lambda_i|, _NEWTON_EIG_FLOOR * max|lambda|)) V^T`` for
    ``H = V diag(lambda) V^T``: a continuous function of ``H`` (unlike
    ``H^-1``, which jumps where an eigenvalue crosses zero, as it does on the
    smoothed objective's kinks), always a descent direction, and the same as
    Newton's step where ``H`` is well positive definite.
    """
    lam, Vh = np.linalg.eigh(H)
    a = np.abs(lam)
    a = np.maximum(a, _NEWTON_EIG_FLOOR * (a.max() or 1.0))
    w = -(Vh @ ((Vh.T @ g) / a))
    n = float(np.sqrt(w @ w))
    return w * (_NEWTON_MAX_STEP / n) if n > _NEWTON_MAX_STEP else w


def _smooth_newton(N, R, deltas, n_iter, tol):
    """Polish ``R`` on all faces: Newton's method on smoothed objectives, sharpened in turn.

    ``|x|`` is replaced by ``sqrt(x^2 + delta^2)`` (``delta`` relative to the
    mean face-normal length), which makes the objective smooth in the
    rotation; for each ``delta`` of the sequence saddle-free Newton steps
    (:func:`_saddle_free_step`) on the rotation vector ``w`` of
    ``exp([w]) R`` (exact gradient and Hessian of the smoothed sum, including
    the rotation's curvature) are taken, each accepted only if the smoothed
    objective drops (else halved), until a step
    is shorter than ``tol`` or ``n_iter`` steps were taken.  The smoothed
    minimiser tends to the true one as ``delta -> 0``; the caller keeps the
    result unless the true objective rose.
    """
    unit = float(np.linalg.norm(N, axis=1).mean()) or 1.0
    eye = np.eye(3)

    def smooth(v, d2):
        return np.sqrt(v * v + d2).sum()

    for delta in deltas:
        d2 = (delta * unit) ** 2
        v = N @ R.T
        fs = smooth(v, d2)
        for _ in range(n_iter):
            q = np.sqrt(v * v + d2)  # (m, 3)
            s = v / q  # d|v_i| / dv_i, smoothed
            h = d2 / q**3  # d2|v_i| / dv_i^2
            # d v_i / d w = rows of -[v]_x, (w x v)_i; the gradient sum_f sum_i s_i (C_i)^T
            # with C_0 = (0, v2, -v1), C_1 = (-v2, 0, v0), C_2 = (v1, -v0, 0) is
            # sum_f v x s, read off S_ab = sum_f v_a s_b (3 x 3 products, no (m, 3) temporaries)
            S = v.T @ s
            g = np.array([S[1, 2] - S[2, 1], S[2, 0] - S[0, 2], S[0, 1] - S[1, 0]])
            # Gauss-Newton part sum h_i C_i^T C_i from Q_ab = sum_f v_a^2 h_b and
            # O_cb = sum_f (v_1 v_2, v_0 v_2, v_0 v_1)_c h_b
            Q = (v * v).T @ h
            O = (v[:, [1, 0, 0]] * v[:, [2, 2, 1]]).T @ h
            H = np.empty((3, 3))
            H[0, 0] = Q[2, 1] + Q[1, 2]
            H[1, 1] = Q[2, 0] + Q[0, 2]
            H[2, 2] = Q[1, 0] + Q[0, 1]
            H[0, 1] = H[1, 0] = -O[2, 2]
            H[0, 2] = H[2, 0] = -O[1, 1]
            H[1, 2] = H[2, 1] = -O[0, 0]
            # curvature of the rotation: d2 (exp(w) v)_i / dw_a dw_b at 0 is
            # (v_a e_ib + v_b e_ia) / 2 - delta_ab v_i
            H += 0.5 * (S + S.T) - np.trace(S) * eye
            w = _saddle_free_step(H, g)
            if not np.all(np.isfinite(w)) or not g @ w < 0:
                break
            moved = False
            for _ in range(_NEWTON_HALVINGS):
                Rn = _rotvec_matrix(w) @ R
                vn = N @ Rn.T
                fn = smooth(vn, d2)
                if fn < fs:
                    moved = True
                    break
                w = 0.5 * w
            if not moved:
                break
            R, v, fs = Rn, vn, fn
            if np.sqrt(w @ w) < tol:
                break
    return R


def rectilinearity_rotation(
    V,
    F,
    *,
    n_samples: int = 512,
    n_starts: int = 8,
    random_state: int | np.random.Generator | None = 0,
    tol: float = 1e-10,
    start=None,
    max_faces: int | None = 1024,
    device=None,
    scorer: str = "auto",
    tuning: PoseTuning | None = None,
) -> np.ndarray:
    """Rotation minimising the projected face area (maximising rectilinearity).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64
    n_samples : int
        Candidate rotations scored in the global stage: a deterministic
        Super-Fibonacci spiral of ``n_samples // 2`` rotations, their mirror
        conjugates (see Notes) and ``start`` itself, all scored in one matrix
        product.
    n_starts : int
        How many of the best candidates are refined together by a vectorised
        compass search (26 moves a step, the step halving from 0.05 to 0.01 rad).
    random_state : int or Generator or None
        Seeds the choice of the face subset (``max_faces``); the candidate
        rotations need no seed.
    tol : float
        The polish on all faces stops a smoothing level once a Newton step is
        shorter than this (radians): the converged pose moves with the shape
        by about this much at most where the shape moves by rounding.
    start : (3, 3) float64, optional
        Reference rotation (identity when omitted): the candidates are
        ``S_i @ start``.  :func:`pose_normalise` passes the PCA rotation, which
        makes the whole search equivariant: rotating the input rotates the
        result with it (exactly, up to rounding).
    max_faces : int or None
        The global stage and the refinement score a seeded random subset of
        this many faces (all faces when ``None`` or fewer); the best refined
        candidate is then polished on all faces.  Only the choice of basin is
        approximate: the returned optimum is of the full objective.
    device : str, optional
        With ``scorer="auto"``: the float32 scoring of many rotations (global
        stage, refinement, ranking on all faces) runs on this device's
        kernel (:class:`canonforms.kernels.pose.ProjectedAreaScorer`, the
        face vectors uploaded once) on the Warp CPU and OpenCL (faster than
        numpy there), and on CUDA with
        ``tuning.device_scorer_on_cuda`` (the default); numpy otherwise.
    scorer : {"auto", "numpy", "device"}
        ``"device"`` forces the kernel on ``device``, ``"numpy"`` forbids it.  Both give the same scores but for the
        float64 summation order (and float32 rounding where numpy scores a
        few rotations by a BLAS product), so the same rotation unless two
        candidates tie to that precision.  The float64 polish stays in numpy.
    tuning : PoseTuning, optional
        Whether ``scorer="auto"`` uses the kernel on CUDA (default: yes).

    Returns
    -------
    R : (3, 3) float64
        Proper rotation.  The objective is invariant under the 24 rotations of
        the octahedron; among the equivalent minimisers the one closest to
        ``start`` (largest ``trace(R start^T)``) is returned, so a shape already
        rectilinear is left as it is when ``start`` is the identity.

    Notes
    -----
    Search, coarse to fine: (1) score the candidates on 512 faces of the
    subset (float32, one batched product); (2) refine the ``n_starts`` best of them at
    once by compass search on the subset; (3) score the refined ones on all
    faces and polish the best there (float64) by Newton's method on smoothed
    objectives ``sum sqrt(x^2 + delta^2)``, ``delta`` shrinking to ``1e-4``
    of the mean normal length, each level iterated until a step is shorter
    than ``tol`` (:func:`_smooth_newton`), kept unless the true objective
    rises by more than a tie.  Every choice of the search treats scores within
    ``1e-5`` (relative) of each other as tied and breaks the tie by a fixed
    order, and the polish converges: so the pose is a continuous function of
    the shape away from genuine ties, and a rounding-level change of the
    vertices moves it by rounding, not to another local minimum.  No scipy
    optimiser and no random restarts: the whole search is deterministic but
    for the face subset's seed.  The
    candidates are used together with their conjugates ``J S_i J`` by
    ``J = diag(1, 1, -1)``: a mirrored shape, whose PCA frame is the
    original's mirrored through ``J``, then sees the same candidates, so a
    shape and its mirror image get mirror-image poses.  Lian, Rosin and Sun
    (2010) maximise the same measure with a different global search; results
    agree when both find the global optimum.  The default 513 candidates are
    about 0.2 rad apart modulo the 24 equivalent rotations, so a basin
    narrower than that can be missed: unlikely for real shapes, not
    impossible.  The objective is piecewise linear with many shallow local
    minima close to the global one.
    """
    from .views import rotation_matrices

    V, F = _check(V, F)
    if n_samples < 1 or n_starts < 1:
        raise ValueError(f"n_samples and n_starts must be >= 1, got {n_samples}, {n_starts}")
    if not tol > 0:
        raise ValueError(f"tol must be > 0, got {tol}")
    use_device = _use_device_scorer(device, scorer, tuning)
    rng = random_state if isinstance(random_state, np.random.Generator) else np.random.default_rng(random_state)
    c, A = _areas(V, F)
    N = 0.5 * c  # (m, 3) area-weighted normals
    R_start = np.eye(3) if start is None else np.asarray(start, dtype=np.float64)
    if R_start.shape != (3, 3) or not np.allclose(R_start @ R_start.T, np.eye(3), atol=1e-8) or np.linalg.det(R_start) < 0:
        raise ValueError(f"start must be a (3, 3) rotation, got {np.asarray(start).tolist()}")
    S = _spread_rotations(max(n_samples // 2, 1))
    J = np.diag([1.0, 1.0, -1.0])
    samples = np.concatenate([np.eye(3)[None], S, J @ S @ J]) @ R_start  # (2 k + 1, 3, 3)
    # global stage and refinement on a fixed subset of the faces (chosen by
    # index, so the search stays equivariant), in float32
    m = N.shape[0]
    # (in random order: its prefixes are random subsets too)
    Ns = N[rng.choice(m, size=min(max_faces or m, m), replace=False)].astype(np.float32)
    # the candidates are ranked on a prefix of that subset, the refinement uses
    # all of it, the refined ones are ranked on all faces: three face ranges of
    # one float32 array (one upload on a device)
    ms = Ns.shape[0]
    score_coarse, score_subset, score_full = _score_functions(
        np.concatenate([Ns, N.astype(np.float32)]),
        [(0, min(_COARSE_FACES, ms)), (0, ms), (ms, ms + m)], device, use_device)
    scores = score_coarse(samples)
    # the n_starts best, refined in candidate order (not score order), so near-tied scores do not reorder them
    best = samples[np.sort(np.argsort(scores, kind="stable")[: min(n_starts, len(samples))])]
    refined, _ = _pattern_search(Ns, best, step=0.05, min_step=_SUBSET_MIN_STEP, score=score_subset)
    full = score_full(refined)
    best_R = refined[int(np.argmax(full <= full.min() * (1.0 + _TIE_RTOL)))]  # first tied with the best
    # polish on all faces (float64); keep it unless the true objective rose by more than a tie
    polished = _smooth_newton(N, best_R, deltas=_NEWTON_DELTAS, n_iter=_NEWTON_ITERS, tol=tol)
    if _scores(N, polished[None])[0] <= _scores(N, best_R[None])[0] * (1.0 + _TIE_RTOL):
        best_R = polished
    # the 24 equivalent minimisers G @ R: pick the one closest to the start
    cands = rotation_matrices() @ best_R
    return cands[int(np.argmax(np.trace(cands @ R_start.T, axis1=1, axis2=2)))]
