"""3D SURF: integral volume, box-filter responses, suppression, descriptors (every backend)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from canonforms.kernels import resolve_device
from canonforms.kernels import surf3d as K
from canonforms.retrieval import surf3d as S


def _warp_only(device):
    if not resolve_device(device).is_warp:
        pytest.skip("a Warp kernel")


def _box_filters(L):
    """The explicit L^3 arrays of Dxx and Dxy (offsets -r..r), as the module docstring lays them out."""
    l, r, m = L // 3, (L - 1) // 2, (L // 3 - 1) // 2
    o = np.arange(-r, r + 1)
    X, Y, Z = np.meshgrid(o, o, o, indexing="ij")
    cross = (np.abs(Y) <= l - 1) & (np.abs(Z) <= l - 1)
    dxx = cross * 1.0 - 3.0 * (cross & (np.abs(X) <= m))
    sx = np.where((X >= 1) & (X <= l), 1, np.where((X <= -1) & (X >= -l), -1, 0))
    sy = np.where((Y >= 1) & (Y <= l), 1, np.where((Y <= -1) & (Y >= -l), -1, 0))
    dxy = sx * sy * (np.abs(Z) <= l - 1)
    return X, Y, Z, dxx, dxy.astype(float)


def _direct_responses(A, L, step):
    """|det| by direct correlation with the explicit filters (the oracle)."""
    _, _, _, dxx, dxy = _box_filters(L)
    perm = {"xx": (0, 1, 2), "yy": (1, 0, 2), "zz": (2, 1, 0), "xy": (0, 1, 2), "xz": (0, 2, 1), "yz": (2, 0, 1)}
    d = {}
    for k, p in perm.items():
        f = dxx if k in ("xx", "yy", "zz") else dxy
        d[k] = ndimage.correlate(A, np.transpose(f, p), mode="constant") / L**3
    det = (d["xx"] * d["yy"] * d["zz"] + 2 * S._W3 * d["xy"] * d["xz"] * d["yz"]
           - S._W2 * (d["xx"] * d["yz"] ** 2 + d["yy"] * d["xz"] ** 2 + d["zz"] * d["xy"] ** 2))
    g = np.arange(A.shape[0] // step) * step + step // 2
    return np.abs(det)[np.ix_(g, g, g)]


def test_hessian_weights_from_frobenius_norms():
    # w = |Gxy|_F |Dxx|_F / (|Gxx|_F |Dxy|_F) at L = 9, sigma = 1.2: w^2 and w^3 are the two constants
    X, Y, Z, dxx, dxy = _box_filters(9)
    s = 1.2
    G = np.exp(-(X**2 + Y**2 + Z**2) / (2 * s * s))
    gxx, gxy = (X**2 / s**4 - 1 / s**2) * G, X * Y / s**4 * G
    w = np.linalg.norm(gxy) * np.linalg.norm(dxx) / (np.linalg.norm(gxx) * np.linalg.norm(dxy))
    assert abs(w**2 - K.HESSIAN_W2) < 5e-5 and abs(w**3 - K.HESSIAN_W3) < 5e-5


def test_integral_volume_box_sums_equal_direct_sums(device, rng):
    _warp_only(device)
    A = rng.random((17, 17, 17))
    I = S.integral_volume(A)
    Iw, res = K.integral_volume(A, device=device)
    np.testing.assert_allclose(Iw.numpy().reshape(I.shape), I, rtol=1e-13, atol=1e-12)
    lo = rng.integers(-3, 18, (200, 3))
    hi = lo + rng.integers(0, 10, (200, 3))
    got = S.box_sums(I, lo, hi)
    lc, hc = np.clip(lo, 0, 17), np.clip(hi, 0, 17)
    want = [A[a[0]:b[0], a[1]:b[1], a[2]:b[2]].sum() for a, b in zip(lc, hc)]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-11)


def test_integral_volume_of_fixed_point_grid(device):
    _warp_only(device)
    from canonforms.canon.meshops import icosphere
    from canonforms.kernels.voxel import voxelize_area, voxelize_area_warp

    V, F = icosphere(2)
    grid, Q = voxelize_area_warp(0.9 * V, F, resolution=24, device=device)
    I, _ = K.integral_volume(grid, device=device, scale=1.0 / Q)
    ref = S.integral_volume(voxelize_area(0.9 * V, F, resolution=24, device=device))
    np.testing.assert_allclose(I.numpy().reshape(ref.shape), ref, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("step", [1, 2])
def test_responses_equal_direct_correlation(device, step, rng):
    A = np.zeros((30, 30, 30))
    A[6:24, 6:24, 6:24] = rng.random((18, 18, 18)) ** 4  # sparse-ish density with empty borders
    I = S.integral_volume(A)
    sizes = (9, 15)
    want = np.stack([_direct_responses(A, L, step) for L in sizes]).astype(np.float32)
    ref = S.hessian_responses(I, sizes=sizes, step=step)
    np.testing.assert_allclose(ref, want, rtol=2e-5, atol=1e-9 * want.max())
    got = K.hessian_responses(I, 30, sizes=sizes, step=step, device=device)
    np.testing.assert_allclose(got, ref, rtol=2e-5, atol=1e-9 * want.max())
    if resolve_device(device).is_warp:  # the CPU's and the GPU's thread layouts, and a ragged one
        for ppt in (1, 4):
            np.testing.assert_array_equal(
                K.hessian_responses(I, 30, sizes=sizes, step=step, device=device, points_per_thread=ppt), got)


def _blob(n, centre, s0):
    o = np.arange(n)
    X, Y, Z = np.meshgrid(o, o, o, indexing="ij")
    return np.exp(-((X - centre[0]) ** 2 + (Y - centre[1]) ** 2 + (Z - centre[2]) ** 2) / (2 * s0**2))


def test_detector_finds_gaussian_blob_position_and_scale(device):
    # For exact Gaussian derivatives the gamma = 1 normalised 3-D det of a blob of std s0 peaks at
    # sigma = sqrt(2/3) s0 = 0.82 s0; the box filters (sigma = 1.2 L / 9 by SURF's convention) put the
    # peak at 0.62-0.66 s0 (measured over s0 = 2.9 .. 5.9).  Checked: the position to 0.3 voxel, the
    # scale inside [0.55, 0.85] s0, and covariance: a blob twice as wide gives twice the scale (10%).
    centre = np.array([26.3, 25.6, 26.2])
    params = S.Surf3DParams(resolution=52, octaves=2, base_step=1, threshold=0.5, max_keypoints=5)
    dev = resolve_device(device)
    found = []
    for s0 in (2.94, 5.88):
        A = _blob(52, centre, s0)
        I = K.integral_volume(A, device=device)[0] if dev.is_warp else S.integral_volume(A)
        P, resp = S.detect(I, 52, params, device=device)
        assert P.shape[0] == 1, P
        assert np.linalg.norm(P[0, :3] - centre) < 0.3, P[0]
        assert 0.55 < P[0, 3] / s0 < 0.85, P[0, 3] / s0
        if s0 < 3:  # the numpy twin once (the kernels' agreement with it is tested below)
            Ph, _ = S.detect(S.integral_volume(A), 52, params, device=device, host=True)
            np.testing.assert_allclose(P, Ph, atol=1e-5)
        found.append(P[0, 3])
    assert abs(found[1] / found[0] - 2.0) < 0.2, found


def test_nms_kernel_equals_numpy(device, rng):
    _warp_only(device)
    A = sum(_blob(40, rng.uniform(10, 30, 3), rng.uniform(2.6, 3.6)) for _ in range(6))
    I = S.integral_volume(A)
    R = S.hessian_responses(I, sizes=(9, 15, 21, 27), step=1)
    thr = 1e-3 * R.max()
    Pn, rn = S.nms_refine(R, threshold=thr)
    Pk, rk = K.nms_refine(R, threshold=thr, device=device)
    assert Pn.shape[0] >= 3
    np.testing.assert_allclose(Pk, Pn, atol=1e-9)
    np.testing.assert_allclose(rk, rn, rtol=1e-9)


def test_descriptor_kernel_equals_numpy(device, rng):
    _warp_only(device)
    A = rng.random((32, 32, 32))
    I = S.integral_volume(A)
    kp = np.column_stack([rng.uniform(4, 28, (7, 3)), rng.uniform(0.8, 3.5, 7)])
    Dn = S.haar_descriptors(I, kp, cell=4.0, samples=3)
    Dk = K.haar_descriptors(I, 32, kp, cell=4.0, samples=3, device=device)
    assert Dn.shape == (7, 162)
    np.testing.assert_allclose(Dk, Dn, rtol=1e-5, atol=1e-6 * np.abs(Dn).max())


@pytest.mark.parametrize("orientation", [False, True])
def test_translation_invariance(device, orientation):
    # a shape's grid and the same grid shifted by 8 voxels (a multiple of every lattice step used):
    # the same keypoints, shifted, with the same descriptors
    from canonforms.canon.meshops import icosphere
    from canonforms.kernels.voxel import voxelize_area

    V, F = icosphere(2)
    V = V * np.array([0.35, 0.25, 0.2]) + np.array([-0.2, -0.15, -0.1])
    V[:, 0] += 0.1 * np.sin(6 * V[:, 1])  # break the symmetry
    A = voxelize_area(V, F, resolution=64, device=device) / (2 / 64) ** 2
    B = np.zeros_like(A)
    B[8:, 8:, 8:] = A[:-8, :-8, :-8]
    assert abs(B.sum() - A.sum()) < 1e-9 * A.sum()
    params = S.Surf3DParams(resolution=64, octaves=2, base_step=1, threshold=0.02, max_keypoints=50,
                            orientation=orientation)
    dev = resolve_device(device)
    out = []
    for G in (A, B):
        I = K.integral_volume(G, device=device)[0] if dev.is_warp else S.integral_volume(G)
        P, _ = S.detect(I, 64, params, device=device)
        out.append((P, S.describe(I, 64, P, params, device=device)))
    (Pa, Da), (Pb, Db) = out
    assert Pa.shape[0] >= 5 and Pa.shape == Pb.shape
    np.testing.assert_allclose(Pb[:, :3] - 8, Pa[:, :3], atol=1e-6)
    np.testing.assert_allclose(Pb[:, 3], Pa[:, 3], atol=1e-6)
    np.testing.assert_allclose(Db, Da, atol=1e-5)


def test_params_and_kernel_bad_input():
    with pytest.raises(ValueError, match="octaves"):
        S.Surf3DParams(octaves=4)
    with pytest.raises(ValueError, match="fewer than 3"):
        S.Surf3DParams(resolution=16, base_step=4)
    with pytest.raises(ValueError, match="threshold"):
        S.Surf3DParams(threshold=float("nan"))
    with pytest.raises(ValueError, match="odd multiples of 3"):
        K.hessian_responses(np.zeros((9, 9, 9)), 8, sizes=(10,), step=1, device="cpu")
    with pytest.raises(ValueError, match="keypoints must be"):
        K.haar_descriptors(np.zeros((9, 9, 9)), 8, np.zeros((2, 3)), cell=4.0, samples=3, device="cpu")
    with pytest.raises(ValueError, match="cube"):
        K.integral_volume(np.zeros((4, 5, 4)), device="cpu")


def test_fractional_box_sums_are_exact_masses(rng):
    # boxes with half-voxel corners: the mass of the piecewise-constant density, computed directly on
    # the grid upsampled twice (each voxel split into 8 of an eighth of its mass); integer corners
    # give box_sums
    A = rng.random((9, 9, 9))
    I = S.integral_volume(A)
    U = np.repeat(np.repeat(np.repeat(A, 2, 0), 2, 1), 2, 2) / 8.0
    lo = rng.integers(-2, 18, (100, 3))
    hi = lo + rng.integers(0, 9, (100, 3))
    want = [U[a[0]:b[0], a[1]:b[1], a[2]:b[2]].sum() for a, b in zip(np.clip(lo, 0, 18), np.clip(hi, 0, 18))]
    np.testing.assert_allclose(S.box_sums_frac(I, lo / 2.0, hi / 2.0), want, rtol=1e-12, atol=1e-12)
    lo_i = rng.integers(-2, 10, (50, 3))
    hi_i = lo_i + rng.integers(0, 6, (50, 3))
    np.testing.assert_allclose(S.box_sums_frac(I, lo_i, hi_i), S.box_sums(I, lo_i, hi_i), rtol=1e-12, atol=1e-12)


def test_frame_and_oriented_descriptor_kernels_equal_numpy(device, rng):
    _warp_only(device)
    from scipy.spatial.transform import Rotation

    A = rng.random((32, 32, 32)) ** 3
    I = S.integral_volume(A)
    kp = np.column_stack([rng.uniform(4, 28, (7, 3)), rng.uniform(1.2, 3.5, 7)])
    Rn = S.keypoint_frames(I, kp, radius=K.ORIENTATION_RADIUS, window=K.ORIENTATION_WINDOW)
    Rk = K.keypoint_frames(I, 32, kp, device=device)
    np.testing.assert_allclose(Rk, Rn, atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(Rn), 1.0, atol=1e-12)  # proper rotations
    np.testing.assert_allclose(Rn.transpose(0, 2, 1) @ Rn, np.broadcast_to(np.eye(3), Rn.shape), atol=1e-12)
    frames = Rotation.random(7, random_state=1).as_matrix()
    Dn = S.haar_descriptors(I, kp, cell=4.0, samples=3, frames=frames)
    Dk = K.haar_descriptors(I, 32, kp, cell=4.0, samples=3, frames=frames, device=device)
    np.testing.assert_allclose(Dk, Dn, rtol=1e-5, atol=1e-6 * np.abs(Dn).max())


#: an asymmetric density of three anisotropic Gaussians (offset, axes' standard deviations in voxels)
_BLOBS = ((np.array([0.0, 0.0, 0.0]), np.diag([4.5, 2.7, 1.5])),
          (np.array([6.0, 2.2, 0.0]), np.diag([2.2, 2.2, 1.8])),
          (np.array([-1.5, 5.2, 3.0]), np.diag([1.8, 1.5, 1.5])))


def _blobs(n, Q):
    """The density rotated by ``Q`` about the grid centre, sampled at the voxel centres."""
    o = np.arange(n) - (n - 1) / 2
    Y = np.stack(np.meshgrid(o, o, o, indexing="ij"), -1) @ Q  # Q^T x
    out = 0.0
    for mu, C in _BLOBS:
        d = Y - mu
        out = out + np.exp(-0.5 * np.einsum("...a,ab,...b->...", d, np.linalg.inv(C @ C), d))
    return out


def test_descriptors_rotation_invariant_with_orientation(device):
    # arbitrary rotations of a density about a keypoint: with orientation on the frame turns with the
    # density (to 0.05; measured <= 0.007) and the unit descriptor moves by < 0.08 (measured 0.02-0.05; box wavelets and the grid are not
    # rotation-equivariant); with it off the descriptor moves by > 0.3 (the test can fail)
    from scipy.spatial.transform import Rotation

    n = 64
    kp = np.array([[(n - 1) / 2] * 3 + [3.0]])
    dev = resolve_device(device)
    on = S.Surf3DParams(resolution=n, octaves=1, base_step=1, orientation=True)
    off = S.Surf3DParams(resolution=n, octaves=1, base_step=1, orientation=False)

    def run(G, params):
        I = K.integral_volume(G, device=device)[0] if dev.is_warp else S.integral_volume(G)
        R = (K.keypoint_frames(I, n, kp, device=device) if dev.is_warp
             else S.keypoint_frames(I, kp, radius=K.ORIENTATION_RADIUS, window=K.ORIENTATION_WINDOW))
        return R[0], S.describe(I, n, kp, params, device=device)[0]

    R0, D0 = run(_blobs(n, np.eye(3)), on)
    _, E0 = run(_blobs(n, np.eye(3)), off)
    for seed in range(3):
        Q = Rotation.random(random_state=seed).as_matrix()
        G = _blobs(n, Q)
        R1, D1 = run(G, on)
        _, E1 = run(G, off)
        assert np.abs(R1 - Q @ R0).max() < 0.05, (seed, R1, Q @ R0)
        assert np.linalg.norm(D1 - D0) < 0.08, (seed, np.linalg.norm(D1 - D0))
        assert np.linalg.norm(E1 - E0) > 0.3, (seed, np.linalg.norm(E1 - E0))


def test_cropped_integral_volume_equals_full(rng):
    A = np.zeros((20, 20, 20))
    A[3:11, 7:19, 5:6] = rng.random((8, 12, 1))
    np.testing.assert_array_equal(S.integral_volume_cropped(A, 0.5), S.integral_volume(0.5 * A))
    np.testing.assert_array_equal(S.integral_volume_cropped(np.zeros((4, 4, 4))), np.zeros((5, 5, 5)))
    B = np.zeros((12, 12, 12))
    B[0, 0, 0] = B[11, 11, 11] = 1.0  # a box touching both ends of the grid
    np.testing.assert_array_equal(S.integral_volume_cropped(B), S.integral_volume(B))
