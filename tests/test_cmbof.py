"""CM-BOF: depth-to-image conversion, SIFT, codebook, histograms, clock matching, the CMBOF object."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from canonforms.canon import Mesh
from canonforms.kernels.clockmatch import clock_match_reference
from canonforms.retrieval import CMBOF
from canonforms.retrieval.cmbof import mirror_permutations
from canonforms.retrieval.features import Codebook, depth_to_uint8, sift_descriptors
from canonforms.retrieval.views import rotation_permutations, symmetry_permutations
from conftest import BACKENDS
from meshes import bumpy

#: host-side references run on the first test backend (the GPU box's Warp has no CPU compiler)
HOST = BACKENDS[0]

RES, WORDS = 128, 64  # small settings: the full ones (256, 1500) are exercised by the bench


@pytest.fixture(scope="module")
def shapes():
    base = [bumpy(s) for s in range(4)]
    Q = Rotation.random(random_state=3).as_matrix()
    moved = Mesh(2.5 * base[0].V @ Q.T + [3.0, -1.0, 2.0], base[0].F, name="moved")
    mirrored = Mesh((base[0].V * [-1, 1, 1]) @ Q.T - [0.5, 0.0, 1.0], base[0].F[:, ::-1], name="mirrored")
    return base + [moved, mirrored]


@pytest.fixture(scope="module")
def fitted(shapes):
    cm = CMBOF(resolution=RES, n_words=WORDS, symmetries=48, progress=False, random_state=0)
    H = cm.fit_transform(shapes)
    return cm, H


# ------------------------------------------------------------------ image and SIFT
def test_depth_to_uint8_mapping():
    D = np.array([[[0.0, 0.5, 1.0, 0.999]]], np.float32)
    img = depth_to_uint8(D)
    assert img.dtype == np.uint8
    np.testing.assert_array_equal(img, [[[255, 128, 0, 1]]])  # near bright, background black, surface >= 1
    with pytest.raises(ValueError, match="depth"):
        depth_to_uint8(np.zeros(5))


def _view_depth(res=96):
    from canonforms.kernels.raster import render_depth
    from canonforms.retrieval.pose import normalise

    m = normalise(bumpy(1, sub=2))[0]
    return render_depth(m.V, m.F, [[0.3, 0.5, 0.8]], resolution=res, device=HOST)[0]


def test_sift_descriptors_views_and_cap():
    depth = np.stack([np.ones((96, 96), np.float32), _view_depth()])
    d = sift_descriptors(depth)
    assert len(d) == 2 and d[0].shape == (0, 128) and d[1].shape[0] >= 2
    assert d[1].dtype == np.uint8
    capped = sift_descriptors(depth, max_features=1)
    assert capped[1].shape == (1, 128)
    mir = sift_descriptors(depth, mirror=True)
    assert mir[0].shape == (0, 128) and mir[1].shape[0] >= 1
    with pytest.raises(ValueError, match="unknown SIFT"):
        sift_descriptors(depth, sift_params={"octaves": 3})
    with pytest.raises(ValueError, match="max_features"):
        sift_descriptors(depth, max_features=0)


# ------------------------------------------------------------------ codebook
def _descs(rng, n=600):
    return rng.integers(0, 256, size=(n, 128)).astype(np.uint8)


def test_codebook_random_is_deterministic(rng):
    X = _descs(rng)
    a = Codebook.fit(X, n_words=50, method="random", random_state=4)
    b = Codebook.fit(X, n_words=50, method="random", random_state=4)
    c = Codebook.fit(X, n_words=50, method="random", random_state=5)
    np.testing.assert_array_equal(a.words, b.words)
    assert not np.array_equal(a.words, c.words)
    assert a.words.shape == (50, 128) and a.words.dtype == np.float32
    # words are rows of X, as in Pickup et al.'s code
    assert {w.tobytes() for w in a.words.astype(np.uint8)} <= {x.tobytes() for x in X}


@pytest.mark.slow
def test_codebook_kmeans_is_deterministic(rng):
    X = np.concatenate([_descs(rng, 200) // 4 + 64 * k for k in range(3)]).astype(np.uint8)
    a = Codebook.fit(X, n_words=3, method="kmeans", random_state=1)
    b = Codebook.fit(X, n_words=3, method="kmeans", random_state=1)
    np.testing.assert_array_equal(a.words, b.words)
    # three well separated clusters: every word near one cluster mean
    means = np.stack([X[200 * k : 200 * (k + 1)].astype(float).mean(0) for k in range(3)])
    d = np.linalg.norm(a.words[:, None] - means[None], axis=-1)
    assert sorted(d.argmin(1).tolist()) == [0, 1, 2] and d.min(1).max() < 5


def test_assign_matches_brute_force(rng):
    X = _descs(rng, 700)
    cb = Codebook.fit(X[:300], n_words=97, random_state=0)
    ref = np.argmin(((X[:, None, :].astype(float) - cb.words[None].astype(float)) ** 2).sum(-1), axis=1)
    np.testing.assert_array_equal(cb.assign(X), ref)


def test_histograms_counts_and_empty_views(rng):
    X = _descs(rng)
    cb = Codebook.fit(X, n_words=20, random_state=0)
    views = [X[:7], np.zeros((0, 128), np.uint8), X[7:30], np.zeros(0)]
    H = cb.histograms(views)
    assert H.shape == (4, 20) and H.dtype == np.float32
    np.testing.assert_array_equal(H.sum(1), [7, 0, 23, 0])
    np.testing.assert_array_equal(H[0], np.bincount(cb.assign(X[:7]), minlength=20))
    np.testing.assert_array_equal(cb.histograms([np.zeros((0, 128))] * 3), np.zeros((3, 20)))


def test_codebook_bad_input(rng):
    X = _descs(rng, 10)
    with pytest.raises(ValueError, match="cannot build"):
        Codebook.fit(X, n_words=11)
    with pytest.raises(ValueError, match="method"):
        Codebook.fit(X, n_words=2, method="gmm")
    with pytest.raises(ValueError, match=r"\(n, 128\)"):
        Codebook.fit(np.zeros((10, 64)), n_words=2)
    cb = Codebook.fit(X, n_words=2)
    with pytest.raises(ValueError, match="view 1"):
        cb.histograms([X, np.zeros((3, 5))])


# ------------------------------------------------------------------ clock matching
def test_view_distance_empty_cases():
    cm = CMBOF(progress=False)
    K = 8
    H = np.zeros((3, 66, K), np.float32)
    H[1, :, 0] = 1.0  # every view non-empty
    H[2, :33, 0] = 1.0  # half the views non-empty (an orbit-mixed half)
    D = cm.distances(H)
    assert D[0, 0] == 0.0, "empty vs empty views are at distance 0"
    assert D[0, 1] == pytest.approx(66.0), "empty vs non-empty views are at distance 1"
    assert D[1, 2] == pytest.approx(33.0)
    np.testing.assert_allclose(D, clock_match_reference(H, rotation_permutations()), atol=1e-5)


def test_mirror_permutations_structure():
    M = mirror_permutations()
    refl = symmetry_permutations()[24:]
    assert M.shape == (24, 132) and M.dtype == np.int32
    np.testing.assert_array_equal(M[:, :66], 66 + refl)
    np.testing.assert_array_equal(M[:, 66:], refl)
    for p in M:
        np.testing.assert_array_equal(np.sort(p), np.arange(132))


def test_distances_48_against_reference(rng):
    H = rng.integers(0, 3, size=(5, 132, 6)).astype(np.float32)
    H[0, 10:20] = 0
    cm = CMBOF(symmetries=48, progress=False)
    D = cm.distances(H)
    D24 = clock_match_reference(H[:, :66], rotation_permutations())
    M = clock_match_reference(H, mirror_permutations()) / 2
    np.testing.assert_allclose(D, np.minimum(D24, M), atol=1e-4)
    np.testing.assert_allclose(D, D.T, atol=1e-4)
    assert np.all(D <= D24 + 1e-4)
    # queries against a set: the off-diagonal block
    np.testing.assert_allclose(cm.distances(H[:2], H[2:]), D[:2, 2:], atol=1e-4)
    assert cm.timings_["match_pairs"] == 2 * 3 and cm.timings_["match_per_pair"] > 0


# ------------------------------------------------------------------ the whole pipeline
def test_moved_copy_is_its_own_nearest_neighbour(fitted):
    cm, H = fitted
    assert H.shape == (6, 132, WORDS)
    D48 = cm.distances(H)
    cm24 = CMBOF(resolution=RES, n_words=WORDS, symmetries=24, progress=False)
    cm24.codebook_ = cm.codebook_
    D24 = cm24.distances(H[:, :66])
    others = D24[4, 1:4]
    assert D24[4, 0] < 0.05 * others.min(), (D24[4, 0], others)
    assert np.argmin(D24[4, :4]) == 0
    np.testing.assert_allclose(np.diag(D24), 0, atol=1e-4)
    np.testing.assert_allclose(D24, D24.T, atol=1e-4)
    assert np.all(D48 <= D24 + 1e-6)


def test_mirror_matches_only_with_48_symmetries(fitted):
    cm, H = fitted
    D48 = cm.distances(H)
    cm24 = CMBOF(resolution=RES, n_words=WORDS, symmetries=24, progress=False)
    cm24.codebook_ = cm.codebook_
    D24 = cm24.distances(H[:, :66])
    typical = np.median(D24[:4, :4][np.triu_indices(4, 1)])
    assert D48[5, 0] < 0.05 * typical, (D48[5, 0], typical)
    assert D24[5, 0] > 0.5 * typical, (D24[5, 0], typical)
    assert np.argmin(D48[5, :4]) == 0


def test_fit_transform_and_query_split(shapes, fitted):
    cm, H = fitted
    assert cm.codebook_.n_words == WORDS
    for key in ("pose", "render", "sift", "histogram", "descriptor"):
        assert len(cm.timings_[key]) == len(shapes) and min(cm.timings_[key]) >= 0
    assert [p.method for p in cm.poses_][4] == cm.poses_[0].method
    # transform with the fitted codebook reproduces the descriptors (deterministic pipeline)
    Hq = cm.transform(shapes[4:5])
    np.testing.assert_array_equal(Hq[0], H[4])
    np.testing.assert_array_equal(cm.describe(shapes[0]), H[0])
    Dq = cm.distances(Hq, H)
    np.testing.assert_allclose(Dq, cm.distances(H)[4:5], atol=1e-4)


def test_distance_matrix_fits_when_needed(shapes):
    cm = CMBOF(resolution=64, n_words=16, pose="pca", progress=False)
    D = cm.distance_matrix(shapes[:3])
    assert cm.codebook_ is not None and D.shape == (3, 3)
    np.testing.assert_allclose(np.diag(D), 0, atol=1e-4)
    assert cm.timings_["match"] > 0


def test_cmbof_bad_input(shapes):
    with pytest.raises(ValueError, match="symmetries"):
        CMBOF(symmetries=12)
    with pytest.raises(ValueError, match="codebook"):
        CMBOF(codebook="tree")
    with pytest.raises(ValueError, match="pose"):
        CMBOF(pose="svd")
    with pytest.raises(ValueError, match="resolution"):
        CMBOF(resolution=8)
    cm = CMBOF(progress=False)
    with pytest.raises(ValueError, match="single Mesh"):
        cm.fit(shapes[0])
    with pytest.raises(ValueError, match=r"meshes\[1\]"):
        cm.fit([shapes[0], np.zeros((3, 3))])
    with pytest.raises(ValueError, match="empty"):
        cm.fit([])
    with pytest.raises(ValueError, match="no codebook"):
        cm.transform(shapes[:1])
    with pytest.raises(ValueError, match=r"\(N, 66, K\)"):
        cm.distances(np.zeros((2, 132, 4)))
    with pytest.raises(ValueError, match="non-negative"):
        cm.distances(-np.ones((2, 66, 4)))
    with pytest.raises(ValueError, match="cannot build"):
        CMBOF(resolution=32, n_words=100000, pose="pca", progress=False).fit(shapes[:1])


def test_pipeline_on_every_backend(device, shapes):
    """Render and match on each backend: descriptors agree with the CPU's, matching with numpy."""
    kw = dict(resolution=RES, n_words=WORDS, pose="pca", progress=False)
    ref = CMBOF(device=HOST, **kw)
    H_cpu = ref.fit_transform(shapes[:3])
    cm = CMBOF(device=device, **kw)
    cm.codebook_ = ref.codebook_
    H = cm.transform(shapes[:3])
    # float32 rasterisation is the same algorithm on every backend: views equal but for rare edge pixels
    same = np.all(H == H_cpu, axis=-1).mean()
    assert same > 0.95, same
    np.testing.assert_allclose(cm.distances(H), clock_match_reference(H, rotation_permutations()), atol=1e-4)


