"""Clock matching (kernels/clockmatch.py), all pairs and query vs set, against the numpy definition.

Histograms are sparse random word counts with empty views included; the
permutation sets are small cyclic groups acting on blocks of views (the
octahedral tables belong to canonforms.retrieval and are tested there), plus
a set that is not closed under inverses.  Float32 accumulation on the device:
agreement with the float64 reference to RTOL.
"""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.kernels.clockmatch import (
    clock_match,
    clock_match_reference,
    view_blocks,
    view_distance_matrix,
)
from conftest import needs_opencl, needs_warp_cpu

RTOL = 1e-6


def sparse_histograms(rng, N, V, K, density=0.15, empty=0.1):
    H = (rng.random((N, V, K)) < density) * rng.integers(1, 5, (N, V, K))
    H[rng.random((N, V)) < empty] = 0  # empty views
    H[0, :] = 0  # one shape with no features at all
    return H.astype(np.float32)


def cyclic_group(V, blocks, power=1):
    """Powers of a permutation rotating each block of consecutive views cyclically."""
    gen = np.arange(V)
    start = 0
    for s in blocks:
        gen[start:start + s] = start + (np.arange(s) + 1) % s
        start += s
    order = int(np.lcm.reduce(blocks))
    perms = [np.arange(V)]
    for _ in range(order - 1):
        perms.append(gen[perms[-1]])
    return np.array(perms)[::power]


def assert_close(D, R, what):
    err = np.abs(D - R).max() / max(1.0, np.abs(R).max())
    assert err < RTOL, f"{what}: relative error {err:.3g}"


@pytest.mark.parametrize("N, K", [(1, 5), (7, 31), (8, 32), (9, 33)])
def test_matches_reference(device, rng, N, K):
    V = 12
    perms = cyclic_group(V, [1, 3, 4, 4])  # orbits of sizes 1, 3, 4, 4: order 12
    H = sparse_histograms(rng, N, V, K)
    D = clock_match(H, perms, device=device)
    R = clock_match_reference(H, perms)
    assert D.shape == (N, N) and D.dtype == np.float64
    assert_close(D, R, f"N={N} K={K}")
    np.testing.assert_allclose(D, D.T, atol=1e-5, err_msg="a group of permutations gives symmetric D")
    assert np.abs(np.diag(D)).max() < 1e-5, "a shape is at distance 0 from itself"


def test_identity_is_plain_sum(device, rng):
    N, V, K = 6, 9, 20
    H = sparse_histograms(rng, N, V, K)
    D = clock_match(H, np.arange(V)[None], device=device)
    R = np.array([[np.trace(view_distance_matrix(H[a], H[b])) for b in range(N)] for a in range(N)])
    assert_close(D, R, "identity")


@pytest.mark.parametrize("N, block", [(43, None), (44, 23)])
def test_many_thread_blocks(device, rng, N, block):
    # the 24-view block of 43 shapes in one chunk is 258 row groups of 4 = 17 supertile
    # rows of 16: full groups of 8 supertile rows, a partial one, ragged edges; chunks of
    # 23 shapes start the 6-view block's rows in the middle of a row group
    V, K = 30, 6
    # 11 permutations, blocks of 24 and 6; no identity, so that even a shape's distance
    # to itself needs every entry of its diagonal block
    perms = cyclic_group(V, [24, 6], power=2)[1:]
    H = sparse_histograms(rng, N, V, K, density=0.5)
    D = clock_match(H, perms, device=device, block=block)
    R = clock_match_reference(H, perms)
    assert_close(D, R, f"N={N}")


def test_not_a_group(device, rng):
    # one cyclic shift without its inverse: D[a, b] != D[b, a] in general, both exact
    N, V, K = 5, 7, 16
    perms = np.array([np.roll(np.arange(V), 1), np.roll(np.arange(V), 3)])
    H = sparse_histograms(rng, N, V, K, empty=0.0)
    H[0] = rng.integers(0, 3, (V, K))
    D = clock_match(H, perms, device=device)
    R = clock_match_reference(H, perms)
    assert_close(D, R, "non-group")
    assert np.abs(R - R.T).max() > 1e-3, "test data should make the asymmetry visible"


def test_row_chunks_do_not_change_result(device, rng):
    N, V, K = 11, 12, 24
    perms = cyclic_group(V, [2, 4, 6])
    H = sparse_histograms(rng, N, V, K)
    full = clock_match(H, perms, device=device)
    for block in (1, 2, 5):
        np.testing.assert_array_equal(clock_match(H, perms, device=device, block=block), full,
                                      err_msg=f"block={block}")


