"""3D spatial pyramids over 3D SURF features (Redondo-Cabrera et al. 2014; Knopp et al. 2010).

Per shape: normalise (:func:`~canonforms.retrieval.pose.normalise`: surface
centroid at the origin, largest radius 1) and bring into the PCA frame
(:func:`~canonforms.retrieval.pose.pca_rotation`, a proper rotation with the
third-moment sign rule, so a rotated copy lands in the same frame), then 3D
SURF keypoints and 162-D descriptors (:mod:`~canonforms.retrieval.surf3d`).
Each descriptor is quantised to its nearest visual word of a vocabulary of
``n_words`` k-means centres.  The bounding cube ``[-1, 1]^3`` is split
recursively into ``2^3`` sub-cubes: level ``l = 0 .. L`` has ``2^l`` cells a
side, and the pyramid is the concatenation of the per-level word histograms of
the keypoints falling in each cell (``n_words * sum_l 8^l`` bins).

Similarity: the pyramid match kernel of Lazebnik et al. (2006) over the raw
counts,

    k(a, b) = I_L + sum_{l<L} (I_l - I_{l+1}) / 2^(L-l)
            = I_0 / 2^L + sum_{l=1..L} I_l / 2^(L-l+1),

``I_l = sum_bins min(h_a, h_b)`` at level ``l`` (matches first found at a
finer level count more; the second line is the closed form, the one methods.md
sketches as "level l weighted 1/2^(L-l), level 0 1/2^L" with the finest level's
weight written as 1 instead of 1/2).  It is normalised by the self-similarities,
``s(a, b) = k(a, b) / sqrt(k(a, a) k(b, b))``, so that shapes with different
numbers of keypoints compare, ``s(a, a) = 1`` is the maximum
(``k(a, b) <= min(k(a, a), k(b, b))``), and the distance is ``1 - s``.  A shape
without keypoints is at distance 1 from every other shape and 0 from itself.

Vocabulary: k-means of the pooled descriptors of the fitted shapes, every
draw keyed by the descriptors' content (:mod:`~canonforms.retrieval.vocabulary`):
the pool in a canonical order (:func:`~canonforms.retrieval.vocabulary.order_free_rows`),
at most ``max_pool`` of them drawn by content
(:func:`~canonforms.retrieval.vocabulary.content_sample`), and k-means++
seeding as an exponential race over the rows
(:func:`~canonforms.retrieval.vocabulary.content_kmeans`, seed
``random_state``) before ``kmeans_iter`` Lloyd iterations.  So the vocabulary
does not depend on the order of the input meshes, and descriptors that move
by rounding (a canonical form recomputed by another factorisation) leave the
seeding as it was.  ``n_codebooks > 1`` fits that
many vocabularies (seeds ``random_state + i``) and keeps every distance matrix
in ``distance_matrices_`` so that tables can report the mean and spread.

Deviations: Redondo-Cabrera et al. do not state the vocabulary size and
pyramid depth used for the canonical-forms benchmark (parameters here);
Knopp et al.'s features were computed on a volumetric voxelisation, here on
the surface-area grid of the issue; keypoint orientation (``orientation=``) is
a local mass-moment frame rather than Knopp et al.'s dominant Haar direction
(:func:`canonforms.kernels.surf3d.keypoint_frames` says why), and is optional
since the shape is already in its PCA frame.

Few keypoints: where the fitted shapes pool fewer distinct descriptors than
``n_words`` (coarse grids, smooth canonical forms), the vocabulary gets one
word a distinct descriptor (``n_words_``, a ``RuntimeWarning``) rather than
failing; a shape without keypoints is at distance 1 from the others.
"""

from __future__ import annotations

import logging
import time
import warnings
from typing import Sequence

import numpy as np

from canonforms.canon.mesh import Mesh

from .features import check_meshes
from .vocabulary import content_kmeans, content_sample, order_free_rows
from .pose import normalise, pca_rotation
from .surf3d import Surf3DFeatures, Surf3DParams, surf3d_features

__all__ = ["SpatialPyramid3D", "pyramid_weights"]


def pyramid_weights(levels: int) -> np.ndarray:
    """Lazebnik weights ``(L+1,)``: ``1/2^L`` for level 0, ``1/2^(L-l+1)`` for ``l >= 1``; they sum to 1."""
    L = int(levels)
    w = np.array([1.0 / 2 ** (L - l + 1) for l in range(L + 1)])
    w[0] = 1.0 / 2**L
    return w