# ------------------------------------------------------------------ mirrored descriptors
def _octave(kp):
    o = kp.octave & 255
    return o - 256 if o >= 128 else o


def test_mirror_permutation_matches_opencv_on_first_octave():
    """Permuted descriptors equal OpenCV's on the mirrored image for first-octave keypoints."""
    import cv2

    from canonforms.retrieval.features import mirror_descriptors, mirror_permutation

    perm = mirror_permutation()
    np.testing.assert_array_equal(np.sort(perm), np.arange(128))
    np.testing.assert_array_equal(perm[perm], np.arange(128))
    from canonforms.kernels.raster import render_depth
    from canonforms.retrieval.pose import normalise
    from canonforms.retrieval.views import view_directions

    m = normalise(bumpy(2))[0]
    imgs = depth_to_uint8(render_depth(m.V, m.F, view_directions()[:30], resolution=256, device=HOST))
    sift = cv2.SIFT_create()
    n_first, close, first_d = 0, [], None
    for im in imgs:
        W = im.shape[1]
        kp, d = sift.detectAndCompute(im, None)
        kpm, dm = sift.detectAndCompute(np.ascontiguousarray(im[:, ::-1]), None)
        if not kp or not kpm:
            continue
        Pm = np.array([k.pt for k in kpm])
        Am = np.array([k.angle for k in kpm])
        for i, k in enumerate(kp):
            if _octave(k) != -1:
                continue
            n_first += 1
            first_d = d[i] if first_d is None else first_d
            x, y = k.pt
            # mirrored twin: x -> W - 1/2 - x (OpenCV's doubled first octave), angle -> 180 - angle
            c = np.abs(Pm[:, 0] - (W - 0.5 - x)) + np.abs(Pm[:, 1] - y)
            c += np.abs(((Am - (180.0 - k.angle)) + 180.0) % 360.0 - 180.0) / 10.0
            j = int(np.argmin(c))
            if c[j] < 0.05:
                close.append(np.abs(mirror_descriptors(d[i : i + 1])[0] - dm[j]).max())
    assert n_first >= 20, n_first
    assert len(close) >= 0.9 * n_first, (len(close), n_first)
    assert np.mean(np.asarray(close) <= 1) >= 0.9, close
    # the unpermuted descriptors do not match: the test can fail
    assert np.abs(first_d - mirror_descriptors(first_d[None])[0]).max() > 10
    views = mirror_descriptors([d, np.zeros((0, 128), np.uint8)])
    assert views[1].shape == (0, 128) and np.array_equal(views[0], d[:, perm])


