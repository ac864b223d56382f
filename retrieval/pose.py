"""Normalisation and pose normalisation of triangle meshes for view-based retrieval.

CM-BOF (Lian et al. 2013) renders every shape in a normalised pose:

1. **Normalisation**: the area-weighted surface centroid goes to the origin
   and the largest vertex distance from it becomes 1, so every shape fits the
   view volume ``[-1, 1]^3``.
2. **Pose** by two candidates:

   * **PCA** of the surface (continuous PCA: the exact second moments of the
     triangles, uniform density over the surface area, not of the vertices;
     the vertex PCA of the paper's summary depends on the sampling density);
   * **rectilinearity** (Lian, Rosin and Sun 2010): the rotation minimising
     the total projected face area on the three coordinate planes,
     ``sum_f A_f (|n_x| + |n_y| + |n_z|)``, searched coarse to fine
     (:mod:`canonforms.retrieval.rectilinearity`, re-exported here);

   and, as the original does, keeps the candidate whose three principal
   views (``+x``, ``+y``, ``+z``; the opposite views have the same
   silhouettes) cover fewer pixels in total.

Every function returns the rotation, so the pose of a shape can be reapplied.
Conventions: ``X = scale * (V - centre) @ R.T``, i.e. the rows of ``R`` are the
new axes expressed in the old coordinates; all rotations are proper
(``det R = +1``), so a mirrored shape stays mirrored (clock matching with the
48 symmetries deals with mirrors).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from canonforms.canon.mesh import Mesh, as_vertices
from canonforms.canon.meshops import normalize

from .rectilinearity import (
    SCORERS,
    PoseTuning,
    _areas,
    _check,
    projected_area,
    rectilinearity,
    rectilinearity_rotation,
)

__all__ = [
    "Pose",
    "PoseTuning",
    "surface_centroid",
    "surface_moments",
    "normalise",
    "pca_rotation",
    "projected_area",
    "rectilinearity",
    "rectilinearity_rotation",
    "view_coverage",
    "pose_normalise",
]

POSE_METHODS = ("auto", "pca", "rectilinearity")




def surface_centroid(V, F) -> np.ndarray:
    """Area-weighted centroid of the surface.

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    c : (3,) float64
        ``sum_f A_f g_f / sum_f A_f`` with ``g_f`` the triangle centroids: the
        centre of mass of the surface with uniform area density.  Falls back to
        the vertex mean when the total area is zero.
    """
    V, F = _check(V, F)
    _, A = _areas(V, F)
    total = A.sum()
    if not total > 0:
        return V.mean(axis=0)
    g = V[F].mean(axis=1)  # (m, 3)
    return (A[:, None] * g).sum(axis=0) / total


def surface_moments(V, F) -> tuple[np.ndarray, np.ndarray]:
    """Exact second and third moments of the surface about the origin (uniform area density).

    Parameters
    ----------
    V : (n, 3) float64
    F : (m, 3) int64

    Returns
    -------
    C : (3, 3) float64
        ``E[x x^T]``; per triangle ``(a a^T + b b^T + c c^T + s s^T) / 12``,
        ``s = a + b + c``.
    m3 : callable
        ``m3(e)`` gives ``E[(x . e)^3]`` for unit vectors ``e (k, 3)`` -> ``(k,)``; per
        triangle the complete homogeneous polynomial ``h_3(a.e, b.e, c.e) / 10``.
    """
    V, F = _check(V, F)
    _, A = _areas(V, F)
    total = A.sum()
    w = A / total if total > 0 else np.full(A.shape, 1.0 / A.size)
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    s = a + b + c
    C = np.einsum("m,mi,mj->ij", w, a, a) + np.einsum("m,mi,mj->ij", w, b, b)
    C += np.einsum("m,mi,mj->ij", w, c, c) + np.einsum("m,mi,mj->ij", w, s, s)
    C /= 12.0

    def m3(e):
        e = np.atleast_2d(np.asarray(e, dtype=np.float64))
        x, y, z = a @ e.T, b @ e.T, c @ e.T  # (m, k)
        # h_3(x, y, z): the sum of all ten monomials of degree 3
        # via h_3 = e_1 h_2 - e_2 h_1 + e_3 (elementary symmetric e_k)
        e1, e2 = x + y + z, x * y + y * z + z * x
        h3 = e1 * (x * x + y * y + z * z + e2) - e2 * e1 + x * y * z
        return w @ h3 / 10.0

    return C, m3


def normalise(mesh: Mesh) -> tuple[Mesh, np.ndarray, float]:
    """Move the surface centroid to the origin and scale the largest radius to 1.

    The retrieval frameworks' first step; a thin wrapper of
    :func:`canonforms.canon.meshops.normalize` that returns the multiplicative
    scale.

    Parameters
    ----------
    mesh : Mesh

    Returns
    -------
    normalised : Mesh
        Same faces, vertices ``scale * (V - centre)``.
    centre : (3,) float64
        The area-weighted surface centroid (:func:`surface_centroid`).
    scale : float
        ``1 / max_i |V_i - centre|`` over the referenced vertices.

    Raises
    ------
    ValueError
        If ``mesh`` is not a Mesh, or all its vertices coincide.
    """
    if not isinstance(mesh, Mesh):
        raise ValueError(f"normalise needs a canonforms Mesh, got {type(mesh).__name__}")
    out, c, r = normalize(mesh)
    return out, c, 1.0 / r


def pca_rotation(V, F) -> np.ndarray:
    """Rotation onto the principal axes of the surface (continuous PCA about the origin).

    Parameters
    ----------
    V : (n, 3) float64
        Vertices, already centred (e.g. by :func:`normalise`).
    F : (m, 3) int64

    Returns
    -------
    R : (3, 3) float64
        Proper rotation (``det R = +1``) whose rows are the new ``x, y, z`` axes.

    Notes
    -----
    Axes are ordered by decreasing variance (``x`` the largest).  The signs of
    the first two axes make the third moment ``E[(x . e)^3]`` non-negative (a
    zero moment falls back to making the axis' largest component positive);
    the third axis is ``e_1 x e_2``, so that the result is a rotation: a
    mirrored shape's pose is therefore the mirror (through the ``xy`` plane)
    of the original's pose, not the same pose.
    """
    V, F = _check(V, F)
    C, m3 = surface_moments(V, F)
    evals, evecs = np.linalg.eigh(C)
    E = evecs[:, ::-1].T.copy()  # rows, decreasing variance
    mom = m3(E[:2])
    for k in range(2):
        s = np.sign(mom[k])
        if s == 0:
            s = np.sign(E[k, np.argmax(np.abs(E[k]))])
        E[k] *= s
    E[2] = np.cross(E[0], E[1])
    return E




def _render_depth(V, F, directions, *, resolution, device, up=None):
    from canonforms.kernels.raster import render_depth

    return render_depth(V, F, directions, resolution=resolution, device=device, up=up)


def view_coverage(V, F, *, resolution: int = 64, device=None, rotations=None):
    """Pixels covered by the three principal views ``+x, +y, +z`` (the pose criterion).

    Parameters
    ----------
    V : (n, 3) float64
        Normalised vertices (inside the unit ball).
    F : (m, 3) int64
    resolution : int
        Side of each orthographic depth image over ``[-1, 1]^2``.
    device : str, optional
        Where :func:`canonforms.kernels.raster.render_depth` runs.
    rotations : (k, 3, 3) float64, optional
        Score the poses ``V @ R.T`` of each ``R`` instead of ``V`` itself, all
        ``3 k`` views in one render call: the cameras are turned by ``R^T``
        (directions and up vectors) rather than the mesh by ``R``, the same
        images up to float32 rounding of the projection (a pixel on a
        silhouette may flip).

    Returns
    -------
    count : int, or (k,) int64 with ``rotations``
        Pixels with depth below the background value 1, summed over the three views.
    """
    from canonforms.kernels.raster import view_basis

    from .views import view_directions

    V, F = _check(V, F)
    dirs = view_directions()[[0, 2, 4]]
    if rotations is None:
        img = np.asarray(_render_depth(V, F, dirs, resolution=resolution, device=device))
        return int(np.count_nonzero(img < 1.0))
    Rs = np.asarray(rotations, dtype=np.float64)
    if Rs.ndim != 3 or Rs.shape[1:] != (3, 3):
        raise ValueError(f"rotations must be (k, 3, 3), got shape {Rs.shape}")
    B = view_basis(dirs)  # rows (u, w, d) of the three cameras
    # the camera (u, w, d) on V @ R.T sees what the camera (u R, w R, d R) sees on V
    D = (B[None, :, 2] @ Rs).reshape(-1, 3)
    U = (B[None, :, 1] @ Rs).reshape(-1, 3)
    img = np.asarray(_render_depth(V, F, D, resolution=resolution, device=device, up=U))
    return np.count_nonzero(img.reshape(len(Rs), -1) < 1.0, axis=1).astype(np.int64)


@dataclass(frozen=True)
class Pose:
    """A normalisation and pose: ``X = scale * (V - centre) @ rotation.T``.

    Attributes
    ----------
    rotation : (3, 3) float64
        Proper rotation, rows the new axes.
    centre : (3,) float64
        Area-weighted surface centroid of the input.
    scale : float
        ``1 / max radius`` about ``centre``.
    method : {"pca", "rectilinearity"}
        The candidate used.
    coverage : mapping
        Covered pixels of the three principal views per candidate (empty
        unless ``method="auto"`` chose between them).
    """

    rotation: np.ndarray
    centre: np.ndarray
    scale: float
    method: str
    coverage: Mapping[str, int] = field(default_factory=dict)

    def apply(self, V) -> np.ndarray:
        """Vertices ``V (n, 3)`` in this pose, ``(n, 3) float64``."""
        V = as_vertices(V)
        return self.scale * (V - self.centre) @ self.rotation.T


def pose_normalise(
    mesh: Mesh,
    *,
    method: str = "auto",
    resolution: int = 64,
    device=None,
    random_state: Any = 0,
    n_samples: int | None = None,
    n_starts: int | None = None,
    scorer: str = "auto",
    tuning: PoseTuning | None = None,
) -> tuple[Mesh, Pose]:
    """Normalise ``mesh`` and bring it into the CM-BOF pose.

    Parameters
    ----------
    mesh : Mesh
    method : {"auto", "pca", "rectilinearity"}
        ``"auto"`` computes both candidates and keeps the one whose three
        principal views cover fewer pixels (ties go to PCA), as Lian et al. do.
    resolution : int
        Image side for that coverage test.
    device : str, optional
        Renderer device for the coverage test; on a GPU also where the
        rectilinearity search scores its rotations (see ``scorer``).
    random_state, n_samples, n_starts
        Passed to :func:`rectilinearity_rotation` (``None``: its defaults),
        which starts from the PCA frame so that the pose of a rotated copy is
        the same pose.
    scorer : {"auto", "numpy", "device"}
        Passed to :func:`rectilinearity_rotation` with ``device``.
    tuning : PoseTuning, optional
        Passed to :func:`rectilinearity_rotation`.

    Returns
    -------
    posed : Mesh
        Same faces, vertices ``pose.apply(mesh.V)``; the largest radius is 1.
    pose : Pose
    """
    if method not in POSE_METHODS:
        raise ValueError(f"pose method must be one of {POSE_METHODS}, got {method!r}")
    if scorer not in SCORERS:
        raise ValueError(f"scorer must be one of {SCORERS}, got {scorer!r}")
    normalised, centre, scale = normalise(mesh)
    X, F = normalised.V, normalised.F
    R_pca = pca_rotation(X, F)
    cands: dict[str, np.ndarray] = {}
    if method in ("auto", "pca"):
        cands["pca"] = R_pca
    if method in ("auto", "rectilinearity"):
        kw = {k: v for k, v in (("n_samples", n_samples), ("n_starts", n_starts)) if v is not None}
        cands["rectilinearity"] = rectilinearity_rotation(X, F, random_state=random_state, start=R_pca,
                                                          device=device, scorer=scorer, tuning=tuning,
                                                          **kw)
    coverage: dict[str, int] = {}
    if len(cands) > 1:
        # both candidates' three views in one render call
        counts = view_coverage(X, F, resolution=resolution, device=device, rotations=np.stack(list(cands.values())))
        coverage = {name: int(n) for name, n in zip(cands, counts)}
        chosen = min(cands, key=lambda k: (coverage[k], k != "pca"))
    else:
        chosen = next(iter(cands))
    R = cands[chosen]
    pose = Pose(rotation=R, centre=centre, scale=scale, method=chosen, coverage=coverage)
    return mesh.with_vertices(X @ R.T), pose
