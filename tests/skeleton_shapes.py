"""Test shapes for the skeleton tests: an evenly meshed capsule and a star (a ball with arms)."""

from __future__ import annotations

import numpy as np

from canonforms.canon import Mesh


def capsule(radius: float = 1.0, half_length: float = 3.0, n_around: int = 24) -> Mesh:
    """Closed capsule along z, rings equally spaced in arc length (no sliver band), poles as single vertices."""
    spacing = 2.0 * np.pi * radius / n_around
    cap = 0.5 * np.pi * radius
    total = 2.0 * cap + 2.0 * half_length
    n_rings = max(int(round(total / spacing)) - 1, 3)
    s = np.linspace(0.0, total, n_rings + 2)[1:-1]  # arc length from the bottom pole, poles excluded
    rings = []
    for si in s:
        if si < cap:
            phi = si / radius  # angle from the bottom pole
            r, z = radius * np.sin(phi), -half_length - radius * np.cos(phi)
        elif si > total - cap:
            phi = (total - si) / radius
            r, z = radius * np.sin(phi), half_length + radius * np.cos(phi)
        else:
            r, z = radius, -half_length + (si - cap)
        rings.append((r, z))
    th = 2.0 * np.pi * np.arange(n_around) / n_around
    V = [[0.0, 0.0, -half_length - radius]]
    for k, (r, z) in enumerate(rings):
        off = 0.5 * (k % 2) * (2.0 * np.pi / n_around)
        V += [[r * np.cos(t + off), r * np.sin(t + off), z] for t in th]
    V.append([0.0, 0.0, half_length + radius])
    V = np.array(V)
    F = []
    top = len(V) - 1
    for j in range(n_around):
        F.append([0, 1 + (j + 1) % n_around, 1 + j])
    for k in range(len(rings) - 1):
        a0, b0 = 1 + k * n_around, 1 + (k + 1) * n_around
        for j in range(n_around):
            j1 = (j + 1) % n_around
            if k % 2 == 0:  # ring k+1 is shifted forward by half a step
                F.append([a0 + j, a0 + j1, b0 + j])
                F.append([a0 + j1, b0 + j1, b0 + j])
            else:
                F.append([a0 + j, b0 + j1, b0 + j])
                F.append([a0 + j, a0 + j1, b0 + j1])
    last = 1 + (len(rings) - 1) * n_around
    for j in range(n_around):
        F.append([top, last + j, last + (j + 1) % n_around])
    return Mesh(V, np.array(F))


def star_directions(n_arms: int) -> np.ndarray:
    """Unit arm directions spread over the sphere (fixed, not random)."""
    if n_arms == 3:
        t = 2.0 * np.pi * np.arange(3) / 3
        return np.stack([np.cos(t), np.sin(t), np.zeros(3)], axis=1)
    if n_arms == 4:
        d = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]], dtype=float)
        return d / np.sqrt(3.0)
    if n_arms == 5:
        t = 2.0 * np.pi * np.arange(4) / 4
        d = np.stack([np.cos(t), np.sin(t), np.zeros(4)], axis=1)
        return np.vstack([d, [[0.0, 0.0, 1.0]]])
    raise ValueError("n_arms must be 3, 4 or 5")


def star(n_arms: int = 4, *, body: float = 1.0, arm_radius: float = 0.35, arm_length: float = 2.6,
         n_vertices: int = 2000, grid: int = 64) -> Mesh:
    """A ball with ``n_arms`` straight round-ended arms: marching cubes of a smooth union, simplified."""
    from skimage.measure import marching_cubes

    from canonforms.canon import simplify

    dirs = star_directions(n_arms)
    ext = arm_length + arm_radius + 0.3
    ax = np.linspace(-ext, ext, grid)
    X, Y, Z = np.meshgrid(ax, ax, ax, indexing="ij")
    P = np.stack([X, Y, Z], axis=-1)
    k = 0.25  # smooth-min blend width

    def smin(a, b):
        h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
        return b * (1 - h) + a * h - k * h * (1 - h)

    f = np.linalg.norm(P, axis=-1) - body
    for d in dirs:
        t = np.clip(P @ d, 0.0, arm_length)
        seg = np.linalg.norm(P - t[..., None] * d, axis=-1) - arm_radius
        f = smin(f, seg)
    verts, faces, _, _ = marching_cubes(f, 0.0, spacing=(ax[1] - ax[0],) * 3)
    verts = verts - ext
    m = Mesh(verts, faces[:, ::-1].astype(np.int64))
    return simplify(m, n_vertices)
