"""Surface-area voxeliser: area conservation, numpy reference, exact case, bad input (every backend)."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon.meshops import icosphere
from canonforms.kernels.voxel import reference_voxelize_area, voxelize_area

#: the fixed-point total differs from the float64 area sum by at most samples * 2^-53 of it
AREA_RTOL = 1e-9


def _area(V, F):
    return 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1).sum()


@pytest.mark.parametrize("res", [31, 32, 33])
def test_conserves_area_and_matches_reference(device, res, rng):
    V, F = icosphere(2)
    V = 0.8 * V + rng.uniform(-0.1, 0.1, 3)  # off-centre, inside the cube
    A = voxelize_area(V, F, resolution=res, device=device)
    assert A.shape == (res, res, res)
    assert abs(A.sum() / _area(V, F) - 1.0) < AREA_RTOL
    R = reference_voxelize_area(V, F, resolution=res)
    # same samples; the kernels' fixed point differs from float64 sums by ~1e-16 of the total
    np.testing.assert_allclose(A, R, rtol=0, atol=1e-12 * _area(V, F))
    assert (A >= 0).all()


def test_bit_identical_across_runs(device):
    V, F = icosphere(2)
    a = voxelize_area(0.9 * V, F, resolution=40, device=device)
    b = voxelize_area(0.9 * V, F, resolution=40, device=device)
    assert np.array_equal(a, b), "integer accumulation must not depend on the thread order"


def test_exact_when_each_triangle_lies_in_one_voxel(device):
    # a plane z = 0.3 h inside voxel layer iz = 16 of a 32^3 grid, triangulated on the voxel lattice:
    # every triangle lies in one voxel, so each covered voxel gets exactly h^2
    res, h = 32, 2.0 / 32
    xs = -1.0 + h * np.arange(8, 25)  # voxel corners 8..24 -> voxels 8..23
    X, Y = np.meshgrid(xs, xs, indexing="ij")
    V = np.stack([X.ravel(), Y.ravel(), np.full(X.size, 0.3 * h)], 1)
    n = xs.size
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    A = voxelize_area(V, F, resolution=res, device=device)
    expect = np.zeros((res, res, res))
    expect[8:24, 8:24, 16] = h * h
    np.testing.assert_allclose(A, expect, rtol=0, atol=1e-15)


def test_outside_geometry_is_clamped_not_lost(device):
    V, F = icosphere(1)
    V = 1.5 * V  # sticks out of [-1, 1]^3
    A = voxelize_area(V, F, resolution=16, device=device)
    assert abs(A.sum() / _area(V, F) - 1.0) < AREA_RTOL


def test_bad_input():
    V, F = icosphere(1)
    with pytest.raises(ValueError, match=r"V must be \(n, 3\)"):
        voxelize_area(V[:, :2], F, resolution=16)
    with pytest.raises(ValueError, match="NaN"):
        voxelize_area(np.where(np.arange(V.size).reshape(V.shape) == 0, np.nan, V), F, resolution=16)
    with pytest.raises(ValueError, match="integer"):
        voxelize_area(V, F.astype(float), resolution=16)
    with pytest.raises(ValueError, match="indexes vertices"):
        voxelize_area(V, F + V.shape[0], resolution=16)
    with pytest.raises(ValueError, match="empty"):
        voxelize_area(V, np.zeros((0, 3), int), resolution=16)
    with pytest.raises(ValueError, match="zero surface area"):
        voxelize_area(np.zeros((3, 3)), np.array([[0, 1, 2]]), resolution=16)
    with pytest.raises(ValueError, match="resolution"):
        voxelize_area(V, F, resolution=1)
    with pytest.raises(ValueError, match="density"):
        voxelize_area(V, F, resolution=16, density=0)