class SpatialPyramid3D:
    """3D spatial pyramid retrieval over 3D SURF bags of words.

    Parameters
    ----------
    n_words : int
        Vocabulary size (default 200).
    levels : int
        Pyramid depth ``L`` (levels ``0..L``; default 2: 1, 8 and 64 cells).
    params : Surf3DParams
        Detector and descriptor settings (default: Knopp et al.'s layout, a
        256^3 grid, three octaves, a two-voxel first-octave lattice).
    resolution, base_step : int, optional
        Shortcuts overriding ``params.resolution`` and ``params.base_step``.
        The smallest filter is 9 voxels at any grid, so a coarser grid
        detects coarser structure; a one-voxel lattice holds more keypoints.
        Smooth canonical forms give few keypoints at 256^3 / 2 (a median of
        29 a classic-MDS form of the built-in set); ``resolution=96,
        base_step=1``, the benchmark's default, gives 38 and ranks them
        better (docs/perf_spatial_pyramid.md).
    orientation : bool, optional
        Shortcut overriding ``params.orientation``: describe each keypoint in
        its local frame (rotation-invariant descriptors) instead of the axes
        of the pose frame.
    pose : {"pca", "none"}
        Frame the shape is voxelised in (``"none"``: only normalised).
    max_pool : int
        Most descriptors the k-means runs on.
    kmeans_iter : int
        k-means iterations.
    n_codebooks : int
        Vocabularies fitted (seeds ``random_state + i``); the first gives
        :meth:`distances` and :meth:`distance_matrix`, all of them
        ``distance_matrices_``.
    device : str, optional
        Device of the feature pipeline and the matching kernel.
    random_state : int
        Seed of the k-means.
    progress : bool
        Show a tqdm bar over the meshes.

    Attributes
    ----------
    n_words_ : int
        Words of the fitted vocabularies: ``n_words``, or the number of
        distinct descriptors of the fitted shapes where that is smaller (a
        ``RuntimeWarning``, also logged: surfaces give few keypoints at coarse
        grids, and a set of smooth canonical forms may pool fewer descriptors
        than ``n_words``; the framework then still ranks every shape).
    vocabularies_ : list of (n_words_, 162) float32
    features_ : list of Surf3DFeatures
        Of the meshes of the last :meth:`transform` / :meth:`fit`.
    distance_matrices_ : (n_codebooks, N, N) float64
        Set by :meth:`distance_matrix`.
    timings_ : dict
        Per-mesh seconds (lists): ``"pose"``, ``"voxelise"``, ``"integral"``,
        ``"detect"``, ``"describe"``, ``"histogram"``, ``"descriptor"`` (their
        sum); ``"keypoints"`` (counts); for the last matching ``"match"``,
        ``"match_pairs"``, ``"match_per_pair"``.
    """

    def __init__(
        self,
        *,
        n_words: int = 200,
        levels: int = 2,
        params: Surf3DParams | None = None,
        resolution: int | None = None,
        base_step: int | None = None,
        orientation: bool | None = None,
        pose: str = "pca",
        max_pool: int = 50_000,
        kmeans_iter: int = 20,
        n_codebooks: int = 1,
        device=None,
        random_state: int = 0,
        progress: bool = True,
    ):
        if isinstance(n_words, bool) or not isinstance(n_words, (int, np.integer)) or n_words < 1:
            raise ValueError(f"n_words must be a positive int, got {n_words!r}")
        if isinstance(levels, bool) or not isinstance(levels, (int, np.integer)) or not 0 <= levels <= 4:
            raise ValueError(f"levels must be an int in 0..4, got {levels!r}")
        if params is not None and not isinstance(params, Surf3DParams):
            raise ValueError(f"params must be a Surf3DParams, got {type(params).__name__}")
        if pose not in ("pca", "none"):
            raise ValueError(f"pose must be 'pca' or 'none', got {pose!r}")
        if int(n_codebooks) < 1:
            raise ValueError(f"n_codebooks must be >= 1, got {n_codebooks!r}")
        self.n_words = int(n_words)
        self.levels = int(levels)
        import dataclasses

        params = params or Surf3DParams()
        over = {k: int(v) for k, v in (("resolution", resolution), ("base_step", base_step)) if v is not None}
        if orientation is not None:
            over["orientation"] = orientation
        self.params = dataclasses.replace(params, **over) if over else params
        self.pose = pose
        self.max_pool = int(max_pool)
        self.kmeans_iter = int(kmeans_iter)
        self.n_codebooks = int(n_codebooks)
        self.device = device
        self.random_state = int(random_state)
        self.progress = progress
        self.vocabularies_: list[np.ndarray] = []
        self.features_: list[Surf3DFeatures] = []
        self.timings_: dict = {}

    @property
    def n_bins(self) -> int:
        """Bins of one pyramid: ``n_words_ * sum_l 8^l`` (``n_words`` before fitting)."""
        return getattr(self, "n_words_", self.n_words) * sum(8**l for l in range(self.levels + 1))

    # ------------------------------------------------------------------ features
    def _features(self, meshes: list[Mesh]) -> list[Surf3DFeatures]:
        it = meshes
        if self.progress:
            from tqdm.auto import tqdm

            it = tqdm(meshes, desc="3D SURF", leave=False)
        feats, t_pose = [], []
        for i, mesh in enumerate(it):
            t0 = time.perf_counter()
            try:
                m, _, _ = normalise(mesh)
                V = m.V
                if self.pose == "pca":
                    V = V @ pca_rotation(V, m.F).T
            except ValueError as exc:
                raise ValueError(f"meshes[{i}] ({mesh.name or 'unnamed'}): {exc}") from exc
            t_pose.append(time.perf_counter() - t0)
            feats.append(surf3d_features(V, m.F, params=self.params, device=self.device))
        self.features_ = feats
        self.timings_["pose"] = t_pose
        for k in ("voxelise", "integral", "detect", "describe"):
            self.timings_[k] = [f.timings[k] for f in feats]
        self.timings_["keypoints"] = [int(f.points.shape[0]) for f in feats]
        return feats

    def _fit_vocabularies(self, feats) -> None:
        pool = [f.descriptors for f in feats if f.descriptors.shape[0]]
        if not pool:
            raise ValueError("no 3D SURF keypoints were found in any fitted shape")
        X, keys = order_free_rows(np.concatenate(pool), return_keys=True)
        n_distinct = np.unique(X, axis=0).shape[0]
        self.n_words_ = min(self.n_words, n_distinct)
        if self.n_words_ < self.n_words:
            msg = (f"SpatialPyramid3D: {n_distinct} distinct 3D SURF descriptors in the fitted shapes, fewer"
                   f" than n_words={self.n_words}: the vocabulary has {self.n_words_} words")
            warnings.warn(msg, RuntimeWarning, stacklevel=3)
            logging.getLogger(__name__).warning(msg)
        if X.shape[0] > self.max_pool:
            # drawn by content: order-free, and a changed descriptor changes the subsample by at most that row
            idx = content_sample(X, self.max_pool, 0, keys=keys)
            X, keys = X[idx], keys[idx]
        self.vocabularies_ = [
            content_kmeans(X, self.n_words_, self.random_state + c, iterations=self.kmeans_iter,
                           keys=keys).astype(np.float32)
            for c in range(self.n_codebooks)
        ]

    def _pyramids(self, feats, vocab) -> tuple:
        """CSR pyramids ``(indptr, bins, counts)`` and the per-entry level weights."""
        K, L = vocab.shape[0], self.levels
        w = pyramid_weights(L)
        offsets = np.cumsum([0] + [K * 8**l for l in range(L + 1)])
        wn = (vocab.astype(np.float64) ** 2).sum(1)
        indptr, bins, counts, weights = [0], [], [], []
        t_hist = []
        for f in feats:
            t0 = time.perf_counter()
            if f.descriptors.shape[0]:
                words = np.argmin(wn[None] - 2.0 * f.descriptors.astype(np.float64) @ vocab.T.astype(np.float64), 1)
                b = []
                for l in range(L + 1):
                    g = 2**l
                    cell = np.clip(np.floor((f.points + 1.0) * 0.5 * g).astype(np.int64), 0, g - 1)
                    cid = (cell[:, 0] * g + cell[:, 1]) * g + cell[:, 2]
                    b.append(offsets[l] + cid * K + words)
                u, c = np.unique(np.concatenate(b), return_counts=True)
                lev = np.searchsorted(offsets, u, side="right") - 1
                bins.append(u)
                counts.append(c.astype(np.float64))
                weights.append(w[lev])
            indptr.append(indptr[-1] + (bins[-1].size if f.descriptors.shape[0] else 0))
            t_hist.append(time.perf_counter() - t0)
        cat = (lambda xs, dt: np.concatenate(xs).astype(dt) if xs else np.zeros(0, dt))
        return (np.asarray(indptr, np.int64), cat(bins, np.int64), cat(counts, np.float64)), \
            cat(weights, np.float64), t_hist

    def _check_fitted(self):
        if not self.vocabularies_:
            raise ValueError("this SpatialPyramid3D has no vocabulary yet: call fit(meshes) first")

    # --------------------------------------------------------------- public API
    def fit(self, meshes: Sequence[Mesh]) -> "SpatialPyramid3D":
        """Fit the vocabularies on the 3D SURF descriptors of ``meshes``."""
        meshes = check_meshes(meshes)
        self.timings_ = {}
        self._fit_vocabularies(self._features(meshes))
        return self

    def _describe(self, feats):
        out = []
        for c, vocab in enumerate(self.vocabularies_):
            csr, wts, t_hist = self._pyramids(feats, vocab)
            out.append((csr, wts))
            if c == 0:
                self.timings_["histogram"] = t_hist
        parts = ("pose", "voxelise", "integral", "detect", "describe", "histogram")
        self.timings_["descriptor"] = [sum(t) for t in zip(*(self.timings_[k] for k in parts))]
        return out

    def transform(self, meshes: Sequence[Mesh]) -> list:
        """Pyramids of ``meshes``: one entry per vocabulary, ``((indptr, bins, counts), weights)``.

        ``counts`` are raw keypoint counts a bin; ``weights`` the level weight
        of each stored entry (:func:`pyramid_weights`).
        """
        self._check_fitted()
        meshes = check_meshes(meshes)
        self.timings_ = {}
        return self._describe(self._features(meshes))

    def fit_transform(self, meshes: Sequence[Mesh]) -> list:
        """:meth:`fit` then :meth:`transform`, describing each mesh once."""
        meshes = check_meshes(meshes)
        self.timings_ = {}
        feats = self._features(meshes)
        self._fit_vocabularies(feats)
        return self._describe(feats)

    def describe(self, mesh: Mesh):
        """Pyramid of one mesh under the first vocabulary, ``((indptr, bins, counts), weights)``."""
        return self.transform([mesh])[0]

    def _kernel(self, A, B=None) -> np.ndarray:
        from canonforms.kernels import resolve_device
        from canonforms.kernels.histmatch import intersection_matrix, intersection_matrix_host

        (csr_a, w_a) = A
        dev = resolve_device(self.device)
        if dev.is_warp and not dev.is_cpu:
            wa = (csr_a[0], csr_a[1], (csr_a[2] * w_a).astype(np.float32))
            wb = None if B is None else (B[0][0], B[0][1], (B[0][2] * B[1]).astype(np.float32))
            return intersection_matrix(wa, wb, device=dev)
        if B is None:
            return intersection_matrix_host(csr_a, w_a)
        return intersection_matrix_host(csr_a, w_a, B[0], B[1])

    @staticmethod
    def _self_kernel(A) -> np.ndarray:
        (indptr, _, counts), w = A
        rows = np.repeat(np.arange(indptr.size - 1), np.diff(indptr))
        return np.bincount(rows, weights=counts * w, minlength=indptr.size - 1)

    def distances(self, desc_a, desc_b=None, *, codebook: int = 0) -> np.ndarray:
        """Pyramid-match distances ``1 - k(a, b) / sqrt(k(a, a) k(b, b))``.

        Parameters
        ----------
        desc_a, desc_b : output of :meth:`transform`
            ``desc_b`` omitted: within ``desc_a`` (symmetric, zero diagonal).
        codebook : int
            Which vocabulary's pyramids to compare.

        Returns
        -------
        D : (Na, Nb) float64 in ``[0, 1]``
        """
        A = desc_a[codebook]
        B = None if desc_b is None else desc_b[codebook]
        t0 = time.perf_counter()
        Kab = self._kernel(A, B)
        sa = self._self_kernel(A)
        sb = sa if B is None else self._self_kernel(B)
        den = np.sqrt(np.outer(sa, sb))
        with np.errstate(invalid="ignore", divide="ignore"):
            S = np.where(den > 0, Kab / np.where(den > 0, den, 1.0), 0.0)
        D = np.clip(1.0 - S, 0.0, 1.0)
        if B is None:
            np.fill_diagonal(D, 0.0)
            D = 0.5 * (D + D.T)  # exact symmetry (float32 values on the device)
        dt = time.perf_counter() - t0
        pairs = D.shape[0] * D.shape[1]
        self.timings_.update(match=dt, match_pairs=pairs, match_per_pair=dt / max(1, pairs))
        return D

    def distance_matrix(self, meshes: Sequence[Mesh]) -> np.ndarray:
        """All-pairs distances ``(N, N) float64`` under the first vocabulary; fits if not fitted.

        Every vocabulary's matrix is kept in ``distance_matrices_``.
        """
        desc = self.fit_transform(meshes) if not self.vocabularies_ else self.transform(meshes)
        Ds = [self.distances(desc, codebook=c) for c in range(len(self.vocabularies_))]
        self.distance_matrices_ = np.stack(Ds)
        return Ds[0]

    def __repr__(self) -> str:
        return (f"SpatialPyramid3D(n_words={self.n_words}, levels={self.levels}, params={self.params!r},"
                f" pose={self.pose!r}, n_codebooks={self.n_codebooks}, device={self.device!r})")