def test_rotated_copy_is_at_distance_zero(device, rng):
    # shape 1 is shape 0 with its views permuted by a group element: distance 0
    V, K = 12, 40
    perms = cyclic_group(V, [3, 3, 6])
    H = sparse_histograms(rng, 3, V, K)
    H[0] = rng.integers(0, 4, (V, K))
    H[1] = H[0][np.argsort(perms[2])]  # H[1, perms[2, v]] = H[0, v]
    D = clock_match(H, perms, device=device)
    assert abs(D[0, 1]) < 1e-6 and abs(D[1, 0]) < 1e-6
    assert D[0, 2] > 1.0


@needs_warp_cpu
@needs_opencl
def test_warp_equals_opencl(rng):
    N, V, K = 13, 24, 50
    perms = cyclic_group(V, [6, 6, 12])
    H = sparse_histograms(rng, N, V, K)
    a = clock_match(H, perms, device="cpu")
    b = clock_match(H, perms, device="opencl")
    # same thread mapping and summation order: agreement to rounding of the division
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)
    # query vs set, sizes off the 4-wide groups
    B = sparse_histograms(rng, 7, V, K)
    a = clock_match(H[:5], perms, H_b=B, device="cpu")
    b = clock_match(H[:5], perms, H_b=B, device="opencl")
    np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7)


# ------------------------------------------------------------------ query set vs set

@pytest.mark.parametrize("Na, Nb, K", [(1, 2, 5), (3, 7, 31), (5, 17, 33), (4, 1, 32)])
def test_cross_matches_reference(device, rng, Na, Nb, K):
    # Nb * s straddles the 4-wide column groups; 17 shapes of the 24-view block are
    # 102 column groups, past the 64-wide (16-group) tiles
    V = 30
    perms = cyclic_group(V, [24, 6], power=2)[1:]  # 11 permutations, no identity
    A = sparse_histograms(rng, Na, V, K, density=0.4)  # shape 0 of each set has no features
    B = sparse_histograms(rng, Nb, V, K, density=0.4)
    D = clock_match(A, perms, H_b=B, device=device)
    R = clock_match_reference(A, perms, H_b=B)
    assert D.shape == (Na, Nb) and D.dtype == np.float64
    assert_close(D, R, f"Na={Na} Nb={Nb} K={K}")
    # the stacked all-pairs computation's off-diagonal block, bit for bit
    S = clock_match(np.concatenate([A, B]), perms, device=device)
    np.testing.assert_array_equal(D, S[:Na, Na:])


def test_cross_not_a_group(device, rng):
    # no inverses in perms: D[a, b] uses perms as given, never the transposed sums
    V, K = 7, 16
    perms = np.array([np.roll(np.arange(V), 1), np.roll(np.arange(V), 3)])
    A = sparse_histograms(rng, 3, V, K, empty=0.0)
    B = sparse_histograms(rng, 6, V, K, empty=0.0)
    A[0], B[0] = rng.integers(0, 3, (V, K)), rng.integers(0, 3, (V, K))
    D = clock_match(A, perms, H_b=B, device=device)
    assert_close(D, clock_match_reference(A, perms, H_b=B), "cross, non-group")
    Dt = clock_match(B, perms, H_b=A, device=device)
    assert np.abs(D - Dt.T).max() > 1e-3, "test data should make the asymmetry visible"
    assert_close(Dt, clock_match_reference(B, perms, H_b=A), "cross, non-group, swapped")


@pytest.mark.parametrize("block", [None, 23])
def test_cross_many_thread_blocks(device, rng, block):
    # 43 row shapes of the 24-view block: 17 supertile rows (a full group of 8 and a
    # partial one); chunks of 23 start the 6-view block's rows inside a row group
    V, K = 30, 6
    perms = cyclic_group(V, [24, 6], power=2)[1:]
    A = sparse_histograms(rng, 43, V, K, density=0.5)
    B = sparse_histograms(rng, 9, V, K, density=0.5)
    D = clock_match(A, perms, H_b=B, device=device, block=block)
    assert_close(D, clock_match_reference(A, perms, H_b=B), f"43 x 9, block={block}")


def test_cross_row_chunks_and_self(device, rng):
    N, V, K = 11, 12, 24
    perms = cyclic_group(V, [2, 4, 6])
    A = sparse_histograms(rng, N, V, K)
    B = sparse_histograms(rng, 6, V, K)
    full = clock_match(A, perms, H_b=B, device=device)
    for block in (1, 2, 5):
        np.testing.assert_array_equal(clock_match(A, perms, H_b=B, device=device, block=block), full,
                                      err_msg=f"block={block}")
    # one set passed twice: every pair formed, the same numbers as the triangle kernel's
    np.testing.assert_array_equal(clock_match(A, perms, H_b=A, device=device), clock_match(A, perms, device=device))


