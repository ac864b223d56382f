"""The test meshes, said once: every test file takes its meshes from here.

* :func:`icosphere` -- the unit icosphere (``canonforms.canon.meshops``);
* :func:`bent_tube` -- a closed tube bent by some angle at its middle (MDS cases);
* :func:`grid` -- a flat ``nx x ny`` grid with a boundary;
* :func:`flat_mesh`, :func:`jittered_grid` -- a Delaunay triangulation of planar points;
* :func:`obtuse_strip_mesh` -- a strip of obtuse triangles (apex about 136 degrees);
* :func:`two_spheres` -- two disjoint icospheres (disconnected meshes);
* :func:`bumpy` -- a smooth chiral blob (pose normalisation and retrieval cases);
* :func:`spiked_sphere` -- a sphere with six smooth spikes along the axes, at ``SPIKE_TIPS``
  (curvature, conformal factor and feature-point cases);
* ``OCTA_V``, ``OCTA_F`` -- the octahedron (the smallest closed manifold used in I/O tests).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay

from canonforms.canon import Mesh
from canonforms.canon.meshops import icosphere

__all__ = ["OCTA_V", "OCTA_F", "icosphere", "bent_tube", "grid", "flat_mesh", "jittered_grid",
           "obtuse_strip_mesh", "two_spheres", "bumpy", "SPIKE_TIPS", "spiked_sphere"]

OCTA_V = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
OCTA_F = np.array(
    [[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]]
)


def bent_tube(bend_deg, rings=24, seg=10, length=6.0, radius=0.5):
    """A closed tube along z, bent by bend_deg at its middle (one joint, smooth over two rings)."""
    t = np.linspace(0.0, length, rings)
    ang = np.deg2rad(bend_deg)
    # the second half turns about the y axis through the joint at length / 2
    w = np.clip((t - length / 2) / (length / rings * 2) + 0.5, 0.0, 1.0)
    V = []
    for k, tk in enumerate(t):
        a = ang * w[k]
        for s in range(seg):
            phi = 2 * np.pi * s / seg
            p = np.array([radius * np.cos(phi), radius * np.sin(phi), tk - length / 2])
            if tk > length / 2 or a > 0:
                c, si = np.cos(a), np.sin(a)
                p = np.array([c * p[0] + si * p[2], p[1], -si * p[0] + c * p[2]]) if tk >= length / 2 else p
            V.append(p)
    V = np.array(V)
    F = []
    for k in range(rings - 1):
        for s in range(seg):
            a, b = k * seg + s, k * seg + (s + 1) % seg
            c, d = a + seg, b + seg
            F += [[a, b, d], [a, d, c]]
    bottom, top = len(V), len(V) + 1
    Vb = V[:seg].mean(0) - np.array([0, 0, 0.3])
    Vt_ = V[-seg:].mean(0) + (V[-seg:].mean(0) - V[-2 * seg:-seg].mean(0))
    V = np.vstack([V, Vb, Vt_])
    for s in range(seg):
        F.append([bottom, (s + 1) % seg, s])
        o = (rings - 1) * seg
        F.append([top, o + s, o + (s + 1) % seg])
    return Mesh(V, np.array(F))


def grid(nx, ny, size=1.0):
    """Flat ``nx x ny`` grid on ``[0, size]^2``, two triangles a cell (has a boundary)."""
    x, y = np.meshgrid(np.linspace(0, size, nx), np.linspace(0, size, ny), indexing="ij")
    V = np.c_[x.ravel(), y.ravel(), np.zeros(nx * ny)]
    idx = np.arange(nx * ny).reshape(nx, ny)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.r_[np.c_[a, b, c], np.c_[a, c, d]]
    return V, F


def flat_mesh(points2d):
    """Delaunay triangulation of planar points, embedded in z = 0 (a convex domain)."""
    tri = Delaunay(points2d)
    V = np.column_stack([points2d, np.zeros(len(points2d))])
    return V, tri.simplices.astype(np.int64)


def jittered_grid(nx, ny, rng, jitter=0.3):
    x, y = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    P = np.column_stack([x.ravel(), y.ravel()])
    P += rng.uniform(-jitter, jitter, P.shape)
    return P


def obtuse_strip_mesh(nx, ny, dy=0.2):
    """Rows 0.2 apart, odd rows shifted by half a cell (plus end points so the domain is a
    rectangle), each strip triangulated by merging the two rows: apex angles of about 136 degrees."""
    rows, P = [], []
    for j in range(ny):
        xs = np.arange(nx, dtype=float) if j % 2 == 0 else \
            np.concatenate([[0.0], np.arange(nx - 1) + 0.5, [nx - 1.0]])
        rows.append(np.arange(len(P), len(P) + len(xs)))
        P.extend([(x, dy * j, 0.0) for x in xs])
    P = np.array(P)
    F = []
    for j in range(ny - 1):
        b, t = rows[j], rows[j + 1]
        i = k = 0
        while i < len(b) - 1 or k < len(t) - 1:
            if k == len(t) - 1 or (i < len(b) - 1 and P[b[i + 1], 0] <= P[t[k + 1], 0]):
                F.append([b[i], b[i + 1], t[k]])
                i += 1
            else:
                F.append([b[i], t[k + 1], t[k]])
                k += 1
    return P, np.array(F, dtype=np.int64)


def two_spheres():
    V, F = icosphere(1)
    V2 = np.r_[V, V + [5.0, 0.0, 0.0]]
    F2 = np.r_[F, F + len(V)]
    return V, F, V2, F2


def bumpy(seed, sub=3, axes=(1.0, 0.8, 0.6)) -> Mesh:
    """A smooth asymmetric (chiral) blob: trimesh's icosphere with five random Gaussian bumps, stretched."""
    import trimesh

    ico = trimesh.creation.icosphere(sub)
    V, F = np.asarray(ico.vertices), np.asarray(ico.faces)
    rng = np.random.default_rng(seed)
    C = rng.normal(size=(5, 3))
    C /= np.linalg.norm(C, axis=1, keepdims=True)
    a = rng.uniform(0.25, 0.6, 5)
    r = 1 + (a * np.exp(-((V[:, None] - C[None]) ** 2).sum(-1) / (2 * 0.3**2))).sum(1)
    return Mesh(V * r[:, None] * np.asarray(axes), F, name=f"bumpy{seed}")


SPIKE_TIPS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])


def spiked_sphere(subdivisions=3, height=1.5):
    """A sphere with six smooth spikes along the axes (a star-shaped surface): ``(V, F)``."""
    V, F = icosphere(subdivisions)
    d = V / np.linalg.norm(V, axis=1, keepdims=True)
    r = 1.0 + height * np.max(np.clip(d @ SPIKE_TIPS.T, 0, 1) ** 8, axis=1)
    return d * r[:, None], F
