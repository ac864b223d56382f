"""3D spatial pyramids: histogram-intersection kernel, pyramid weights, the SpatialPyramid3D object."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from canonforms.canon import Mesh
from canonforms.kernels import resolve_device
from canonforms.kernels.histmatch import intersection_matrix, intersection_matrix_host
from canonforms.retrieval import SpatialPyramid3D
from canonforms.retrieval.spatial_pyramid import pyramid_weights
from conftest import BACKENDS
from meshes import bumpy as _bumpy

#: small settings (64^3 grid, three octaves); the defaults (256^3) run in the bench.  The
#: framework tests run on the first backend (the GPU box's Warp has no CPU compiler).
KW = dict(resolution=64, base_step=1, n_words=8, levels=2, progress=False, device=BACKENDS[0])


def _random_csr(rng, n, nbins, max_count=5):
    indptr, bins, vals = [0], [], []
    for _ in range(n):
        b = np.sort(rng.choice(nbins, size=rng.integers(0, 12), replace=False))
        bins.append(b)
        vals.append(rng.integers(1, max_count + 1, b.size).astype(np.float64))
        indptr.append(indptr[-1] + b.size)
    return np.array(indptr), np.concatenate(bins), np.concatenate(vals)


def _dense(csr, nbins):
    indptr, bins, vals = csr
    X = np.zeros((indptr.size - 1, nbins))
    for i in range(indptr.size - 1):
        X[i, bins[indptr[i]:indptr[i + 1]]] = vals[indptr[i]:indptr[i + 1]]
    return X


@pytest.mark.parametrize("n", [1, 7, 33])
def test_intersection_kernels_equal_brute_force(device, rng, n):
    a, b = _random_csr(rng, n, 40), _random_csr(rng, 5, 40)
    w_bin = rng.uniform(0.1, 1.0, 40)  # a weight per bin
    Xa, Xb = _dense(a, 40), _dense(b, 40)
    want = (np.minimum(Xa[:, None], Xb[None]) * w_bin).sum(-1)
    wa, wb = w_bin[a[1]], w_bin[b[1]]
    np.testing.assert_allclose(intersection_matrix_host(a, wa, b, wb), want, rtol=1e-12, atol=1e-12)
    want_aa = (np.minimum(Xa[:, None], Xa[None]) * w_bin).sum(-1)
    np.testing.assert_allclose(intersection_matrix_host(a, wa), want_aa, rtol=1e-12, atol=1e-12)
    if resolve_device(device).is_warp:
        got = intersection_matrix((a[0], a[1], a[2] * wa), (b[0], b[1], b[2] * wb), device=device)
        np.testing.assert_allclose(got, want, rtol=1e-6)


def test_intersection_bad_input(rng):
    a = _random_csr(rng, 3, 10)
    with pytest.raises(ValueError, match="strictly increasing"):
        intersection_matrix((a[0], a[1][::-1].copy(), a[2]), device="cpu")
    with pytest.raises(ValueError, match="non-negative"):
        intersection_matrix((a[0], a[1], -a[2]), device="cpu")
    with pytest.raises(ValueError, match="indptr"):
        intersection_matrix((a[0][::-1].copy(), a[1], a[2]), device="cpu")


def test_pyramid_weights():
    for L in range(4):
        w = pyramid_weights(L)
        assert abs(w.sum() - 1) < 1e-15
        assert np.all(np.diff(w[1:]) > 0) if L > 1 else True
    np.testing.assert_allclose(pyramid_weights(2), [0.25, 0.25, 0.5])


@pytest.fixture(scope="module")
def shapes():
    base = [_bumpy(s, sub=3) for s in range(5)]
    Q = Rotation.random(random_state=7).as_matrix()
    moved = Mesh(1.7 * base[1].V @ Q.T + [0.4, -2.0, 1.0], base[1].F, name="moved")
    return base + [moved]


@pytest.fixture(scope="module")
def fitted(shapes):
    sp = SpatialPyramid3D(**KW)
    D = sp.distance_matrix(shapes)
    return sp, D


@pytest.fixture(scope="module")
def fitted_oriented(shapes):
    return SpatialPyramid3D(orientation=True, **KW).distance_matrix(shapes)


def test_self_similarity_is_maximal(fitted):
    sp, D = fitted
    assert D.shape == (6, 6)
    np.testing.assert_array_equal(np.diag(D), 0.0)
    S = 1.0 - D  # similarity: 1 on the diagonal, the largest of each row
    assert np.all(S <= S.diagonal()[:, None] + 1e-12)
    distinct = ~np.eye(6, dtype=bool)
    distinct[1, 5] = distinct[5, 1] = False  # the moved copy of shape 1
    assert D[distinct].min() > 0.05 and D.max() <= 1
    np.testing.assert_array_equal(D, D.T)
    assert all(k > 5 for k in sp.timings_["keypoints"]), sp.timings_["keypoints"]


@pytest.mark.parametrize("oriented", [False, True])
def test_rotated_scaled_copy_is_nearest_neighbour(fitted, fitted_oriented, oriented):
    D = fitted_oriented if oriented else fitted[1]
    d = D[5].copy()
    d[5] = np.inf
    assert int(np.argmin(d)) == 1, d
    # and clearly so: the original is nearer than any other shape by a margin
    assert d[1] < 0.5 * np.sort(d)[1], d


def test_shuffled_inputs_permute_the_distance_matrix(shapes, fitted):
    _, D = fitted
    perm = np.array([3, 5, 0, 2, 4, 1])
    D2 = SpatialPyramid3D(**KW).distance_matrix([shapes[i] for i in perm])
    np.testing.assert_allclose(D2, D[np.ix_(perm, perm)], rtol=0, atol=1e-12)


def test_query_split_and_codebooks(shapes, fitted):
    sp, D = fitted
    train = sp.transform(shapes[:4])
    q = sp.transform(shapes[4:])
    np.testing.assert_allclose(sp.distances(q, train), D[4:, :4], atol=1e-12)
    sp3 = SpatialPyramid3D(n_codebooks=3, **KW)
    D3 = sp3.distance_matrix(shapes)
    assert sp3.distance_matrices_.shape == (3, 6, 6)
    np.testing.assert_allclose(D3, D, atol=1e-12)  # the first codebook is the default one
    assert not np.allclose(sp3.distance_matrices_[1], D), "other seeds give other vocabularies"


def test_features_on_every_backend(device, shapes):
    """The device pipeline (Warp kernels, or OpenCL responses) gives the numpy twins' features."""
    from canonforms.retrieval.pose import normalise, pca_rotation
    from canonforms.retrieval.surf3d import Surf3DParams, surf3d_features

    m, _, _ = normalise(shapes[2])
    V = m.V @ pca_rotation(m.V, m.F).T
    p = Surf3DParams(resolution=64, base_step=1, octaves=2)
    ref = surf3d_features(V, m.F, params=p, device=device, host=True)
    got = surf3d_features(V, m.F, params=p, device=device)
    assert ref.points.shape[0] > 5 and got.points.shape == ref.points.shape
    # float32 responses: the same keypoints, refined positions equal to float32 rounding
    np.testing.assert_allclose(got.points, ref.points, atol=1e-5)
    np.testing.assert_allclose(got.sigma, ref.sigma, atol=1e-5)
    np.testing.assert_allclose(got.descriptors, ref.descriptors, atol=1e-4)


