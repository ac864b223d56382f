"""Canonical forms of a disconnected mesh: one connected component at a time.

Geodesics between components are infinite and an unfolding spreads them apart
without bound, so a method embeds each component on its own; this module
gathers the pieces back in the input's arrangement.
"""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh

__all__ = ["per_component"]


def per_component(mesh: Mesh, form, min_vertices: int = 4, *, align: bool = False) -> np.ndarray:
    """Run ``form(V, F) -> (n_c, 3)`` on each connected component of ``mesh`` and gather the results.

    Geodesics between components are infinite, so one embedding of the whole
    mesh would rest on an arbitrary fill value; instead each component gets
    its own canonical form, aligned onto its own place in the input (the
    guided forms of constrained MDS and Lian end with a rigid fit onto their
    input), which keeps the input's arrangement of the pieces.
    ``align=True`` is for a ``form`` that does not: each component's form is
    then moved by the rigid motion (Kabsch, no reflection) that best carries
    it onto its input vertices; a connected mesh's form is returned as
    ``form`` gives it.  Components of
    fewer than ``min_vertices`` vertices, and vertices in no face, keep
    their input positions.
    """
    from ..meshops import connected_components
    from ..procrustes import procrustes

    V, F = mesh.vertices, mesh.faces
    n_comp, label = connected_components(mesh)
    if n_comp == 1 and np.all(label == 0):
        return form(V, F)
    X = V.copy()
    face_comp = label[F[:, 0]]
    for c in range(n_comp):
        vc = np.flatnonzero(label == c)
        if vc.size < min_vertices:
            continue
        remap = np.full(len(V), -1, dtype=np.int64)
        remap[vc] = np.arange(vc.size)
        Xc = form(V[vc], remap[F[face_comp == c]])
        X[vc] = procrustes(V[vc], Xc).apply(Xc) if align else Xc
    return X
