"""Device Jacobi-CG for sparse SPD systems (kernels.sparse_solve) and the conformal factor solved by it."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as sla

from canonforms.canon.conformal import conformal_factor, local_maxima
from canonforms.canon.operators import cotan_laplacian
from canonforms.kernels.sparse_solve import spd_cg
from meshes import icosphere, spiked_sphere


def _warp_only(device):
    if device.startswith("opencl"):
        with pytest.raises(ValueError, match="Warp devices"):
            spd_cg(sp.identity(3, format="csr"), np.ones(3), device=device)
        pytest.skip("spd_cg runs on Warp devices only (checked: OpenCL is refused by name)")


def test_spd_cg_equals_a_sparse_direct_solve(device, rng):
    _warp_only(device)
    V, F = icosphere(3)
    L = cotan_laplacian(V, F).tocsr()
    keep = np.arange(1, len(V))
    A = L[keep][:, keep]
    b = rng.standard_normal(len(keep))
    ref = sla.spsolve(A.tocsc(), b)
    res = spd_cg(A, b, device=device, rtol=1e-10)
    assert res.converged and res.residual <= 1e-9
    assert 0 < res.iterations < len(keep)
    np.testing.assert_allclose(res.x, ref, atol=1e-8 * np.ptp(ref))
    # a start at the solution stops at the first check; b = 0 gives x = 0 without a launch
    again = spd_cg(A, b, device=device, rtol=1e-6, x0=res.x)
    assert again.converged and again.iterations <= 25
    zero = spd_cg(A, np.zeros(len(keep)), device=device)
    assert zero.iterations == 0 and not np.any(zero.x)


def test_conformal_factor_by_device_cg_equals_the_lu(device):
    _warp_only(device)
    V, F = icosphere(2)
    Vs, Fs = spiked_sphere(3)
    V2 = np.r_[V, Vs + 5.0]                # two components: one pinned vertex each
    F2 = np.r_[F, Fs + len(V)]
    lu = conformal_factor(V2, F2, solver="factor")
    cg = conformal_factor(V2, F2, solver="cg", device=device)
    np.testing.assert_allclose(cg, lu, atol=1e-8 * np.ptp(lu))
    # the star's feature points (its six tips) are the same; the sphere's phi is flat to 1e-3, so
    # the order of its maxima is rounding noise under either solver
    def star_max(phi):
        return set(local_maxima(phi[len(V):], Fs)[:6].tolist())

    assert star_max(cg) == star_max(lu)


def test_conformal_cg_that_cannot_converge_falls_back_to_the_lu(device):
    _warp_only(device)
    V, F = spiked_sphere(2)
    with pytest.warns(RuntimeWarning, match="solved by the host LU"):
        phi = conformal_factor(V, F, solver="cg", device=device, rtol=1e-300)
    np.testing.assert_array_equal(phi, conformal_factor(V, F, solver="factor"))


def test_bad_input():
    A = sp.identity(4, format="csr")
    with pytest.raises(TypeError, match="scipy.sparse"):
        spd_cg(np.eye(4), np.ones(4), device="cpu")
    with pytest.raises(ValueError, match="shape"):
        spd_cg(A, np.ones(3), device="cpu")
    with pytest.raises(ValueError, match="non-positive diagonal"):
        spd_cg(sp.diags([1.0, 0.0, 1.0, 1.0]).tocsr(), np.ones(4), device="cpu")
    with pytest.raises(ValueError, match="finite"):
        spd_cg(A, np.array([1.0, np.nan, 0.0, 0.0]), device="cpu")
    with pytest.raises(ValueError, match="rtol"):
        spd_cg(A, np.ones(4), device="cpu", rtol=0.0)
    with pytest.raises(ValueError, match="solver"):
        conformal_factor(*icosphere(1), solver="lu")


def test_cg_launch_shape():
    from canonforms.kernels._reduce import CG_BLOCKS, cg_launch_shape

    assert cg_launch_shape(10000, False) == (1, 1)     # the Warp CPU: one thread
    assert cg_launch_shape(1, True) == (128, 1)
    assert cg_launch_shape(10000, True) == (128, 79)   # blocks of 128 while they fit in CG_BLOCKS
    assert cg_launch_shape(50000, True) == (512, 98)
    B, nb = cg_launch_shape(10**6, True)               # past 1024 * CG_BLOCKS rows: a grid stride
    assert (B, nb) == (1024, CG_BLOCKS)
    assert cg_launch_shape(10000, True, block=32) == (32, CG_BLOCKS)  # a block set by hand, blocks capped
    assert cg_launch_shape(10000, False, block=32) == (1, 1)
