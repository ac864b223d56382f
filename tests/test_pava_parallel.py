"""kernels.smacof.pava_parallel: the chunked, merge-tree PAVA against scipy's isotonic regression."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import isotonic_regression

from conftest import BACKENDS

WARP = [b for b in BACKENDS if not b.startswith("opencl")]


def _fit(device, gsum, counts, *, chunk, g_first=0, gw=None, target_ss=0.0):
    import warp as wp

    from canonforms.kernels.smacof.pava_parallel import ParallelPava

    G = len(gsum)
    starts = np.r_[0, np.cumsum(counts)].astype(np.int32)
    pv = ParallelPava(G, g_first, device, chunk=chunk)
    gfit = wp.zeros(G, dtype=wp.float32, device=device)
    state = wp.array(np.array([-1], np.int32), dtype=wp.int32, device=device)
    pv.run(wp.array(np.asarray(gsum, np.float32), dtype=wp.float32, device=device),
           wp.array(np.asarray(gw if gw is not None else np.ones(G), np.float32), dtype=wp.float32, device=device),
           int(gw is not None), wp.array(starts, dtype=wp.int32, device=device), 1, float(target_ss), state, gfit)
    return gfit.numpy().astype(np.float64)


def _reference(gsum, counts, *, g_first=0, gw=None, target_ss=0.0):
    s = np.asarray(gsum, np.float32).astype(np.float64)[g_first:]
    w = (np.asarray(gw, np.float32).astype(np.float64) if gw is not None else np.asarray(counts, np.float64))[g_first:]
    fit = np.zeros(len(gsum))
    fit[g_first:] = isotonic_regression(s / w, weights=w).x
    if target_ss > 0:
        fit *= np.sqrt(target_ss / np.dot(np.asarray(counts, np.float64)[g_first:], fit[g_first:] ** 2))
    return fit


def _cases(rng):
    G = 2000
    x = np.linspace(0, 5, G)
    counts = rng.integers(1, 4, G)
    yield "noisy trend", x + rng.normal(0, 0.8, G), counts
    yield "decreasing (one block)", -x, counts
    yield "steps with ties", np.floor(x) + 0.0 * x, counts
    yield "random", rng.random(G), np.ones(G, int)


@pytest.mark.parametrize("device", WARP)
@pytest.mark.parametrize("chunk", [1, 3, 64, 4096])
def test_parallel_pava_matches_scipy(device, rng, chunk):
    for name, y, counts in _cases(rng):
        gsum = y * counts  # a group's sum of its pairs' values
        for g_first in (0, 5):
            ref = _reference(gsum, counts, g_first=g_first)
            got = _fit(device, gsum, counts, chunk=chunk, g_first=g_first)
            np.testing.assert_allclose(got[g_first:], ref[g_first:], rtol=2e-6, atol=2e-6,
                                       err_msg=f"{name}, chunk {chunk}, g_first {g_first}")
            assert np.all(np.diff(got[g_first:]) >= 0), name


@pytest.mark.parametrize("device", WARP)
def test_parallel_pava_weighted_and_normalised(device, rng):
    G = 3001
    counts = rng.integers(1, 5, G)
    y = np.sin(np.linspace(0, 9, G)) + np.linspace(0, 3, G)
    gw = rng.uniform(0.2, 3.0, G)
    ref = _reference(y * gw, counts, gw=gw)
    np.testing.assert_allclose(_fit(device, y * gw, counts, chunk=7, gw=gw), ref, rtol=2e-6, atol=2e-6)
    target = 0.5 * counts.sum()
    ref = _reference(y * counts, counts, g_first=1, target_ss=target)
    got = _fit(device, y * counts, counts, chunk=16, g_first=1, target_ss=target)
    np.testing.assert_allclose(got[1:], ref[1:], rtol=2e-6, atol=2e-6)
    assert np.dot(counts[1:], got[1:] ** 2) == pytest.approx(target, rel=1e-5)


def test_bad_arguments():
    from canonforms.kernels.smacof.pava_parallel import ParallelPava

    with pytest.raises(ValueError, match="chunk"):
        ParallelPava(10, 0, "cpu", chunk=0)
    with pytest.raises(ValueError, match="g_first"):
        ParallelPava(10, 10, "cpu")
