"""Row 12 of the paper's tables: the skeleton-driven canonical form (Pickup et al. 2016).

1. Curve skeleton by mesh contraction (Au et al. 2008;
   :func:`canonforms.canon.skeleton.curve_skeleton`): nodes, bones and the
   node every vertex belongs to.
2. A pose-neutral skeleton: metric SMACOF
   (:func:`canonforms.canon.mds.smacof`, the device Guttman kernel) of the
   shortest-path distances along the bones between all nodes.  The start
   is the *straightened* skeleton
   (:func:`canonforms.canon.skeleton.graph.straighten`: from the junction
   owning the most vertices, every branch continues straight along its
   first bone, bone lengths kept), and SMACOF makes ``smacof_max_iter = 3``
   Guttman updates (``rtol = 1e-3`` may stop it earlier).  The straightened
   start already undoes the bends inside a limb; the few updates spread the
   limbs at a junction by the along-skeleton distances between them.
   The result is rigidly aligned to the input skeleton (Kabsch, nodes
   weighted by the vertices they own): the per-bone rotations have no
   twist, so a global rotation left in by SMACOF would reach the mesh only
   approximately.
3. The mesh follows its skeleton: every bone's minimal rotation (old to new
   direction, no twist) drives the triangles assigned to it, and one sparse
   least-squares solve places all vertices (Yan et al. 2008;
   :func:`canonforms.canon.skeleton_deform.skeleton_deform`).

Departures from the MATLAB code: the SMACOF start and update count above
(the MATLAB code starts from the node positions and runs up to 100
updates).  From the posed nodes, SMACOF keeps every limb near its posed
direction; run to convergence from any start, it pushes the many branches
of one junction (an octopus's or spider's legs, a hand's fingers, a
starfish's arms) apart out of their common plane, a symmetry breaking that
the pose decides, and the forms of two poses end up further apart than the
poses themselves (``bench/eval_skeleton.py``; ``docs/perf_skeleton.md``).
The skeleton is extracted on a simplification (``simplify_to``, see
:mod:`canonforms.canon.skeleton`); its chain nodes are smoothed
(``smooth_iterations``, 10 passes), because re-centring on irregular vertex patches leaves a
zig-zag whose bones SMACOF would straighten into spurious rotations; the
alignment above; the simplex's fourth vertex
(:mod:`canonforms.canon.skeleton_deform`).

Because the surface is moved by rotations of its triangles rather than
replaced by an embedding, local detail (edge lengths inside a part,
bumps, fingers of a hand that the skeleton resolves) is kept.

Fallbacks: a skeleton of at most two nodes (a blob or a single segment)
has no pose to undo; the input is returned unchanged.  Disconnected meshes
get a skeleton whose pieces are joined by their shortest Euclidean edges,
so the SMACOF distances are finite.  A mesh with no face, a vertex in no
face, or zero area raises ``ValueError``.
"""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh
from ..registry import register


@register("skeleton", label="Skeleton",
          approximation="the skeleton is extracted on a quadric simplification to 2,000 vertices by default"
                        " (simplify_to); SMACOF starts from the straightened skeleton and makes 3 updates"
                        " (the MATLAB code: node positions, up to 100); chain nodes are Laplacian-smoothed and the SMACOF skeleton is rigidly"
                        " aligned to the input's before the bone rotations are taken; the Yan simplex's fourth"
                        " vertex is Sumner's c / sqrt|c|")
def skeleton(mesh: Mesh, *, device=None, simplify_to=2000, w_shape: float = 1.0, w_sample: float = 1.0,
             smooth_iterations: int = 10, smacof_init: str = "straightened", smacof_rtol: float = 1e-3,
             smacof_max_iter: int = 3):
    """Skeleton-driven canonical form (see the module docstring).

    Parameters
    ----------
    mesh : Mesh
    device : None or str
        Where the SMACOF Guttman transform runs; the contraction, surgery
        and deformation are host sparse linear algebra.
    simplify_to : int or None
        Extract the skeleton on a simplification to about this many vertices
        (default 2000, the paper's resolution); None: the full mesh.  The
        deformation always moves every input vertex.
    w_shape, w_sample : float
        Surgery cost weights (1 and 1 in the MATLAB code).
    smooth_iterations : int
        Laplacian smoothing passes over the skeleton's chain nodes (0: none).
    smacof_init : {"straightened", "nodes"}
        SMACOF start: the straightened skeleton (default) or the node
        positions (the MATLAB code's, with ``smacof_max_iter=100``).
    smacof_rtol, smacof_max_iter : float, int
        SMACOF stopping rule (Pickup's: stop when the stress falls by less
        than ``rtol`` relative) and the most Guttman updates (>= 0; 0: the
        start itself).

    Returns
    -------
    (n, 3) float64 vertex positions, in the input's units and roughly its place.
    """
    from ..mds import smacof
    from ..procrustes import procrustes
    from ..skeleton import curve_skeleton, straighten
    from ..skeleton_deform import skeleton_deform

    if smacof_init not in ("straightened", "nodes"):
        raise ValueError(f"smacof_init must be 'straightened' or 'nodes', got {smacof_init!r}")
    if not isinstance(smacof_max_iter, (int, np.integer)) or smacof_max_iter < 0:
        raise ValueError(f"smacof_max_iter must be an integer >= 0, got {smacof_max_iter!r}")

    sk = curve_skeleton(mesh, simplify_to=simplify_to, w_shape=w_shape, w_sample=w_sample,
                        smooth_iterations=smooth_iterations)
    V = mesh.vertices
    if len(sk.nodes) <= 2:
        return V.copy()
    D = sk.distances()
    np.fill_diagonal(D, 0.0)
    start = straighten(sk.nodes, sk.edges, sk.vertex_to_node) if smacof_init == "straightened" else sk.nodes
    if smacof_max_iter == 0:
        Q = start
    else:
        res = smacof(D, init=start, rtol=smacof_rtol, max_iter=int(smacof_max_iter), device=device)
        Q = np.asarray(res.embedding_, dtype=np.float64)
    # remove the global rotation and translation SMACOF is free to add: per-bone minimal rotations
    # carry no twist, so they reproduce a global rotation only approximately
    owned = np.bincount(sk.vertex_to_node, minlength=len(Q)).astype(np.float64)
    Q = procrustes(sk.nodes, Q, weights=owned, scale=False, reflection=False).apply(Q)
    return skeleton_deform(V, mesh.faces, sk.nodes, Q, sk.edges, sk.vertex_to_node)
