"""CM-BOF: view-based 3D shape retrieval by Clock Matching of Bags of Features (Lian et al. 2013).

Per shape: normalise and pose-normalise (:mod:`~canonforms.retrieval.pose`),
render 66 orthographic depth views (:mod:`~canonforms.retrieval.views`,
:func:`canonforms.kernels.raster.render_depth`), describe each view by
OpenCV SIFT features quantised on a visual codebook
(:mod:`~canonforms.retrieval.features`): the descriptor is ``H (66, K)``, one
word histogram per view.  Between two shapes: clock matching
(:func:`canonforms.kernels.clockmatch.clock_match`), the minimum over the 24
rotations of the octahedron of the summed view distances
``1 - sum_k min(h1_k, h2_k) / max(sum h1, sum h2)``.

    from canonforms.retrieval import CMBOF
    D = CMBOF(device="cuda").distance_matrix(meshes)        # (N, N)
    cm = CMBOF().fit(train); Hq = cm.transform(queries)
    D_q = cm.distances(Hq, cm.transform(train))             # (n_q, N)

Mirror-aware matching (``symmetries=48``)
-----------------------------------------
Canonical forms are defined only up to a mirror image.  A reflection of the
shape maps view directions onto view directions (the 24 reflections of the
octahedral group) but also mirrors each image, and SIFT is not mirror
invariant; so with ``symmetries=48`` every view is described twice, as
rendered and mirrored left-right, and the descriptor is ``H (132, K)`` (views
``66..131`` are the mirrored images of views ``0..65``).  OpenCV is run on
the mirrored pixels.  A SIFT descriptor of a mirrored patch is a fixed
permutation of the original's 128 bins, but OpenCV's image pyramid is not
mirror symmetric beyond its first octave (it keeps every other pixel from the
left edge, so the mirrored image's coarser octaves sample the other phase):
``mirror_features="permute"`` derives the mirrored views' descriptors from
the rendered ones at no cost, exact for first-octave features only; beyond
it the permuted histograms differ from the recomputed ones about as much as
those of a quarter-turned image do (``docs/performance.md``).
The distance is

    D48[a, b] = min(D24[a, b], min over reflections p of (M_p[a, b] + M'_p[a, b]) / 2),
    M_p[a, b]  = sum_v dist(H[a, v], Hmirror[b, perm_p[v]]),
    M'_p[a, b] = the same with the mirrored images on a's side,

so ``D48 <= D24`` exactly, both are symmetric, and a mirrored shape is at
distance about 0 from its original under ``D48`` only.  The two-sided mean
is what makes ``D48`` symmetric; it is one clock-matching launch over the
132 views.

Deviations from Lian et al. (2013): OpenCV SIFT instead of VLFeat (feature
counts and values differ); PCA is continuous (area-weighted) PCA; the
codebook is drawn at random (Pickup et al.'s public code) unless
``codebook="kmeans"``; view image frames are chosen symmetric under the
octahedral group (see :func:`~canonforms.retrieval.views.view_frames`), which
changes nothing in theory (SIFT is rotation invariant) and removes pixel
resampling noise between equivalent poses.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np

from canonforms.canon.mesh import Mesh

from .features import Codebook, ViewDescriptors, check_meshes, mirror_descriptors, quantises_on_device
from .vocabulary import order_free_rows
from .pose import POSE_METHODS, Pose, pose_normalise
from .views import N_VIEWS, rotation_permutations, symmetry_permutations, view_directions, view_frames

__all__ = ["CMBOF", "mirror_permutations"]

#: meshes whose views may wait for the SIFT pool while the next one is posed and rendered
_WINDOW = 2


def mirror_permutations() -> np.ndarray:
    """Reflection correspondences over the 132 views of a 48-symmetry descriptor.

    Returns
    -------
    perms : (24, 132) int32
        Row ``p`` sends rendered view ``v < 66`` to mirrored view ``66 + pi_p[v]``
        and mirrored view ``66 + v`` to rendered view ``pi_p[v]``, with
        ``pi_p = symmetry_permutations()[24 + p]``.
    """
    refl = symmetry_permutations()[24:].astype(np.int32)
    return np.ascontiguousarray(np.concatenate([N_VIEWS + refl, refl], axis=1))


class CMBOF:
    """Clock Matching + Bag-of-Features retrieval (Lian et al. 2013).

    Parameters
    ----------
    resolution : int
        Side of each depth view (the paper: 256).
    n_words : int
        Codebook size ``K`` (Pickup et al.: 1500).
    codebook : {"random", "kmeans"}
        How the codebook is built from the fitted shapes' descriptors
        (:meth:`Codebook.fit <canonforms.retrieval.features.Codebook.fit>`).
    symmetries : {24, 48}
        Clock matching over the rotations only (the paper), or also the
        reflections (mirror-aware; doubles the SIFT work unless
        ``mirror_features="permute"``, see the module notes).
    pose : {"auto", "pca", "rectilinearity"}
        Pose normalisation (:func:`~canonforms.retrieval.pose.pose_normalise`);
        ``"auto"`` picks per shape as the original does.
    pose_resolution : int
        Image side for the pose-selection coverage test.
    max_features_per_view : int or None
        Strongest SIFT features kept per view.
    sift_params : dict, optional
        ``cv2.SIFT_create`` keywords
        (:data:`~canonforms.retrieval.features.SIFT_DEFAULTS`).
    device : str, optional
        Device of the renderer, the clock-matching kernel and, on a Warp GPU,
        the nearest-word search (:func:`~canonforms.retrieval.features.quantises_on_device`).
    random_state : int
        Seeds the codebook and the rectilinearity restarts.  The codebook is
        drawn from the pooled descriptors in a canonical order
        (:func:`~canonforms.retrieval.vocabulary.order_free_rows`), so it does
        not depend on the order of the fitted meshes.
    progress : bool
        Show tqdm progress bars.
    n_jobs : int, optional
        SIFT threads (default: the CPU cores).
    mirror_features : {"recompute", "permute"}
        How ``symmetries=48`` describes the mirrored views.  ``"recompute"``
        (default) runs OpenCV SIFT again on the mirrored images.
        ``"permute"`` mirrors each rendered view's descriptors by the fixed
        permutation of their 128 bins
        (:func:`~canonforms.retrieval.features.mirror_descriptors`), which
        halves the SIFT time but is an approximation: OpenCV's pyramid is
        mirror symmetric only in its first (doubled) octave, so only those
        features (about a fifth) are reproduced exactly; the others differ
        as much as a quarter-turned image's do, and a mirrored copy is then no
        longer at distance about 0 (see the module notes).
    n_codebooks : int
        Codebooks fitted, with seeds ``random_state + i`` (the first is
        ``random_state`` itself, the default behaviour).  :meth:`distance_matrix`
        keeps every codebook's matrix in ``distance_matrices_`` so that a table
        can report the mean and spread over codebooks; :meth:`transform` and
        :meth:`distances` use the first.

    Attributes
    ----------
    codebook_ : Codebook
        Set by :meth:`fit` (the first of ``codebooks_``).
    codebooks_ : list of Codebook
        All ``n_codebooks`` codebooks.
    distance_matrices_ : (n_codebooks, N, N) float64
        Set by :meth:`distance_matrix`.
    poses_ : list of Pose
        Poses of the shapes of the last :meth:`transform` / :meth:`fit`.
    timings_ : dict
        Per-mesh seconds (lists, one entry per mesh of the last call):
        ``"pose"``, ``"render"`` (the views on ``device``, back on the host as 8-bit images), ``"sift"`` (rendered views), ``"sift_mirror"``
        (mirrored views: the bin permutation, or the second SIFT run with
        ``"recompute"``; 0 unless ``symmetries=48``), ``"histogram"`` (all
        views; on a Warp GPU every mesh's views are quantised in one device
        search, and each mesh gets an equal share of it), ``"descriptor"`` (their sum), and ``"cpu_<stage>"``: the
        process CPU seconds of each stage (all threads); and for the last matching: ``"match"`` (total seconds),
        ``"match_pairs"`` (number of ordered pairs) and ``"match_per_pair"``.
        With ``pipeline`` a mesh's ``"sift"`` runs from the submission of its
        views to the last one done, overlapping the next meshes' pose and
        render; ``"features_wall"`` (seconds, whole call) and
        ``"descriptor_throughput"`` (wall seconds a mesh including the
        histograms) are the batch figures; ``"cpu_pose"`` and
        ``"cpu_render"`` then also count the SIFT threads running meanwhile
        (``pipeline=False`` gives each stage's own CPU time).
    """

    def __init__(
        self,
        *,
        resolution: int = 256,
        n_words: int = 1500,
        codebook: str = "random",
        symmetries: int = 24,
        pose: str = "auto",
        pose_resolution: int = 64,
        max_features_per_view: int | None = 200,
        sift_params: dict | None = None,
        device=None,
        random_state: int = 0,
        progress: bool = True,
        n_jobs: int | None = None,
        mirror_features: str = "recompute",
        pipeline: bool = True,
        n_codebooks: int = 1,
    ):
        if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 16:
            raise ValueError(f"resolution must be an int >= 16, got {resolution!r}")
        if isinstance(n_words, bool) or not isinstance(n_words, (int, np.integer)) or n_words < 1:
            raise ValueError(f"n_words must be a positive int, got {n_words!r}")
        if codebook not in ("random", "kmeans"):
            raise ValueError(f"codebook must be 'random' or 'kmeans', got {codebook!r}")
        if symmetries not in (24, 48):
            raise ValueError(f"symmetries must be 24 or 48, got {symmetries!r}")
        if pose not in POSE_METHODS:
            raise ValueError(f"pose must be one of {POSE_METHODS}, got {pose!r}")
        if mirror_features not in ("permute", "recompute"):
            raise ValueError(f"mirror_features must be 'permute' or 'recompute', got {mirror_features!r}")
        if max_features_per_view is not None and int(max_features_per_view) < 1:
            raise ValueError(f"max_features_per_view must be >= 1 or None, got {max_features_per_view!r}")
        self.resolution = int(resolution)
        self.n_words = int(n_words)
        self.codebook = codebook
        self.symmetries = int(symmetries)
        self.pose = pose
        self.pose_resolution = int(pose_resolution)
        self.max_features_per_view = max_features_per_view
        self.sift_params = dict(sift_params or {})
        self.device = device
        self.random_state = random_state
        self.progress = progress
        self.n_jobs = n_jobs
        self.mirror_features = mirror_features
        self.pipeline = bool(pipeline)
        if isinstance(n_codebooks, bool) or not isinstance(n_codebooks, (int, np.integer)) or n_codebooks < 1:
            raise ValueError(f"n_codebooks must be a positive int, got {n_codebooks!r}")
        if n_codebooks > 1 and random_state is None:
            raise ValueError("n_codebooks > 1 needs an integer random_state (the codebooks use seeds"
                             " random_state + i)")
        self.n_codebooks = int(n_codebooks)
        self.codebooks_: list[Codebook] = []
        self.codebook_: Codebook | None = None
        self.poses_: list[Pose] = []
        self.timings_: dict = {}

    # ------------------------------------------------------------------ helpers
    @property
    def n_descriptor_views(self) -> int:
        """Rows of a descriptor: 66, or 132 with ``symmetries=48`` (rendered + mirrored views)."""
        return N_VIEWS * (2 if self.symmetries == 48 else 1)

    def _bar(self, it, desc, total):
        if not self.progress:
            return it
        from tqdm.auto import tqdm

        return tqdm(it, desc=desc, total=total, leave=False)

    def _features(self, meshes: list[Mesh]) -> list[list[np.ndarray]]:
        """Pose, render and SIFT every mesh: per mesh a list of 66 (or 132) descriptor arrays.

        Pose and rendering run in this thread (the renderer on ``device``);
        each mesh's views go to a pool of SIFT threads.  With ``pipeline``
        the next meshes are posed and rendered while the pool describes the
        previous ones (at most ``_WINDOW`` meshes' images waiting), so on a
        GPU machine the CPU cores and the GPU work at the same time; the
        features do not depend on it.
        """
        from collections import deque

        from canonforms.kernels.raster import render_depth

        from .features import SiftWorkers

        dirs, up = view_directions(), view_frames()[:, 1]
        n = len(meshes)
        tim = {k: [0.0] * n for k in ("pose", "render", "sift", "sift_mirror")}
        cpu = {"cpu_" + k: [0.0] * n for k in tim}
        feats: list = [None] * n
        poses: list = [None] * n
        permute = self.symmetries == 48 and self.mirror_features == "permute"
        recompute = self.symmetries == 48 and not permute
        pending: deque = deque()

        def collect(i, futs, mfuts, t_sub):
            for key, fs in (("sift", futs), ("sift_mirror", mfuts)):
                if not fs:
                    continue
                res = [f.result() for f in fs]
                # wall: from submission to the last view done (waiting in the pool included)
                tim[key][i] = max(r[3] for r in res) - (t_sub if key == "sift" else min(r[2] for r in res))
                cpu["cpu_" + key][i] = sum(r[1] for r in res)
                if key == "sift":
                    feats[i] = [r[0] for r in res]
                else:
                    feats[i] += [r[0] for r in res]
            if permute:
                t0, c0 = time.perf_counter(), time.process_time()
                feats[i] += mirror_descriptors(feats[i])
                tim["sift_mirror"][i] = time.perf_counter() - t0
                cpu["cpu_sift_mirror"][i] = time.process_time() - c0

        t_start = time.perf_counter()
        with SiftWorkers(max_features=self.max_features_per_view, sift_params=self.sift_params,
                         n_jobs=self.n_jobs) as workers:
            for i, mesh in enumerate(self._bar(meshes, "CM-BOF views", n)):
                c0 = time.process_time()
                t0 = time.perf_counter()
                try:
                    posed, poses[i] = pose_normalise(
                        mesh, method=self.pose, resolution=self.pose_resolution,
                        device=self.device, random_state=self.random_state,
                    )
                except ValueError as exc:
                    # say which of the meshes it was
                    raise ValueError(f"meshes[{i}] ({mesh.name or 'unnamed'}): {exc}") from exc
                t1, c1 = time.perf_counter(), time.process_time()
                # the 8-bit images are made on the device: a quarter of the bytes come back
                imgs = render_depth(posed.V, posed.F, dirs, resolution=self.resolution, device=self.device, up=up,
                                    as_uint8=True)
                t2, c2 = time.perf_counter(), time.process_time()
                tim["pose"][i], tim["render"][i] = t1 - t0, t2 - t1
                cpu["cpu_pose"][i], cpu["cpu_render"][i] = c1 - c0, c2 - c1
                futs = workers.submit(imgs, convert=False)
                mfuts = workers.submit(imgs, mirror=True, convert=False) if recompute else []
                pending.append((i, futs, mfuts, t2))
                while len(pending) > (_WINDOW if self.pipeline else 0):
                    collect(*pending.popleft())
            while pending:
                collect(*pending.popleft())
        self.poses_ = poses
        self.timings_.update(tim, **cpu)
        self.timings_["features_wall"] = time.perf_counter() - t_start
        return feats

    def _fit_codebook(self, feats: list[list[np.ndarray]]) -> None:
        # rendered views only: the codebook is then the same for 24 and 48
        # symmetries, which keeps D48 <= D24 exact
        pool = [v for views in feats for v in views[:N_VIEWS] if v.shape[0]]
        if not pool:
            raise ValueError("no SIFT features were found in any view of the fitted shapes")
        # canonical order: the codebook must not depend on the order of the input meshes
        X, keys = order_free_rows(np.concatenate(pool), return_keys=True)
        self.codebooks_ = [
            Codebook.fit(X, n_words=self.n_words, method=self.codebook,
                         random_state=self.random_state if c == 0 else int(self.random_state) + c, keys=keys)
            for c in range(self.n_codebooks)
        ]
        self.codebook_ = self.codebooks_[0]
        self.n_fit_descriptors_ = int(X.shape[0])

    def _view_descriptors(self, feats):
        """The stacked views for the device word search, or None where the host quantises mesh by mesh."""
        return ViewDescriptors(feats, self.device) if quantises_on_device(self.device) else None

    def _histograms(self, feats, stacked=None) -> np.ndarray:
        if stacked is not None:
            # every mesh's views in one device search: each mesh is charged an equal share
            t0, c0 = time.perf_counter(), time.process_time()
            H = stacked.histograms(self.codebook_)
            n = max(1, len(feats))
            t_hist = [(time.perf_counter() - t0) / n] * len(feats)
            c_hist = [(time.process_time() - c0) / n] * len(feats)
        else:
            H = np.zeros((len(feats), self.n_descriptor_views, self.codebook_.n_words), np.float32)
            t_hist, c_hist = [], []
            for i, views in enumerate(feats):
                t0, c0 = time.perf_counter(), time.process_time()
                H[i] = self.codebook_.histograms(views)
                t_hist.append(time.perf_counter() - t0)
                c_hist.append(time.process_time() - c0)
        self.timings_["histogram"] = t_hist
        self.timings_["cpu_histogram"] = c_hist
        parts = ("pose", "render", "sift", "sift_mirror")
        self.timings_["descriptor"] = [sum(t) for t in zip(*(self.timings_[k] for k in parts), t_hist)]
        self.timings_["cpu_descriptor"] = [
            sum(t) for t in zip(*(self.timings_["cpu_" + k] for k in parts), c_hist)
        ]
        # throughput: wall seconds a mesh over the whole call (pipelined stages overlap)
        self.timings_["descriptor_throughput"] = (
            self.timings_.get("features_wall", 0.0) + sum(t_hist)) / max(1, len(feats))
        return H

    def _check_fitted(self):
        if self.codebook_ is None:
            raise ValueError("this CMBOF has no codebook yet: call fit(meshes) first")

    # --------------------------------------------------------------- public API
    def fit(self, meshes: Sequence[Mesh]) -> "CMBOF":
        """Build the codebook from the SIFT descriptors of ``meshes`` (all their rendered views)."""
        meshes = check_meshes(meshes)
        self.timings_ = {}
        self._fit_codebook(self._features(meshes))
        return self

    def transform(self, meshes: Sequence[Mesh]) -> np.ndarray:
        """Descriptors of ``meshes`` on the fitted codebook.

        Returns
        -------
        H : (N, 66, K) float32, or (N, 132, K) with ``symmetries=48``
            Word counts per view (rows 66.. are the mirrored images).
        """
        self._check_fitted()
        meshes = check_meshes(meshes)
        self.timings_ = {}
        feats = self._features(meshes)
        return self._histograms(feats, self._view_descriptors(feats))

    def fit_transform(self, meshes: Sequence[Mesh]) -> np.ndarray:
        """:meth:`fit` then :meth:`transform`, rendering and describing each mesh once."""
        meshes = check_meshes(meshes)
        self.timings_ = {}
        feats = self._features(meshes)
        self._fit_codebook(feats)
        return self._histograms(feats, self._view_descriptors(feats))

    def describe(self, mesh: Mesh) -> np.ndarray:
        """Descriptor of one mesh, ``(66, K)`` (or ``(132, K)``) float32."""
        return self.transform([mesh])[0]

    def distances(self, desc_a, desc_b=None) -> np.ndarray:
        """Clock-matching distances between descriptor sets.

        Parameters
        ----------
        desc_a : (Na, 66 or 132, K) float
        desc_b : (Nb, 66 or 132, K) float, optional
            Omitted: distances within ``desc_a`` (a symmetric matrix, zero
            diagonal up to identical views).

        Returns
        -------
        D : (Na, Nb) float64
            ``D[a, b]`` compares ``desc_a[a]`` with ``desc_b[b]``; see the
            module notes for the 48-symmetry form.

        Notes
        -----
        With ``desc_b``, both the 24-rotation term and the mirror term run
        the query-vs-set kernel (``clock_match(..., H_b=desc_b)``): ``Na * Nb``
        shape pairs, equal to the block ``[:Na, Na:]`` of
        ``distances(concatenate([desc_a, desc_b]))``.  The mirror term needs no
        second pass: row ``a``'s 132 views against column ``b``'s under
        :func:`mirror_permutations` sum ``a``'s rendered views against ``b``'s
        mirrored ones and ``a``'s mirrored views against ``b``'s rendered
        ones: the two one-sided terms of the module notes under the same
        reflection, minimised over reflections (as the all-pairs path does).
        ``timings_["match_pairs"]`` counts the ordered pairs formed
        (``Na^2`` or ``Na * Nb``).
        """
        from canonforms.kernels.clockmatch import clock_match

        A = self._check_desc(desc_a, "desc_a")
        B = None
        if desc_b is not None:
            B = self._check_desc(desc_b, "desc_b")
            if B.shape[1:] != A.shape[1:]:
                raise ValueError(f"desc_a is {A.shape} but desc_b is {B.shape}: views and words must agree")
        rot = rotation_permutations().astype(np.int32)
        t0 = time.perf_counter()
        D = clock_match(A[:, :N_VIEWS], rot, H_b=None if B is None else B[:, :N_VIEWS], device=self.device)
        if self.symmetries == 48:
            M = clock_match(A, mirror_permutations(), H_b=B, device=self.device) / 2.0
            D = np.minimum(D, M)
        dt = time.perf_counter() - t0
        pairs = A.shape[0] * (A.shape[0] if B is None else B.shape[0])
        self.timings_.update(match=dt, match_pairs=pairs, match_per_pair=dt / max(1, pairs))
        return D

    def _check_desc(self, H, name) -> np.ndarray:
        H = np.asarray(H)
        if H.ndim != 3 or H.shape[1] != self.n_descriptor_views:
            raise ValueError(
                f"{name} must be (N, {self.n_descriptor_views}, K) for symmetries={self.symmetries},"
                f" got shape {H.shape}"
            )
        if self.codebook_ is not None and H.shape[2] != self.codebook_.n_words:
            raise ValueError(f"{name} has {H.shape[2]} words but the codebook has {self.codebook_.n_words}")
        if H.dtype.kind not in "fiu" or not np.all(np.isfinite(H)) or (H < 0).any():
            raise ValueError(f"{name} must hold finite non-negative counts")
        return H.astype(np.float32, copy=False)

    def distance_matrix(self, meshes: Sequence[Mesh]) -> np.ndarray:
        """All-pairs CM-BOF distances ``(N, N) float64``; fits the codebooks on ``meshes`` if not fitted.

        The views are rendered and described once; every codebook's matrix is
        kept in ``distance_matrices_`` and the first one's is returned.
        """
        meshes = check_meshes(meshes)
        self.timings_ = {}
        feats = self._features(meshes)
        if self.codebook_ is None:
            self._fit_codebook(feats)
        first = self.codebook_
        books = self.codebooks_ or [first]
        stacked = self._view_descriptors(feats)
        Ds = []
        try:
            for cb in books:
                self.codebook_ = cb
                Ds.append(self.distances(self._histograms(feats, stacked)))
        finally:
            self.codebook_ = first
        self.distance_matrices_ = np.stack(Ds)
        return Ds[0]

    def __repr__(self) -> str:
        return (
            f"CMBOF(resolution={self.resolution}, n_words={self.n_words}, codebook={self.codebook!r},"
            f" symmetries={self.symmetries}, pose={self.pose!r}, device={self.device!r})"
        )