def test_cross_empty_sets(device, rng):
    perms = cyclic_group(4, [4])
    A = sparse_histograms(rng, 3, 4, 5)
    assert clock_match(A, perms, H_b=A[:0], device=device).shape == (3, 0)
    assert clock_match(A[:0], perms, H_b=A, device=device).shape == (0, 3)
    # no words: every view empty, every distance 0
    np.testing.assert_array_equal(clock_match(np.zeros((2, 4, 0)), perms, H_b=np.zeros((3, 4, 0)),
                                              device=device), np.zeros((2, 3)))


@pytest.mark.parametrize("symmetries", [24, 48])
def test_cmbof_distances_cross_is_block_of_stacked(device, rng, symmetries):
    from canonforms.retrieval.cmbof import CMBOF, mirror_permutations
    from canonforms.retrieval.views import rotation_permutations

    nv = 66 if symmetries == 24 else 132
    A = rng.integers(0, 3, size=(3, nv, 5)).astype(np.float32)
    B = rng.integers(0, 3, size=(4, nv, 5)).astype(np.float32)
    A[0, 5:40] = 0  # empty views
    B[1] = 0  # a shape with no features
    cm = CMBOF(symmetries=symmetries, device=device, progress=False)
    D = cm.distances(A, B)
    assert D.shape == (3, 4) and cm.timings_["match_pairs"] == 12
    S = cm.distances(np.concatenate([A, B]))
    np.testing.assert_allclose(D, S[:3, 3:], rtol=1e-7, atol=1e-7)
    R = clock_match_reference(A[:, :66], rotation_permutations(), H_b=B[:, :66])
    if symmetries == 48:
        R = np.minimum(R, clock_match_reference(A, mirror_permutations(), H_b=B) / 2)
    assert_close(D, R, f"CMBOF cross, {symmetries} symmetries")


def test_view_distance_cases():
    h = np.array([[1.0, 2.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 4.0], [2.0, 0.0, 1.0]])
    Dv = view_distance_matrix(h, h)
    assert Dv[1, 1] == 0.0, "two empty views match"
    assert Dv[0, 1] == 1.0 and Dv[1, 2] == 1.0, "an empty view matches only an empty view"
    assert Dv[0, 2] == 1.0, "disjoint words"
    np.testing.assert_allclose(np.diag(Dv), 0.0, atol=1e-15)
    np.testing.assert_allclose(Dv[0, 3], 1.0 - 1.0 / 3.0)  # min sum 1, max(sum) 3
    np.testing.assert_allclose(Dv[2, 3], 1.0 - 1.0 / 4.0)
    np.testing.assert_array_equal(Dv, Dv.T)


def test_empty_views_on_device(device):
    # both empty -> 0, exactly one empty -> 1, on the kernel path too
    H = np.zeros((3, 2, 4), np.float32)
    H[1, 0] = [1, 0, 2, 0]
    H[2, :] = [[0, 1, 0, 0], [3, 0, 0, 1]]
    D = clock_match(H, np.arange(2)[None], device=device)
    np.testing.assert_allclose(D, [[0, 1, 2], [1, 0, 2], [2, 2, 0]], atol=1e-7)


def test_view_blocks():
    perms = cyclic_group(10, [1, 4, 5])
    assert [b.tolist() for b in view_blocks(perms)] == [[0], [1, 2, 3, 4], [5, 6, 7, 8, 9]]


@pytest.mark.parametrize(
    "H, perms, kwargs, match",
    [
        (np.ones((2, 3)), np.zeros((1, 3), int), {}, "H must be"),
        (-np.ones((2, 3, 4)), np.zeros((1, 3), int), {}, "non-negative"),
        (np.full((2, 3, 4), np.nan), np.zeros((1, 3), int), {}, "NaN"),
        (np.ones((2, 3, 4)), np.zeros((1, 4), int), {}, "perms must be"),
        (np.ones((2, 3, 4)), np.full((1, 3), 3), {}, "index views"),
        (np.ones((2, 3, 4)), np.zeros((1, 3)), {}, "integer"),
        (np.ones((2, 3, 4)), np.zeros((1, 3), int), {"block": 0}, "block"),
        (np.ones((2, 3, 4)), np.zeros((1, 3), int), {"H_b": np.ones((2, 4, 4))}, "H_b has 4 views"),
        (np.ones((2, 3, 4)), np.zeros((1, 3), int), {"H_b": np.ones((2, 3, 5))}, "H_b has 5 words"),
        (np.ones((2, 3, 4)), np.zeros((1, 3), int), {"H_b": np.ones((3, 4))}, "H_b must be"),
        (np.ones((2, 3, 4)), np.zeros((1, 3), int), {"H_b": -np.ones((2, 3, 4))}, "H_b must be non-negative"),
        (np.ones((2, 3, 4)), np.zeros((1, 3), int), {"H_b": np.ones((2, 3, 4)), "block": 1.5}, "block"),
    ],
)
def test_bad_input(H, perms, kwargs, match):
    with pytest.raises(ValueError, match=match):
        clock_match(H, perms, device="cpu", **kwargs)
