"""kernels.wordassign: the device nearest-word search against a numpy brute force and the host BLAS search."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import BACKENDS

WARP = [b for b in BACKENDS if not b.startswith("opencl")]


def _brute(X, W):
    d = ((X[:, None, :].astype(np.float64) - W[None, :, :].astype(np.float64)) ** 2).sum(-1)
    return d.argmin(1)  # numpy: the first (lowest) index of the minimum


@pytest.mark.parametrize("device", WARP)
@pytest.mark.parametrize("M,K", [(1, 1), (3, 2), (5, 7), (37, 9), (1001, 150), (2500, 1500)])
def test_nearest_words_matches_brute_force(device, M, K, rng):
    from canonforms.kernels.wordassign import nearest_words

    X = rng.integers(0, 256, (M, 128)).astype(np.uint8)
    W = rng.integers(0, 256, (K, 128)).astype(np.float32)
    W[: min(K, M) // 2] = X[: min(K, M) // 2]  # some descriptors sit on a word: distance 0
    got = nearest_words(X, W, device=device)
    assert got.dtype == np.int64 and got.shape == (M,)
    np.testing.assert_array_equal(got, _brute(X, W))


@pytest.mark.parametrize("device", WARP)
def test_ties_go_to_the_lower_word(device, rng):
    from canonforms.kernels.wordassign import nearest_words

    X = rng.integers(0, 256, (300, 128)).astype(np.uint8)
    base = rng.integers(0, 256, (40, 128)).astype(np.float32)
    # each word twice, the copies far apart in index (different word groups and chunks)
    W = np.concatenate([base, rng.integers(0, 256, (57, 128)).astype(np.float32), base])
    got = nearest_words(X, W, device=device)
    np.testing.assert_array_equal(got, _brute(X, W))
    # equidistant words that are not copies: x = 10, words 8 and 12 in one dimension
    X2 = np.zeros((4, 128), np.uint8)
    X2[:, 0] = 10
    W2 = np.zeros((6, 128), np.float32)
    W2[[1, 4], 0] = 12.0
    W2[[2, 5], 0] = 8.0
    W2[[0, 3], 0] = 200.0
    np.testing.assert_array_equal(nearest_words(X2, W2, device=device), [1, 1, 1, 1])


@pytest.mark.parametrize("device", WARP)
def test_search_is_reused_across_codebooks_and_agrees_with_the_host(device, rng):
    from canonforms.kernels.wordassign import WordSearch
    from canonforms.retrieval.features import Codebook

    X = rng.integers(0, 256, (777, 128)).astype(np.uint8)
    search = WordSearch(X, device)
    for seed in range(3):
        cb = Codebook.fit(X, n_words=100, method="random", random_state=seed)
        np.testing.assert_array_equal(search.nearest(cb.words), cb.assign(X))  # host BLAS, exact integers


@pytest.mark.parametrize("device", WARP)
def test_empty_and_bad_input(device):
    from canonforms.kernels.wordassign import WordSearch, nearest_words

    W = np.zeros((3, 128), np.float32)
    assert nearest_words(np.zeros((0, 128), np.uint8), W, device=device).shape == (0,)
    with pytest.raises(ValueError, match=r"\(M, D\)"):
        nearest_words(np.zeros(128, np.uint8), W, device=device)
    with pytest.raises(ValueError, match=r"\[0, 255\]"):
        nearest_words(np.full((2, 128), 300.0), W, device=device)
    with pytest.raises(ValueError, match=r"\[0, 255\]"):
        nearest_words(np.full((2, 128), 0.5), W, device=device)
    with pytest.raises(ValueError, match="numbers"):
        nearest_words(np.zeros((2, 128), bool), W, device=device)
    s = WordSearch(np.zeros((2, 128), np.uint8), device)
    with pytest.raises(ValueError, match=r"\(K, 128\)"):
        s.nearest(np.zeros((3, 64), np.float32))
    with pytest.raises(ValueError, match=r"\(K, 128\)"):
        s.nearest(np.zeros((0, 128), np.float32))
    with pytest.raises(ValueError, match="NaN"):
        s.nearest(np.full((3, 128), np.nan, np.float32))


def test_opencl_is_refused():
    from canonforms.kernels.wordassign import WordSearch

    opencl = [b for b in BACKENDS if b.startswith("opencl")]
    if not opencl:
        pytest.skip("no OpenCL backend in this run")
    with pytest.raises(ValueError, match="Warp device"):
        WordSearch(np.zeros((2, 128), np.uint8), opencl[0])


@pytest.mark.parametrize("device", WARP)
def test_view_descriptors_equal_per_mesh_histograms(device, rng):
    from canonforms.retrieval.features import Codebook, ViewDescriptors

    # 5 shapes x 7 views, some views empty
    feats = [[rng.integers(0, 256, (int(rng.integers(0, 30)) * (v % 3 != 1), 128)).astype(np.uint8)
              for v in range(7)] for _ in range(5)]
    pool = np.concatenate([v for views in feats for v in views if len(v)])
    cb = Codebook.fit(pool, n_words=25, random_state=3)
    ref = np.stack([cb.histograms(views) for views in feats])
    got = ViewDescriptors(feats, device).histograms(cb)
    assert got.dtype == np.float32 and got.shape == (5, 7, 25)
    np.testing.assert_array_equal(got, ref)
    np.testing.assert_array_equal(np.stack([cb.histograms(views, device=device) for views in feats]), ref)
    empty = ViewDescriptors([[np.zeros((0, 128), np.uint8)] * 3] * 2, device).histograms(cb)
    assert empty.shape == (2, 3, 25) and not empty.any()
    with pytest.raises(ValueError, match="same number of views"):
        ViewDescriptors([feats[0], feats[1][:3]], device)


def test_quantises_on_device_only_on_a_warp_gpu():
    from canonforms.retrieval.features import quantises_on_device

    assert not quantises_on_device("cpu")
    for b in BACKENDS:
        assert quantises_on_device(b) == b.startswith("cuda")
