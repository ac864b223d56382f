"""Bag-of-features for CM-BOF: SIFT on depth views, a visual codebook, word histograms.

Data: depth images ``(k, res, res) float32`` from
:func:`canonforms.kernels.raster.render_depth` (depth in ``[0, 1]``, 0 nearest
the camera, background 1), SIFT descriptors ``(n, 128) uint8`` per view, a
codebook of ``K`` words ``(K, 128) float32`` and per-view word histograms
``(k, K) float32`` (raw counts).

Lian et al. (2013) ran VLFeat's SIFT keypoint detector and descriptor on the
depth views; here OpenCV's SIFT (``cv2.SIFT_create``, imported lazily) is used
with its parameters exposed.  OpenCV and VLFeat follow Lowe's algorithm but
differ in details (initial upsampling, thresholds' scaling, orientation
histogram smoothing), so the number and exact values of the features differ
from the original's; descriptors are 128-D in both.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from canonforms.canon.mesh import Mesh

from .vocabulary import content_kmeans, content_sample

__all__ = [
    "SIFT_DEFAULTS",
    "depth_to_uint8",
    "sift_descriptors",
    "SiftWorkers",
    "mirror_permutation",
    "mirror_descriptors",
    "Codebook",
    "ViewDescriptors",
    "check_meshes",
    "quantises_on_device",
]

#: OpenCV SIFT parameters (``cv2.SIFT_create`` keywords) used unless overridden.
SIFT_DEFAULTS = {
    "nOctaveLayers": 3,
    "contrastThreshold": 0.04,
    "edgeThreshold": 10.0,
    "sigma": 1.6,
}

_DESCRIPTOR_DIM = 128
_BLOCK = 2048  # descriptors per block in the nearest-word search: the (block, K) float32 scores stay in cache


def depth_to_uint8(depth) -> np.ndarray:
    """Convert depth images to the 8-bit images SIFT runs on.

    Parameters
    ----------
    depth : (k, res, res) or (res, res) float
        Depth in ``[0, 1]``, 0 nearest the camera, background exactly 1.

    Returns
    -------
    images : same shape, uint8
        Inverted so that near is bright: ``round(255 (1 - depth))``, clipped
        to ``[1, 255]`` on the surface; background 0 (black).  The mapping is
        the same for every view and shape (no per-image contrast stretch), so
        equal depths give equal grey levels everywhere.
    """
    D = np.asarray(depth, dtype=np.float32)
    if D.ndim not in (2, 3):
        raise ValueError(f"depth must be (res, res) or (k, res, res), got shape {D.shape}")
    fg = D < 1.0
    img = np.clip(np.rint(255.0 * (1.0 - D)), 1, 255)
    return np.where(fg, img, 0).astype(np.uint8)


def mirror_permutation() -> np.ndarray:
    """Bin permutation taking a SIFT descriptor to the descriptor of the mirrored patch.

    OpenCV's descriptor is a ``4 x 4 x 8`` array (row of the spatial cell in
    the keypoint frame, column, orientation bin), flattened in C order.  A
    left-right mirror of the image maps a keypoint at ``x`` with angle ``a``
    to one at ``W - 1/2 - x`` (OpenCV's half-pixel convention for its doubled
    first octave) with angle ``180 - a``; in the keypoint's own frame that is
    a reflection across its orientation axis: the spatial rows reverse
    (``i -> 3 - i``) and gradient angles relative to the keypoint change sign
    (bin ``k -> -k mod 8``; bins are centred on multiples of 45 degrees).

    Returns
    -------
    perm : (128,) int64
        ``mirror_descriptors(d) == d[..., perm]``; an involution (``perm[perm]``
        is the identity).
    """
    idx = np.arange(_DESCRIPTOR_DIM).reshape(4, 4, 8)
    return idx[::-1][:, :, (-np.arange(8)) % 8].ravel()


def mirror_descriptors(descriptors):
    """SIFT descriptors of the left-right mirrored image, from those of the image.

    Parameters
    ----------
    descriptors : (n, 128) array, or a list of them (one per view)

    Returns
    -------
    mirrored : same type and shapes
        ``d[:, mirror_permutation()]``.

    Notes
    -----
    An approximation of running OpenCV on the mirrored image.  It is exact
    (up to rounding) for keypoints of the first, doubled octave, where
    OpenCV's pyramid is mirror symmetric: on 66 depth views of 256 x 256,
    every first-octave keypoint has a mirrored twin and 99% of their
    descriptors are bit-equal.  From the second octave on, OpenCV keeps every
    other pixel starting at the left edge, so the mirrored image's pyramid
    samples the other phase: only 2-10% of those keypoints have a twin at the
    mirrored position, and the bag of words differs about as much as that of
    a quarter-turned image (SIFT on a pixel grid is neither exactly rotation
    nor mirror invariant).  About a fifth of the keypoints are
    first-octave ones (425 of 2344 on those views).
    """
    perm = mirror_permutation()
    if isinstance(descriptors, (list, tuple)):
        return [np.asarray(d)[:, perm] if np.asarray(d).size else np.asarray(d) for d in descriptors]
    D = _as_descriptors(descriptors)
    return D[:, perm]


def _sift(params: dict, max_features: int | None):
    try:
        import cv2
    except ImportError as exc:  # pragma: no cover - opencv is a hard dependency of the package
        raise ImportError(
            "CM-BOF features need OpenCV: pip install opencv-python-headless"
        ) from exc
    p = dict(SIFT_DEFAULTS)
    unknown = set(params) - set(SIFT_DEFAULTS)
    if unknown:
        raise ValueError(
            f"unknown SIFT parameter(s) {sorted(unknown)}; expected some of {sorted(SIFT_DEFAULTS)}"
        )
    p.update(params)
    return cv2.SIFT_create(nfeatures=int(max_features or 0), **p)


def sift_descriptors(
    depth,
    *,
    max_features: int | None = None,
    mirror: bool = False,
    sift_params: dict | None = None,
    n_jobs: int | None = None,
) -> list[np.ndarray]:
    """SIFT keypoint descriptors of each depth view.

    Parameters
    ----------
    depth : (k, res, res) float
        Depth images (see :func:`depth_to_uint8` for the 8-bit conversion).
    max_features : int, optional
        Keep at most this many features per view, the strongest by detector
        response (``None``: all).
    mirror : bool
        Describe the horizontally mirrored images instead (OpenCV run on the
        mirrored pixels; :func:`mirror_descriptors` derives them from the
        unmirrored descriptors at no cost, see its notes for the difference).
    sift_params : dict, optional
        ``cv2.SIFT_create`` keywords overriding :data:`SIFT_DEFAULTS`.
    n_jobs : int, optional
        Threads describing views in parallel (default: one per CPU core, at
        most one per view); the result does not depend on it.  With more
        than one, OpenCV's own threading is set to 1 for the duration of the
        call (``cv2.setNumThreads``, process-wide) and restored after.

    Returns
    -------
    descriptors : list of k arrays (n_v, 128) uint8
        ``n_v`` may be 0 (a blank or featureless view).  OpenCV's SIFT
        descriptors are integers in ``[0, 255]`` stored as float32, so the
        uint8 copy is lossless.
    """
    imgs = depth_to_uint8(depth)
    if imgs.ndim == 2:
        imgs = imgs[None]
    if n_jobs is None:
        n_jobs = os.cpu_count() or 1
    if not isinstance(n_jobs, bool) and isinstance(n_jobs, (int, np.integer)) and n_jobs > 1:
        n_jobs = max(1, min(int(n_jobs), len(imgs)))  # no more threads than views
    with SiftWorkers(max_features=max_features, sift_params=sift_params, n_jobs=n_jobs) as workers:
        return [f.result()[0] for f in workers.submit(imgs, mirror=mirror, convert=False)]


class SiftWorkers:
    """A pool of threads running OpenCV SIFT on views, shared by many shapes.

    :func:`sift_descriptors` describes one shape's views and waits; CM-BOF
    instead submits each shape's views here and goes on posing and rendering
    the next shape on the GPU while the CPU cores describe the previous ones
    (``CMBOF(pipeline=True)``).  Use as a context manager::

        with SiftWorkers(max_features=200, n_jobs=8) as w:
            futures = w.submit(depth)          # one future a view
            descs = [f.result()[0] for f in futures]

    Each future's result is ``(descriptors (n_v, 128) uint8, thread CPU
    seconds, start, end)`` (``time.perf_counter`` stamps).  With more than one
    thread, OpenCV's own threading is set to 1 while the pool is open
    (process-wide, restored on exit): OpenCV's pool (as many threads as
    cores, busy-waiting between jobs) would otherwise run inside every worker
    and oversubscribe the cores.  ``n_jobs=1`` runs every view at submission,
    in the caller's thread (futures already done).
    """

    def __init__(self, *, max_features: int | None = None, sift_params: dict | None = None,
                 n_jobs: int | None = None):
        if max_features is not None and int(max_features) < 1:
            raise ValueError(f"max_features must be >= 1 or None, got {max_features}")
        self.max_features = None if max_features is None else int(max_features)
        self.params = dict(sift_params or {})
        _sift(self.params, self.max_features)  # validate the parameters (and OpenCV) once, up front
        if n_jobs is None:
            n_jobs = os.cpu_count() or 1
        if isinstance(n_jobs, bool) or int(n_jobs) < 1:
            raise ValueError(f"n_jobs must be a positive int or None, got {n_jobs!r}")
        self.n_jobs = int(n_jobs)
        self._local = threading.local()
        self._pool = None
        self._prev_threads = None

    def __enter__(self) -> "SiftWorkers":
        if self.n_jobs > 1:
            import cv2
            from concurrent.futures import ThreadPoolExecutor

            self._prev_threads = cv2.getNumThreads()
            cv2.setNumThreads(1)
            self._pool = ThreadPoolExecutor(max_workers=self.n_jobs, thread_name_prefix="sift")
        return self

    def __exit__(self, *exc):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=exc[0] is not None)
            self._pool = None
            import cv2

            cv2.setNumThreads(self._prev_threads)
        return False

    def _one(self, im, mirror):
        t0, c0 = time.perf_counter(), time.thread_time()
        # a detector per thread: OpenCV releases the GIL inside detectAndCompute
        sift = getattr(self._local, "sift", None)
        if sift is None:
            sift = self._local.sift = _sift(self.params, self.max_features)
        d = _describe(sift, im[:, ::-1] if mirror else im, self.max_features)
        return d, time.thread_time() - c0, t0, time.perf_counter()

    def submit(self, depth, *, mirror: bool = False, convert: bool = True) -> list:
        """One future per view of ``depth (k, res, res)`` (float depth, or uint8 with ``convert=False``)."""
        from concurrent.futures import Future

        imgs = depth_to_uint8(depth) if convert else np.asarray(depth)
        if imgs.ndim == 2:
            imgs = imgs[None]
        if self._pool is not None:
            return [self._pool.submit(self._one, im, mirror) for im in imgs]
        out = []
        for im in imgs:
            f = Future()
            f.set_result(self._one(im, mirror))
            out.append(f)
        return out


def _describe(sift, im, max_features):
    im = np.ascontiguousarray(im)
    empty = np.zeros((0, _DESCRIPTOR_DIM), np.uint8)
    if not im.any():
        return empty
    kp, des = sift.detectAndCompute(im, None)
    if des is None or len(kp) == 0:
        return empty
    if max_features is not None and len(kp) > max_features:
        # OpenCV's retainBest may keep ties beyond nfeatures; cut exactly
        order = np.argsort([-k.response for k in kp], kind="stable")[: int(max_features)]
        des = des[np.sort(order)]
    return np.clip(np.rint(des), 0, 255).astype(np.uint8)


def _as_descriptors(X, name="descriptors") -> np.ndarray:
    X = np.asarray(X)
    if X.ndim != 2 or X.shape[1] != _DESCRIPTOR_DIM:
        raise ValueError(f"{name} must be (n, {_DESCRIPTOR_DIM}), got shape {X.shape}")
    if X.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be numeric, got dtype {X.dtype}")
    return X


@dataclass(frozen=True, eq=False)
class Codebook:
    """A visual vocabulary: ``words (K, 128) float32``.

    Build one with :meth:`fit`; :meth:`histograms` turns each view's
    descriptors into word counts.
    """

    words: np.ndarray
    method: str = "given"

    def __post_init__(self):
        W = np.ascontiguousarray(_as_descriptors(self.words, "words"), dtype=np.float32)
        if W.shape[0] == 0:
            raise ValueError("a codebook needs at least one word, got 0")
        if not np.all(np.isfinite(W)):
            raise ValueError("codebook words contain NaN or inf")
        W.setflags(write=False)
        object.__setattr__(self, "words", W)
        # |w|^2, exact in float32 for integer-valued words (sums < 2^24)
        object.__setattr__(self, "_wnorm", (W.astype(np.float64) ** 2).sum(1).astype(np.float32))

    @property
    def n_words(self) -> int:
        return int(self.words.shape[0])

    @classmethod
    def fit(
        cls,
        descriptors,
        n_words: int = 1500,
        method: str = "random",
        random_state=0,
        *,
        max_iter: int = 100,
        keys=None,
    ) -> "Codebook":
        """Build a codebook from pooled descriptors.

        Parameters
        ----------
        descriptors : (M, 128) array
        n_words : int
            Vocabulary size ``K``.
        method : {"random", "kmeans"}
            ``"random"``: ``K`` rows drawn uniformly without
            replacement, as in Pickup et al.'s public code (drawn by content,
            :func:`~canonforms.retrieval.vocabulary.content_sample`: a changed descriptor changes the codebook
            by at most that row).  ``"kmeans"``:
            cluster centres of mini-batch k-means (scikit-learn's
            ``MiniBatchKMeans``, an optional dependency: the ``test``/``bench``
            extras; without it :func:`~canonforms.retrieval.vocabulary.content_kmeans`), the usual choice
            (Lian et al. trained k-means on a separate set).
        random_state : int or None
            Seed; the same seed and input give the same codebook.
        max_iter : int
            k-means iterations.
        keys : (M,) uint64, optional
            The descriptors' :func:`~canonforms.retrieval.vocabulary.row_keys`, if
            already computed (``order_free_rows(..., return_keys=True)``): the
            content draws then skip hashing the pool again.  Same codebook.

        Raises
        ------
        ValueError
            Unknown method, or fewer descriptors than words.
        """
        X = _as_descriptors(descriptors)
        n_words = int(n_words)
        if n_words < 1:
            raise ValueError(f"n_words must be >= 1, got {n_words}")
        if X.shape[0] < n_words:
            raise ValueError(
                f"cannot build {n_words} words from {X.shape[0]} descriptors; "
                "lower n_words or add shapes"
            )
        rng = np.random.default_rng(random_state)
        if method == "random":
            idx = content_sample(X, n_words, int(rng.integers(2**63 - 1)), keys=keys)
            return cls(X[idx].astype(np.float32), method="random")
        if method == "kmeans":
            Xf = X.astype(np.float32)
            try:
                from sklearn.cluster import MiniBatchKMeans
            except ImportError:
                centres = content_kmeans(Xf, n_words, int(rng.integers(2**63 - 1)), iterations=max_iter, keys=keys)
                return cls(centres.astype(np.float32), method="kmeans")
            seed = int(rng.integers(2**31 - 1))
            km = MiniBatchKMeans(
                n_clusters=n_words, random_state=seed, n_init=3, max_iter=max_iter,
                batch_size=max(1024, 4 * n_words),
            )
            km.fit(Xf)
            return cls(km.cluster_centers_.astype(np.float32), method="kmeans")
        raise ValueError(f"codebook method must be 'random' or 'kmeans', got {method!r}")

    def assign(self, descriptors, *, device=None) -> np.ndarray:
        """Nearest word (Euclidean) of each descriptor, ``(M,) int64``.

        On the host (``device`` the CPU or an OpenCL device; None: the default
        device, :func:`quantises_on_device`): one blocked
        float32 matrix product for all descriptors (all views of a shape at
        once, from :meth:`histograms`), ``argmin_k |w_k|^2 - 2 x . w_k``:
        exact for integer descriptors and integer words (the random codebook),
        since every partial sum is an integer below 2^24; ties go to the lower
        word index.  For k-means centres it agrees with a float64 search up to
        near-ties at float32 resolution.  On a Warp GPU
        (:func:`~canonforms.kernels.wordassign.nearest_words`): the same words
        for integer words, the same tie rule, and near-ties of k-means centres
        may fall the other way.
        """
        X = _as_descriptors(descriptors)
        if quantises_on_device(device):
            from canonforms.kernels.wordassign import nearest_words

            return nearest_words(X, self.words, device=device)
        out = np.empty(X.shape[0], np.int64)
        WT = self.words.T
        for s in range(0, X.shape[0], _BLOCK):
            d = X[s : s + _BLOCK].astype(np.float32) @ WT  # (b, K), float32 BLAS
            # in place: no further (b, K) temporaries
            d *= -2.0
            d += self._wnorm
            out[s : s + _BLOCK] = d.argmin(axis=1)
        return out

    def histograms(self, descriptors_per_view: Sequence[np.ndarray], *, device=None) -> np.ndarray:
        """Word-count histogram of each view.

        Parameters
        ----------
        descriptors_per_view : sequence of k arrays (n_v, 128)
            Views without features give an all-zero row.
        device : str, optional
            Where the words are searched (:meth:`assign`).

        Returns
        -------
        H : (k, K) float32
            ``H[v, j]`` = number of view ``v``'s descriptors whose nearest
            word is ``j`` (raw counts, not normalised: the view distance
            divides by the larger total).
        """
        views = list(descriptors_per_view)
        X, view_of = _stack_views(views)
        shape = (len(views), self.n_words)
        if X is None:
            return np.zeros(shape, np.float32)
        return _counts(self.assign(X, device=device), view_of, shape)


def _stack_views(views):
    """``(X, view_of)``: the checked views' descriptors stacked, and each row's view index.

    ``X`` is None when no view has a descriptor.
    """
    views = [np.asarray(v) for v in views]
    for i, v in enumerate(views):
        if v.size and (v.ndim != 2 or v.shape[1] != _DESCRIPTOR_DIM):
            raise ValueError(f"view {i} descriptors must be (n, {_DESCRIPTOR_DIM}), got {v.shape}")
    sizes = np.array([v.shape[0] if v.size else 0 for v in views], dtype=np.int64)
    view_of = np.repeat(np.arange(len(views)), sizes)
    if sizes.sum() == 0:
        return None, view_of
    return np.concatenate([v for v, n in zip(views, sizes) if n]), view_of


def _counts(words, view_of, shape) -> np.ndarray:
    """``(..., K) float32`` word counts from each descriptor's word and flat view index."""
    K = shape[-1]
    return np.bincount(view_of * K + words, minlength=int(np.prod(shape))).reshape(shape).astype(np.float32)