def test_bad_input(shapes):
    with pytest.raises(ValueError, match="n_words"):
        SpatialPyramid3D(n_words=0)
    with pytest.raises(ValueError, match="levels"):
        SpatialPyramid3D(levels=9)
    with pytest.raises(ValueError, match="pose"):
        SpatialPyramid3D(pose="svd")
    sp = SpatialPyramid3D(progress=False, device=BACKENDS[0])
    with pytest.raises(ValueError, match="single Mesh"):
        sp.fit(shapes[0])
    with pytest.raises(ValueError, match="empty"):
        sp.fit([])
    with pytest.raises(ValueError, match="no vocabulary"):
        sp.transform(shapes[:1])



def test_few_descriptors_cap_the_vocabulary(shapes):
    # fewer pooled descriptors than n_words: a warning, a vocabulary of one word a distinct
    # descriptor, and a working ranking (no failure for lack of keypoints)
    sp = SpatialPyramid3D(**{**KW, "n_words": 100000})
    with pytest.warns(RuntimeWarning, match="fewer than n_words=100000"):
        D = sp.distance_matrix(shapes[:2])
    n_desc = sum(f.descriptors.shape[0] for f in sp.features_)
    assert 0 < sp.n_words_ <= n_desc and sp.vocabularies_[0].shape == (sp.n_words_, 162)
    assert sp.n_bins == sp.n_words_ * (1 + 8 + 64)
    assert D.shape == (2, 2) and D[0, 1] > 0 and np.all(np.diag(D) == 0)
