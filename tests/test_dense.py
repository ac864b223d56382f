"""Dense block mat-vec / squaring kernels and the device (subspace-iteration) classical scaling."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon import canonical_form
from canonforms.canon.geodesics import geodesic_distances
import canonforms.canon.mds as mds
from canonforms.canon.mds import classical_scaling
from canonforms.kernels.dense import MAX_COLUMNS, DeviceMatrix, block_matvec, square
from canonforms.kernels.device import warp

from conftest import BACKENDS
from meshes import bent_tube
from test_mds import _procrustes_residual

wp = warp()


@pytest.fixture(scope="module")
def wdev():
    """A Warp device for the warp.array inputs: the Warp CPU here, CUDA on the GPU box (no CPU compiler there)."""
    names = [b for b in BACKENDS if b == "cpu" or b.startswith("cuda")]
    if not names:
        pytest.skip("no Warp device among the test backends")
    return names[0]


def _rel_err(Y, A, X):
    # |error| relative to sum_j |a_ij x_jc|, the scale the compensated float32 bound is stated in
    A64 = A.astype(np.float64)
    X32 = X.astype(np.float32).astype(np.float64)
    ref = A64 @ X32
    scale = np.abs(A64) @ np.abs(X32)
    return float((np.abs(Y - ref) / np.maximum(scale.max(axis=0), 1e-300)).max())


# ----------------------------------------------------------------------------- kernels


@pytest.mark.parametrize("r,n", [(1, 1), (2, 3), (255, 255), (257, 257), (513, 300), (40, 1030)])
@pytest.mark.parametrize("m", [1, 3, 8, 16])
def test_block_matvec_matches_numpy(device, rng, r, n, m):
    A = rng.standard_normal((r, n)).astype(np.float32)
    X = rng.standard_normal((n, m))
    Y = block_matvec(A, X, device=device)
    assert Y.shape == (r, m) and Y.dtype == np.float64
    assert _rel_err(Y, A, X) < 2e-6


def test_block_matvec_vector_and_repeated(device, rng):
    A = rng.random((300, 300)).astype(np.float32)
    M = DeviceMatrix(A, device=device)
    x = rng.standard_normal(300)
    y = M.matmul(x)
    assert y.shape == (300,)
    assert _rel_err(y[:, None], A, x[:, None]) < 2e-6
    # the matrix stays resident: a second product with another width reuses it
    X = rng.standard_normal((300, 5))
    assert _rel_err(M.matmul(X), A, X) < 2e-6


def test_block_matvec_long_rows_accuracy(device, rng):
    # one long row of positive terms: plain float32 summation would drift by ~n u; Kahan keeps ~2 u
    n = 20000
    A = rng.random((3, n)).astype(np.float32)
    X = rng.random((n, 2))
    assert _rel_err(block_matvec(A, X, device=device), A, X) < 1e-6


def test_block_matvec_rejects_bad_input(device, rng):
    A = rng.random((10, 10)).astype(np.float32)
    with pytest.raises(ValueError, match="at most"):
        block_matvec(A, np.ones((10, MAX_COLUMNS + 1)), device=device)
    with pytest.raises(ValueError, match=r"\(10, m\)"):
        block_matvec(A, np.ones((9, 2)), device=device)
    with pytest.raises(ValueError, match="NaN"):
        block_matvec(A, np.full((10, 2), np.nan), device=device)
    with pytest.raises(ValueError, match="2-D"):
        DeviceMatrix(np.ones(5), device=device)


def test_square_and_entry_checks(device, rng):
    A = rng.random((37, 37)).astype(np.float32) * 3
    np.fill_diagonal(A, 0.0)
    A[5, 5] = 0.25
    S = square(A, device=device)
    np.testing.assert_array_equal(S, A * A)
    B = A.copy()
    B[1, 2], B[3, 4], B[6, 0] = np.inf, -1.0, np.nan
    _, n_bad, diag = DeviceMatrix(B, device=device).square_()
    assert n_bad == 3
    assert diag == pytest.approx(0.25)


def test_square_in_place_only_for_owned_buffers(rng, wdev):
    A = rng.random((20, 20)).astype(np.float32)
    Aw = wp.array(A, dtype=wp.float32, device=wdev)
    M = DeviceMatrix(Aw, device=wdev)
    S, _, _ = M.square_()
    assert S is not M
    np.testing.assert_array_equal(Aw.numpy(), A)  # the caller's array is untouched
    np.testing.assert_array_equal(S.numpy(), A * A)
    M2 = DeviceMatrix(A, device=wdev)
    S2, _, _ = M2.square_()
    assert S2 is M2


# ----------------------------------------------------------------------------- device classical scaling


def _euclidean(rng, n=400):
    # anisotropic so that the three eigenvalues are distinct and the columns comparable one by one
    P = rng.standard_normal((n, 3)) * np.array([3.0, 2.0, 1.0])
    return P, np.linalg.norm(P[:, None] - P[None], axis=2)


def _host_reference(D, k=3):
    # numpy eigh of the double-centred matrix in float64
    n = len(D)
    J = np.eye(n) - 1.0 / n
    B = -0.5 * J @ (np.asarray(D, np.float64) ** 2) @ J
    w, V = np.linalg.eigh(B)
    w, V = w[::-1][:k], V[:, ::-1][:, :k]
    return mds._fix_signs(V * np.sqrt(np.clip(w, 0.0, None)))


def test_subspace_classical_scaling_euclidean(device, rng):
    P, D = _euclidean(rng)
    X = classical_scaling(D, 3, device=device, solver="subspace")
    Xr = _host_reference(D)
    assert np.abs(X - Xr).max() < 1e-4 * np.abs(Xr).max()
    assert _procrustes_residual(P, X) < 1e-4 * np.abs(P).max()


@pytest.fixture(scope="module")
def tube_D():
    m = bent_tube(60.0)
    return m, geodesic_distances(m.V, m.F, device=BACKENDS[0])  # the GPU box has no Warp CPU compiler


def test_subspace_classical_scaling_bent_tube(device, tube_D, monkeypatch):
    _m, D = tube_D
    iters = []
    orig = mds._subspace_top

    def spy(*a, **k):
        out = orig(*a, **k)
        iters.append(out[2])
        return out

    monkeypatch.setattr(mds, "_subspace_top", spy)
    X = classical_scaling(D, 3, device=device, solver="subspace")
    Xh = classical_scaling(D, 3, solver="eigsh")
    Xr = _host_reference(D)
    # residual 1e-6 |lambda_1| / gap (~30 % of lambda_1 on this tube) bounds the vectors' error
    assert np.abs(X - Xr).max() < 1e-4 * np.abs(Xr).max()
    assert np.abs(X - Xh).max() < 1e-4 * np.abs(Xh).max()
    assert _procrustes_residual(Xh, X) < 1e-5 * np.abs(Xh).max()
    # measured: 6 iterations (block of 8) at n = 242; 8 at 2k, 7 at 5k on bench tubes
    assert iters and iters[0] <= 20


def test_subspace_from_warp_array_and_squared(tube_D, wdev):
    m, D = tube_D
    Dw = geodesic_distances(m.V, m.F, dtype=np.float32, out="warp", device=wdev)
    before = Dw.numpy().copy()
    X = classical_scaling(Dw, 3, device=wdev, solver="subspace")
    np.testing.assert_array_equal(Dw.numpy(), before)  # the caller's matrix is not squared in place
    Xh = canonical_form(m, "classic_mds", device=BACKENDS[0]).V
    assert np.abs(X - Xh).max() < 1e-4 * np.abs(Xh).max()
    # "auto" on a warp array: the host path on the Warp CPU, the subspace path on CUDA
    Xa = classical_scaling(Dw, 3)
    assert np.abs(Xa - Xh).max() < 1e-4 * np.abs(Xh).max()
    D2w = wp.array((before.astype(np.float64) ** 2).astype(np.float32), dtype=wp.float32, device=wdev)
    Xs = classical_scaling(D2w, 3, squared=True, device=wdev, solver="subspace")
    assert np.abs(Xs - Xh).max() < 1e-4 * np.abs(Xh).max()


def test_auto_solver_selection(monkeypatch, rng):
    _P, D = _euclidean(rng, 120)
    calls = []
    orig = mds._classical_scaling_device
    monkeypatch.setattr(mds, "_classical_scaling_device", lambda *a, **k: calls.append(1) or orig(*a, **k))
    X_host = classical_scaling(D, 3)
    classical_scaling(D, 3, device="cpu")
    assert calls == []  # host arrays on the host device: the unchanged eigh/eigsh path
    np.testing.assert_array_equal(classical_scaling(D, 3, solver="eigsh"), X_host)
    for name in (b for b in BACKENDS if b != "cpu"):  # OpenCL and CUDA devices take the subspace path
        calls.clear()
        Xo = classical_scaling(D, 3, device=name)
        assert calls == [1]
        assert np.abs(Xo - X_host).max() < 1e-4 * np.abs(X_host).max()
    with pytest.raises(ValueError, match="solver"):
        classical_scaling(D, 3, solver="lanczos")


def test_subspace_top_wants_algebraically_largest():
    # large negative eigenvalues (non-Euclidean B) must not be returned as the "top" ones
    rng = np.random.default_rng(3)
    n = 60
    lam = np.r_[10.0, 9.0, 8.0, -30.0, -25.0, -20.0, rng.uniform(-1, 1, n - 6)]
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A = (Q * lam) @ Q.T
    w, V, it = mds._subspace_top(lambda X: A @ X, n, 3, 8, rtol=1e-10, max_iter=500)
    np.testing.assert_allclose(w, [10.0, 9.0, 8.0], rtol=1e-8)
    np.testing.assert_allclose(np.abs(V.T @ Q[:, :3]), np.eye(3), atol=1e-6)


def test_subspace_raises_when_not_converged(tube_D, device):
    _m, D = tube_D
    with pytest.raises(RuntimeError, match="did not converge"):
        classical_scaling(D, 3, device=device, solver="subspace", max_iter=1)


def test_subspace_rejects_bad_warp_input(tube_D, wdev):
    _m, D = tube_D
    bad = D.astype(np.float32)
    bad[0, 5] = bad[5, 0] = np.inf
    with pytest.raises(ValueError, match="NaN/inf/negative"):
        classical_scaling(wp.array(bad, dtype=wp.float32, device=wdev), 3, device=wdev, solver="subspace")
    diag = D.astype(np.float32)
    diag[3, 3] = 0.5
    with pytest.raises(ValueError, match="zero diagonal"):
        classical_scaling(wp.array(diag, dtype=wp.float32, device=wdev), 3, device=wdev, solver="subspace")
    with pytest.raises(ValueError, match="square"):
        classical_scaling(wp.array(bad[:, :10].copy(), dtype=wp.float32, device=wdev), 3, device=wdev,
                          solver="subspace")
    # host arrays go through the host checks first
    with pytest.raises(ValueError, match="symmetric"):
        asym = D.copy()
        asym[0, 1] += 1.0
        classical_scaling(asym, 3, device=wdev, solver="subspace")


def test_classic_mds_gpu_path_matches_host(device, tube_D):
    # the on-device classic_mds path exists for CUDA only (elsewhere classic_mds is the host path)
    if not device.startswith("cuda"):
        pytest.skip("classic_mds keeps D on the device only on CUDA")
    m, _D = tube_D
    # reference: the same geodesics, classical scaling by host eigsh
    Dh = geodesic_distances(m.V, m.F, device=device)
    Xh = classical_scaling(Dh, 3, solver="eigsh")
    Xg = canonical_form(m, "classic_mds", device=device).V  # D kept on the device, subspace solver
    assert _procrustes_residual(Xh, Xg) < 1e-4 * np.abs(Xh).max()


def test_mds_tuning_picks_the_solver():
    # the CUDA choice of solver="auto" is the tuning's; OpenCL always runs the subspace solver
    from canonforms.kernels.device import Device

    cuda, ocl, cpu = Device("warp", "cuda:0", 0), Device("opencl", "opencl:0", 0), Device("warp", "cpu", 0)
    assert mds.MdsTuning().subspace_for(cuda) and mds.MdsTuning().subspace_for(ocl)
    assert not mds.MdsTuning(subspace_on_cuda=False).subspace_for(cuda)
    assert mds.MdsTuning(subspace_on_cuda=False).subspace_for(ocl)
    assert not mds.MdsTuning().subspace_for(cpu)
    assert hash(mds.MdsTuning()) == hash(mds.MdsTuning())
