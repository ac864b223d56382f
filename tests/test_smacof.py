"""Guttman-transform kernels (kernels/smacof/, kernels/cl/smacof.cl) against a float64 numpy reference."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.kernels.smacof import (
    GUTTMAN_ROWS as ROWS,
    GUTTMAN_THREADS as BLOCK,
    GuttmanOperator,
    NonmetricOperator,
    SortedPairs,
    guttman_step,
    isotonic_regression,
)
from conftest import BACKENDS  # the run's backends (CANONFORMS_TEST_BACKENDS)

# the first backend of the run ("cpu" here; "cuda:0" on the GPU box, whose Warp has no CPU compiler)
HOST = BACKENDS[0]
HAS_OPENCL = any(b.startswith("opencl") for b in BACKENDS)


def _problem(rng, n, noise=0.2):
    P = rng.normal(size=(n, 3))
    D = np.linalg.norm(P[:, None] - P[None], axis=2) * (1 + noise * rng.random((n, n)))
    D = 0.5 * (D + D.T)
    np.fill_diagonal(D, 0.0)
    return D


def _reference_step(D, X, W=None):
    """float64 numpy Guttman transform X <- V+ B(X) X and the raw stress / sum d^2 of X."""
    n = len(D)
    Wm = np.ones_like(D) if W is None else W
    d = np.linalg.norm(X[:, None] - X[None], axis=2)
    R = np.where(d > 0, Wm * D / np.where(d > 0, d, 1.0), 0.0)
    BX = R.sum(axis=1)[:, None] * X - R @ X
    if W is None:
        Xn = BX / n
    else:
        V = -Wm.copy()
        np.fill_diagonal(V, 0.0)
        np.fill_diagonal(V, -V.sum(axis=1))
        Xn = np.linalg.pinv(V, hermitian=True) @ BX
    return Xn, 0.5 * float((Wm * (D - d) ** 2).sum()), 0.5 * float((Wm * d * d).sum())


# sizes straddling the ROWS-row blocks and the BLOCK-wide column stride
SIZES = [2, ROWS - 1, ROWS + 1, BLOCK - 1, BLOCK, BLOCK + 1, 2 * BLOCK + ROWS + 1]


@pytest.mark.parametrize("n", SIZES)
def test_guttman_step_matches_numpy(device, rng, n):
    D = _problem(rng, n)
    X = rng.normal(size=(n, 3))
    Xr, sr, qr = _reference_step(D, X)
    Xn, s, q = guttman_step(D, X, device=device)
    # float32 storage, compensated float32 sums, float64 across rows
    assert np.abs(Xn - Xr).max() <= 1e-5 * np.abs(Xr).max()
    assert s == pytest.approx(sr, rel=1e-5)
    assert q == pytest.approx(qr, rel=1e-5)


@pytest.mark.parametrize("n", [BLOCK - 1, BLOCK + 1])
def test_weighted_guttman_step_matches_numpy(device, rng, n):
    D = _problem(rng, n)
    W = rng.random((n, n))
    W = 0.5 * (W + W.T)
    X = rng.normal(size=(n, 3))
    Xr, sr, qr = _reference_step(D, X, W)
    Xn, s, q = guttman_step(D, X, weights=W, device=device)
    assert np.abs(Xn - Xr).max() <= 1e-4 * np.abs(Xr).max()  # V+ is stored in float32
    assert s == pytest.approx(sr, rel=1e-5)
    assert q == pytest.approx(qr, rel=1e-5)


def test_accuracy_at_larger_n(device, rng):
    # the long sums: n = 2000 columns per row (one thread walks them all on the Warp CPU)
    n = 2000
    D = _problem(rng, n)
    X = rng.normal(size=(n, 3)) * 3.0
    Xr, sr, qr = _reference_step(D, X)
    Xn, s, q = guttman_step(D, X, device=device)
    err = np.abs(Xn - Xr).max() / np.abs(Xr).max()
    assert err < 1e-5, err
    assert abs(s - sr) / sr < 1e-5
    assert abs(q - qr) / qr < 1e-5


def test_run_matches_repeated_steps_and_stops_by_rule(device, rng):
    n = 150
    D = _problem(rng, n)
    X0 = rng.uniform(size=(n, 3))
    op = GuttmanOperator(D, device=device, max_iter=50)
    X, hist, k = op.run(X0, max_iter=50, rtol=5e-2, check_every=3)
    # replay on the host in float64: same stress history, same stopping iterate
    Xr = X0.copy()
    ref = []
    for it in range(k + 1):
        Xn, s, _ = _reference_step(D, Xr)
        ref.append(s)
        if it < k:
            Xr = Xn
    np.testing.assert_allclose(hist[:, 0], ref, rtol=1e-4)
    assert np.abs(X - Xr).max() < 1e-3 * np.abs(Xr).max()
    assert 1 <= k < 50
    ratios = hist[:-1, 0] / hist[1:, 0] - 1
    assert ratios[-1] < 5e-2  # the rule fired at k ...
    assert np.all(ratios[:-1] >= 5e-2)  # ... and not before
    assert np.all(np.diff(hist[:, 0]) <= 1e-6 * hist[0, 0])  # stress never increases


def test_run_max_iter_and_zero(device, rng):
    n = 40
    D = _problem(rng, n)
    X0 = rng.uniform(size=(n, 3))
    op = GuttmanOperator(D, device=device, max_iter=7)
    X, hist, k = op.run(X0, max_iter=7, rtol=0.0)
    assert k == 7 and hist.shape == (8, 2)
    X, hist, k = op.run(X0, max_iter=0, rtol=0.0)
    assert k == 0
    np.testing.assert_allclose(X, X0, rtol=1e-6)


def test_bad_input(rng):
    with pytest.raises(ValueError, match="square"):
        GuttmanOperator(np.zeros((3, 4)), device=HOST)
    with pytest.raises(ValueError, match="NaN"):
        GuttmanOperator(np.full((3, 3), np.nan), device=HOST)
    with pytest.raises(ValueError, match="at least 2"):
        GuttmanOperator(np.zeros((1, 1)), device=HOST)
    op = GuttmanOperator(_problem(rng, 5), device=HOST, max_iter=3)
    with pytest.raises(ValueError, match=r"\(5, 3\)"):
        op.step(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="max_iter"):
        op.run(np.zeros((5, 3)), max_iter=4)
    with pytest.raises(ValueError, match="non-negative"):
        GuttmanOperator(_problem(rng, 5), weights=-np.ones((5, 5)), device=HOST)


# ----------------------------------------------------------------------------- non-metric kernels


def _iso_reference(y, w=None, starts=None):
    """scipy's PAVA on the tie groups' weighted means (one value a group), repeated over the groups."""
    from scipy.optimize import isotonic_regression as scipy_iso

    y = np.asarray(y, np.float64)
    w = np.ones_like(y) if w is None else np.asarray(w, np.float64)
    starts = np.arange(y.size + 1) if starts is None else np.asarray(starts)
    gw = np.add.reduceat(w, starts[:-1])
    gm = np.add.reduceat(w * y, starts[:-1]) / gw
    return np.repeat(scipy_iso(gm, weights=gw).x, np.diff(starts))


def _random_ties(rng, m):
    # group sizes 1..4, a few long runs
    sizes = rng.integers(1, 5, size=m)
    sizes[rng.integers(0, m, size=max(1, m // 50))] = 9
    starts = np.concatenate([[0], np.cumsum(sizes)])
    starts = starts[starts < m]
    return np.concatenate([starts, [m]])


@pytest.mark.parametrize("m", [1, 2, 255, 256, 257, 1023, 1025, 4097])
@pytest.mark.parametrize("weighted,tied", [(False, False), (True, False), (False, True), (True, True)])
def test_isotonic_regression_matches_scipy(device, rng, m, weighted, tied):
    # a noisy increasing trend (many short and a few long pooled blocks), float32 inputs
    y = (np.linspace(0, 4, m) + rng.normal(scale=0.7, size=m)).astype(np.float32).astype(np.float64)
    w = (rng.random(m) + 0.05).astype(np.float32).astype(np.float64) if weighted else None
    starts = _random_ties(rng, m) if tied else None
    ref = _iso_reference(y, w, starts)
    fit = isotonic_regression(y, weights=w, tie_starts=starts, device=device)
    assert fit.shape == (m,)
    # float32 output of float64 block means
    assert np.abs(fit - ref).max() <= 2e-7 * max(1.0, np.abs(ref).max())
    assert np.all(np.diff(fit) >= 0)


def test_isotonic_regression_edge_cases(device):
    # already monotone: unchanged; decreasing: one block at the weighted mean
    y = np.arange(10.0)
    np.testing.assert_allclose(isotonic_regression(y, device=device), y)
    w = np.arange(1.0, 11.0)
    fit = isotonic_regression(y[::-1], weights=w, device=device)
    np.testing.assert_allclose(fit, np.full(10, np.dot(w, y[::-1]) / w.sum()), rtol=1e-6)
    with pytest.raises(ValueError, match="tie_starts"):
        isotonic_regression(y, tie_starts=[0, 5, 5, 10], device=device)
    with pytest.raises(ValueError, match="positive"):
        isotonic_regression(y, weights=np.zeros(10), device=device)
    with pytest.raises(ValueError, match="1-D"):
        isotonic_regression(np.zeros((2, 2)), device=device)


def _quantised(rng, n, *, zeros=0):
    # dissimilarities on a coarse grid (many ties) with a few zero (missing) off-diagonal entries
    D = np.round(_problem(rng, n) * 8) / 8
    for _ in range(zeros):
        i, j = rng.choice(n, size=2, replace=False)
        D[i, j] = D[j, i] = 0.0
    return D


def test_sorted_pairs_matches_numpy(rng):
    n = 37
    D = _quantised(rng, n, zeros=5)
    sp = SortedPairs(D.astype(np.float32))
    I, J = sp.pair_indices()
    iu, ju = np.triu_indices(n, 1)
    assert sp.n_pairs == iu.size and sp.n_all_pairs == iu.size
    # every upper-triangle pair exactly once, sorted by dissimilarity
    assert np.all(I < J)
    np.testing.assert_array_equal(np.sort(I * n + J), np.sort(iu * n + ju))
    d = D[I, J]
    assert np.all(np.diff(d) >= 0)
    # groups are exactly the runs of equal values; group 0 holds the zeros
    assert sp.g_first == 1 and sp.starts[1] == np.count_nonzero(D[iu, ju] == 0)
    np.testing.assert_array_equal(sp.starts[:-1], np.flatnonzero(np.r_[True, d[1:] != d[:-1]]))
    np.testing.assert_array_equal(sp.group_delta, d[sp.starts[:-1]].astype(np.float32))
    # no ties, no zeros: one pair a group
    sp = SortedPairs(_problem(rng, 20).astype(np.float32))
    assert sp.starts is None and sp.g_first == 0 and sp.n_groups == 190
    with pytest.raises(ValueError, match="non-zero"):
        SortedPairs(np.zeros((4, 4), np.float32))


def _nm_reference(D, X):
    """float64 disparities fitted to X, as an (n, n) matrix (scikit-learn's recipe, ties pooled)."""
    n = len(D)
    iu, ju = np.triu_indices(n, 1)
    delta = D[iu, ju].astype(np.float32)  # the order and ties of the float32 values, as the kernel sees them
    keep = delta != 0
    order = np.lexsort((iu[keep] * n + ju[keep], delta[keep]))
    di = iu[keep][order]
    dj = ju[keep][order]
    ds = delta[keep][order]
    starts = np.r_[np.flatnonzero(np.r_[True, ds[1:] != ds[:-1]]), ds.size]
    d = np.linalg.norm(X[di] - X[dj], axis=1)
    fit = _iso_reference(d, None, starts)
    fit *= np.sqrt(iu.size / np.dot(fit, fit))
    M = np.zeros((n, n))
    M[di, dj] = fit
    M[dj, di] = fit
    return M


def _nm_forms(device):
    # the pair-order Guttman (Warp) and the scatter + dense Guttman (everywhere), device and host PAVA,
    # and on Warp devices the parallel PAVA (kernels/smacof/pava_parallel.py)
    forms = [("matrix", "device"), ("matrix", "host")]
    if not device.startswith("opencl"):
        forms += [("pairs", "device"), ("pairs", "host"), ("pairs", "parallel"), ("matrix", "parallel")]
    return forms


@pytest.mark.parametrize("n", [23, 24, 2 * BLOCK // 16 + 1])  # 253, 276, 528 pairs; 33 points
def test_group_distances_and_scatter_match_numpy(device, rng, n):
    D = _quantised(rng, n, zeros=3)
    X = rng.normal(size=(n, 3))
    M_ref = _nm_reference(D, X)
    for form, iso in _nm_forms(device):
        op = NonmetricOperator(D, device=device, max_iter=2, form=form, isotonic=iso)
        sp = op.pairs
        I, J = sp.pair_indices()
        # gather: per tie group the sum of the pair distances
        d = np.linalg.norm(X[I] - X[J], axis=1)
        ref = np.add.reduceat(d, sp.starts[:-1])
        ref[: sp.g_first] = 0.0
        np.testing.assert_allclose(op.group_distance_sums(X), ref, rtol=2e-6, atol=1e-6)
        # PAVA + normalisation, then scatter into both triangles
        np.testing.assert_allclose(op.disparities(X)[np.searchsorted(sp.starts, np.arange(sp.n_pairs), "right") - 1],
                                   M_ref[I, J], rtol=2e-6, atol=1e-6)
        np.testing.assert_allclose(op.disparity_matrix(X), M_ref, rtol=2e-6, atol=1e-6)


def test_host_isotonic_without_ties_matches_numpy(device, rng):
    # continuous dissimilarities: every pair its own group (SortedPairs.starts is None), so the host
    # path fits unweighted; it must agree with the PAVA kernel and with the numpy reference
    n = 40
    P = rng.random((n, 3))
    D = np.linalg.norm(P[:, None] - P[None], axis=2)
    X = rng.normal(size=(n, 3))
    M_ref = _nm_reference(D, X)
    for form, iso in _nm_forms(device):
        op = NonmetricOperator(D, device=device, max_iter=2, form=form, isotonic=iso)
        assert op.pairs.starts is None and op.pairs.fit_weights is None
        I, J = op.pairs.pair_indices()
        np.testing.assert_allclose(op.disparities(X), M_ref[I, J], rtol=2e-6, atol=1e-6, err_msg=f"{form}/{iso}")


@pytest.mark.parametrize("n", [ROWS + 1, BLOCK - 1, BLOCK + 1])
def test_nonmetric_step_matches_numpy(device, rng, n):
    D = _quantised(rng, n, zeros=2)
    X = rng.normal(size=(n, 3))
    # reference: the fitted disparities (missing pairs 0), then the float64 Guttman step on them
    M = _nm_reference(D, X)
    Xr, sr, qr = _reference_step(M, X)
    M0 = D * np.sqrt((n * (n - 1) / 2) / (0.5 * (D**2).sum()))
    Xr0, sr0, _ = _reference_step(M0, X)
    for (form, iso), gpu_path in [(f, False) for f in _nm_forms(device)] + [(("matrix", "device"), True),
                                                                          (("pairs", "device"), True)]:
        if form == "pairs" and device.startswith("opencl"):
            continue
        op = NonmetricOperator(D, device=device, max_iter=3, form=form, isotonic=iso)
        if gpu_path:
            # run the GPU code path here too: parallel gather, PAVA without write-out, block-search
            # expansion, parallel pair-order Guttman (host devices fuse these into the PAVA thread)
            op._host_device = False
        Xn, s, q = op.step(X)
        msg = f"{form}/{iso}/gpu_path={gpu_path}"
        assert np.abs(Xn - Xr).max() <= 2e-5 * np.abs(Xr).max(), msg
        assert s == pytest.approx(sr, rel=2e-5), msg
        assert q == pytest.approx(qr, rel=1e-5), msg
        Xn, s, _ = op.step(X, first=True)
        assert np.abs(Xn - Xr0).max() <= 2e-5 * np.abs(Xr0).max(), msg
        assert s == pytest.approx(sr0, rel=2e-5), msg


def test_nonmetric_run_replays_steps_and_stops_by_rule(device, rng):
    n = 120
    D = _problem(rng, n, noise=0.4)
    X0 = rng.uniform(size=(n, 3))
    for form, iso in _nm_forms(device)[::3]:
        op = NonmetricOperator(D, device=device, max_iter=40, form=form, isotonic=iso)
        X, hist, k = op.run(X0, max_iter=40, rtol=1e-2, check_every=4)
        # replay on the host in float64
        Xr = X0.copy()
        s1 = []
        M = D * np.sqrt((n * (n - 1) / 2) / (0.5 * (D**2).sum()))
        for it in range(k + 1):
            if it:
                M = _nm_reference(D, Xr)
            Xn, s, q = _reference_step(M, Xr)
            s1.append(np.sqrt(s / q))
            if it < k:
                Xr = Xn
        np.testing.assert_allclose(np.sqrt(hist[:, 0] / hist[:, 1]), s1, rtol=1e-4)
        assert np.abs(X - Xr).max() < 1e-3 * np.abs(Xr).max()
        crit = np.sqrt(hist[:, 0] / hist[:, 1])
        r = crit[:-1] / crit[1:] - 1
        assert 2 <= k < 40 and r[-1] < 1e-2 and np.all(r[1:-1] >= 1e-2), (form, iso, k)


def test_nonmetric_bad_input(rng):
    D = _problem(rng, 6)
    with pytest.raises(ValueError, match="form"):
        NonmetricOperator(D, device=HOST, form="dense")
    with pytest.raises(ValueError, match="isotonic"):
        NonmetricOperator(D, device=HOST, isotonic="gpu")
    if HAS_OPENCL:
        with pytest.raises(ValueError, match="parallel"):
            NonmetricOperator(D, device="opencl", form="matrix", isotonic="parallel")
    with pytest.raises(ValueError, match="non-negative"):
        NonmetricOperator(-D, device=HOST)
    if HAS_OPENCL:
        with pytest.raises(ValueError, match="OpenCL"):
            NonmetricOperator(D, device="opencl", form="pairs")
    op = NonmetricOperator(D, device=HOST, max_iter=3)
    with pytest.raises(ValueError, match="max_iter"):
        op.run(np.zeros((6, 3)), max_iter=4)


#: (rows, unroll, compensated, fast_math): the CPU build, the CUDA default and the CUDA forms
#: bench_smacof.py --large times
PASS_VARIANTS = [(4, 1, True, False), (4, 1, False, False), (4, 1, False, True),
                 (4, 1, True, True), (2, 2, False, True), (4, 4, False, True), (8, 2, False, True)]


@pytest.mark.parametrize("n", [2 * BLOCK + ROWS + 1, 2000])
def test_guttman_pass_variants(device, rng, n):
    """Every compile-time form of the pass (rows a block, unrolled columns, plain or compensated
    sums, fast math) against numpy.

    On the Warp CPU a thread walks the whole row, the hardest case for the plain sum; fast math
    compiles with -ffast-math there, with approximate sqrt and division on CUDA.  n = 517 leaves
    a remainder after the unrolled trips and a partial last block of rows.
    """
    if not device.startswith(("cpu", "cuda")):
        pytest.skip("Warp kernels")
    import warp as wp

    from canonforms.kernels import smacof as sm

    D = _problem(rng, n)
    X = rng.normal(size=(n, 3))
    Xr, sr, qr = _reference_step(D, X)
    Dw = wp.array(D.astype(np.float32), dtype=wp.float32, device=device)
    Xw = wp.array(X.astype(np.float32), dtype=wp.vec3, device=device)
    for rows, unroll, compensated, fast in PASS_VARIANTS:
        kern = sm.guttman_pass_kernel(rows, unroll, compensated, fast)
        out = wp.zeros(n, dtype=wp.vec3, device=device)
        rowstat = wp.zeros((n, 2), dtype=wp.float32, device=device)
        state = wp.array(np.array([-1], np.int32), dtype=wp.int32, device=device)
        wp.launch_tiled(kern, dim=[(n + rows - 1) // rows], block_dim=BLOCK, device=device, inputs=[
            Dw, wp.zeros((1, 1), dtype=wp.float32, device=device), 0, 0, Xw, 1.0 / n, state, out, rowstat])
        Xn = out.numpy().astype(np.float64)
        st = rowstat.numpy().astype(np.float64).sum(axis=0)
        err = np.abs(Xn - Xr).max() / np.abs(Xr).max()
        key = (rows, unroll, compensated, fast)
        assert err < 1e-5, (key, err)
        assert 0.5 * st[0] == pytest.approx(sr, rel=1e-5), key
        assert 0.5 * st[1] == pytest.approx(qr, rel=1e-5), key


def test_backends_satisfy_the_protocol(device):
    """Both backends implement SmacofBackend with the protocol's signatures; only Warp has the
    pair-list form (PairsBackend); the operators take a SmacofTuning and reject anything else."""
    import inspect

    from canonforms.kernels.device import resolve_device
    from canonforms.kernels.smacof import PairsBackend, SmacofBackend, SmacofTuning, backend_for

    dev = resolve_device(device)
    be = backend_for(dev, 8, SmacofTuning())
    assert isinstance(be, SmacofBackend)
    assert isinstance(be, PairsBackend) == dev.is_warp
    proto = PairsBackend if dev.is_warp else SmacofBackend
    names = [m for m in dir(proto) if not m.startswith("_") and callable(getattr(proto, m))]
    assert len(names) >= 25
    for name in names:
        want = list(inspect.signature(getattr(proto, name)).parameters)
        got = list(inspect.signature(getattr(type(be), name)).parameters)
        assert got == want, (type(be).__name__, name, got, want)
    with pytest.raises(ValueError, match="tuning"):
        GuttmanOperator(np.ones((4, 4)) - np.eye(4), device=device, tuning={"fast_math": False})
    with pytest.raises(ValueError, match="cuda_threads"):
        SmacofTuning(cuda_threads=100)
    with pytest.raises(ValueError, match="isotonic_on_cuda"):
        SmacofTuning(isotonic_on_cuda="gpu")
    if dev.is_opencl:
        with pytest.raises(ValueError, match="mode 2"):
            be.nm_pava(1.0, mode=2)


def test_tuning_changes_no_result(device, rng):
    """Tuning picks builds and launch forms, not results: the default and another CUDA form agree
    to float32 rounding (on host devices both run the same compensated pass)."""
    from canonforms.kernels.smacof import SmacofTuning

    n = 300
    D = _problem(rng, n)
    X = rng.normal(size=(n, 3))
    a = GuttmanOperator(D, device=device, max_iter=1).step(X)
    b = GuttmanOperator(D, device=device, max_iter=1,
                        tuning=SmacofTuning(fast_math=False, cuda_rows=2, cuda_unroll=2, cuda_threads=128)).step(X)
    assert np.abs(a[0] - b[0]).max() <= 1e-5 * np.abs(a[0]).max()
    assert a[1] == pytest.approx(b[1], rel=1e-5)