def quantises_on_device(device) -> bool:
    """Whether :meth:`Codebook.assign` searches the words on ``device`` (None: the default device).

    True for a Warp GPU; the Warp CPU and OpenCL devices quantise with the host BLAS.
    """
    from canonforms.kernels import resolve_device

    dev = resolve_device(device)
    return dev.is_warp and not dev.is_cpu


class ViewDescriptors:
    """The descriptors of every view of several shapes, quantised on one codebook after another.

    ``ViewDescriptors(feats, device).histograms(codebook)`` is
    ``np.stack([codebook.histograms(views, device=device) for views in feats])``
    (the same counts): the views are stacked once, and on a Warp GPU
    (:func:`quantises_on_device`) uploaded once
    (:class:`~canonforms.kernels.wordassign.WordSearch`) and searched for
    every codebook in one launch.

    Parameters
    ----------
    feats : sequence of N sequences of V arrays (n_v, 128)
        Per shape, per view descriptors (every shape the same ``V``).
    device : str, optional
    """

    def __init__(self, feats, device=None):
        feats = [list(views) for views in feats]
        V = {len(views) for views in feats}
        if len(V) > 1:
            raise ValueError(f"every shape needs the same number of views, got {sorted(V)}")
        self.shape = (len(feats), V.pop() if V else 0)
        self._X, self._view_of = _stack_views([v for views in feats for v in views])
        self._search = None
        if self._X is not None and quantises_on_device(device):
            from canonforms.kernels.wordassign import WordSearch

            self._search = WordSearch(self._X, device)

    def histograms(self, codebook: "Codebook") -> np.ndarray:
        """``(N, V, K) float32`` word counts of every shape's views on ``codebook``."""
        shape = (*self.shape, codebook.n_words)
        if self._X is None:
            return np.zeros(shape, np.float32)
        words = codebook.assign(self._X) if self._search is None else self._search.nearest(codebook.words)
        return _counts(words, self._view_of, shape)


def check_meshes(meshes) -> list[Mesh]:
    """The input of a framework's fit / transform: a non-empty sequence of canonforms Mesh."""
    if isinstance(meshes, Mesh):
        raise ValueError("meshes must be a sequence of Mesh, got a single Mesh (wrap it in a list)")
    if not isinstance(meshes, Sequence) or isinstance(meshes, (str, bytes)):
        raise ValueError(f"meshes must be a sequence of canonforms Mesh, got {type(meshes).__name__}")
    meshes = list(meshes)
    if not meshes:
        raise ValueError("meshes is empty: need at least one Mesh")
    for i, m in enumerate(meshes):
        if not isinstance(m, Mesh):
            raise ValueError(f"meshes[{i}] must be a canonforms Mesh, got {type(m).__name__}")
    return meshes
