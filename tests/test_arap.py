"""ARAP deformation: analytic cases (identity, rigid motion), the energy invariant, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.canon.arap import ARAP, arap_deform, best_rotations
from canonforms.canon.meshops import icosphere


def _rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


@pytest.fixture(scope="module")
def sphere():
    return icosphere(3)  # 642 vertices


def _top_bottom(V):
    return np.flatnonzero(V[:, 2] > 0.75), np.flatnonzero(V[:, 2] < -0.75)


@pytest.mark.parametrize("soft_weight", [None, 5.0])
def test_unmoved_handles_leave_the_mesh_unchanged(sphere, soft_weight):
    V, F = sphere
    h = np.arange(0, len(V), 11)
    res = ARAP(V, F, h, soft_weight=soft_weight).deform(V[h], init=V, max_iter=5)
    np.testing.assert_allclose(res.vertices, V, atol=1e-12, err_msg="rest handles must keep the rest shape")
    np.testing.assert_allclose(res.rotations, np.broadcast_to(np.eye(3), res.rotations.shape), atol=1e-12)
    assert res.energy[-1][-1] < 1e-20


@pytest.mark.parametrize("soft_weight", [None, 5.0])
def test_rigid_motion_of_all_handles_is_reproduced(sphere, rng, soft_weight):
    V, F = sphere
    R, t = _rotation(rng), rng.normal(size=3)
    h = np.arange(0, len(V), 13)
    res = ARAP(V, F, h, soft_weight=soft_weight).deform(V[h] @ R.T + t, max_iter=5)
    np.testing.assert_allclose(res.vertices, V @ R.T + t, atol=1e-10, err_msg="a rigid handle motion is rigid")
    np.testing.assert_allclose(res.rotations, np.broadcast_to(R, res.rotations.shape), atol=1e-10)


def test_rigid_motion_from_the_rest_pose_converges(sphere, rng):
    # started from the unmoved mesh (not the rigid guess), the iterations still reach the rigid motion
    V, F = sphere
    R, t = _rotation(rng), rng.normal(size=3)
    h = np.arange(0, len(V), 13)
    res = ARAP(V, F, h).deform(V[h] @ R.T + t, init=V, max_iter=300, rtol=0.0)
    np.testing.assert_allclose(res.vertices, V @ R.T + t, atol=1e-5)


@pytest.mark.parametrize("soft_weight", [None, 2.0])
def test_energy_never_increases(sphere, soft_weight):
    V, F = sphere
    top, bot = _top_bottom(V)
    h = np.r_[top, bot]
    T = V[h].copy()
    T[: len(top)] += [1.2, 0.0, 0.3]  # shear the cap sideways: a real non-rigid deformation
    res = ARAP(V, F, h, soft_weight=soft_weight).deform(T, n_steps=3, max_iter=25, rtol=0.0)
    assert len(res.energy) == 3 and res.n_iter == 75
    for e in res.energy:
        assert e[0] > 1e-3, "the deformation is not rigid: the energy must be positive"
        scale = e.max()
        assert np.all(np.diff(e) <= 1e-12 * scale), f"energy rose: {np.diff(e).max()}"
    if soft_weight is None:
        np.testing.assert_allclose(res.vertices[h], T, atol=1e-12, err_msg="hard handles sit on their targets")
    else:
        assert np.abs(res.vertices[h] - T).max() < 0.1


def test_energy_matches_its_definition(sphere, rng):
    V, F = sphere
    h = np.arange(0, len(V), 17)
    solver = ARAP(V, F, h, soft_weight=3.0)
    P = V + 0.05 * rng.normal(size=V.shape)
    R = best_rotations(rng.normal(size=(len(V), 3, 3)))
    T = V[h] + 0.1
    # brute force over directed half-edges
    ref = 0.0
    for (i, j), w in zip(solver.edges, solver.w):
        for a, b in ((i, j), (j, i)):
            ref += 0.5 * w * np.sum((P[a] - P[b] - R[a] @ (V[a] - V[b])) ** 2)
    ref += np.sum(solver.c * np.sum((P[h] - T) ** 2, axis=1))
    assert solver.energy(P, R, T) == pytest.approx(ref, rel=1e-12)


def test_global_step_is_the_minimiser(sphere, rng):
    # the solve must give a stationary point of E(., R): any perturbation raises the energy
    V, F = sphere
    h = np.arange(0, len(V), 9)
    solver = ARAP(V, F, h, soft_weight=1.0)
    R = best_rotations(rng.normal(size=(len(V), 3, 3)))
    T = V[h] + rng.normal(scale=0.1, size=(len(h), 3))
    P = solver.global_step(R, T)
    e0 = solver.energy(P, R, T)
    for _ in range(5):
        assert solver.energy(P + 1e-3 * rng.normal(size=P.shape), R, T) > e0


def test_best_rotations_are_proper(rng):
    S = rng.normal(size=(200, 3, 3))
    S[:50] = -np.abs(S[:50])  # plenty of reflections in the plain polar factor
    R = best_rotations(S)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    # optimality: trace(R S) beats random rotations
    best = np.einsum("kij,kji->k", R, S)
    for _ in range(20):
        Q = best_rotations(rng.normal(size=(200, 3, 3)))
        assert np.all(np.einsum("kij,kji->k", Q, S) <= best + 1e-12)


def test_component_without_handles_stays_put(sphere):
    V, F = sphere
    V2 = np.r_[V, V + [5.0, 0, 0]]
    F2 = np.r_[F, F + len(V)]
    h = np.arange(0, len(V), 7)  # handles on the first sphere only
    res = arap_deform(V2, F2, h, V[h] + [0, 0, 1.0], max_iter=3)
    np.testing.assert_allclose(res.vertices[: len(V)], V + [0, 0, 1.0], atol=1e-9)
    assert np.all(np.isfinite(res.vertices))
    # the free sphere keeps its rigid-guess placement (the guess moved everything by the handles' motion)
    np.testing.assert_allclose(res.vertices[len(V):], V + [5.0, 0, 1.0], atol=1e-9)


def test_bad_input(sphere):
    V, F = sphere
    with pytest.raises(ValueError, match="handle indices"):
        ARAP(V, F, [0, len(V)])
    with pytest.raises(ValueError, match="distinct"):
        ARAP(V, F, [1, 1])
    with pytest.raises(ValueError, match="soft_weight"):
        ARAP(V, F, [0, 1, 2], soft_weight=-1.0)
    with pytest.raises(ValueError, match="soft_weight must be a scalar"):
        ARAP(V, F, [0, 1, 2], soft_weight=[1.0, 2.0])
    with pytest.raises(ValueError, match="weights"):
        ARAP(V, F, [0, 1, 2], weights="mean")
    bad = V.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError):
        ARAP(bad, F, [0, 1, 2])
    solver = ARAP(V, F, [0, 1, 2])
    with pytest.raises(ValueError, match="targets must be"):
        solver.deform(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="NaN"):
        solver.deform(np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="n_steps"):
        solver.deform(V[:3], n_steps=0)
    with pytest.raises(ValueError, match="init"):
        solver.deform(V[:3], init=V[:10])