def test_sift_threads_restore_opencv_setting():
    import cv2

    before = cv2.getNumThreads()
    depth = np.stack([_view_depth(64)] * 3)
    a = sift_descriptors(depth, n_jobs=2)
    assert cv2.getNumThreads() == before
    b = sift_descriptors(depth, n_jobs=1)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)


def test_permuted_mirror_features_option(shapes, fitted):
    cm, H = fitted
    cp = CMBOF(resolution=RES, n_words=WORDS, symmetries=48, progress=False, mirror_features="permute")
    cp.codebook_ = cm.codebook_
    Hp = cp.transform(shapes[:2])
    np.testing.assert_array_equal(Hp[:, :66], H[:2, :66])  # rendered views unchanged
    assert np.array_equal(Hp[:, 66:].sum(-1), Hp[:, :66].sum(-1))  # one mirrored feature per feature
    assert not np.array_equal(Hp[:, 66:], H[:2, 66:])  # differs from OpenCV on the mirrored pixels
    with pytest.raises(ValueError, match="mirror_features"):
        CMBOF(mirror_features="flip")


@pytest.mark.slow
def test_pipelined_descriptors_equal_serial_ones(shapes, fitted):
    """Posing the next mesh while SIFT threads describe the previous ones changes nothing."""
    cm, H = fitted
    kw = dict(resolution=RES, n_words=WORDS, symmetries=48, progress=False, random_state=0)
    serial = CMBOF(pipeline=False, n_jobs=1, **kw)
    serial.codebook_ = cm.codebook_
    piped = CMBOF(pipeline=True, n_jobs=3, **kw)
    piped.codebook_ = cm.codebook_
    Hs, Hp = serial.transform(shapes), piped.transform(shapes)
    np.testing.assert_array_equal(Hs, Hp)
    np.testing.assert_array_equal(Hp, H)
    t = piped.timings_
    assert t["features_wall"] > 0 and t["descriptor_throughput"] > 0
    assert all(len(t[k]) == len(shapes) for k in ("pose", "render", "sift", "sift_mirror", "histogram"))
    assert all(x > 0 for x in t["cpu_sift"]) and all(x > 0 for x in t["cpu_sift_mirror"])


def test_sift_workers_bad_arguments():
    from canonforms.retrieval.features import SiftWorkers

    with pytest.raises(ValueError, match="n_jobs"):
        SiftWorkers(n_jobs=0)
    with pytest.raises(ValueError, match="max_features"):
        SiftWorkers(max_features=0)
    with pytest.raises(ValueError, match="unknown SIFT"):
        SiftWorkers(sift_params={"octaves": 3})


def test_sift_descriptors_of_no_views():
    assert sift_descriptors(np.ones((0, 32, 32), np.float32)) == []
    blank = sift_descriptors(np.ones((3, 32, 32), np.float32), n_jobs=8)  # more threads than views
    assert len(blank) == 3 and all(d.shape == (0, 128) for d in blank)


def test_unusable_mesh_is_named(shapes):
    flat = Mesh(np.zeros((3, 3)), np.array([[0, 1, 2]]), name="collapsed")
    cm = CMBOF(resolution=RES, n_words=WORDS, progress=False)
    with pytest.raises(ValueError, match=r"meshes\[1\] \(collapsed\).*one point"):
        cm.fit([shapes[0], flat])
