"""Row 15 of the paper's tables: maximum variance unfolding with a locally-linear detail term.

Liu, Lian & Xiao (2017) unfold a mesh by maximum variance unfolding
(Weinberger & Saul 2006): maximise the total variance of the vertices
``sum_i |x_i - c|^2`` while every edge keeps its length, plus a
locally-linear-embedding (LLE) reconstruction term weighted by ``alpha`` that
keeps surface detail (``|(I - W) X|^2`` with 1-ring LLE weights ``W`` of the
input, :func:`canonforms.canon.unfold.lle_weights`).  The paper solves a
semidefinite programme, which does not scale past a few hundred vertices
(about 8 minutes a 1,500-vertex model there).

Here it is solved in 3-D coordinates in two stages:

1. **large-scale unfolding** (host, :func:`canonforms.canon.unfold_global.distance_local_global`):
   projective dynamics for the edge-length constraints (local step: each
   edge's target vector of its rest length along its current direction;
   global step: one prefactored sparse solve) with the spread
   ``mu sum_i |x_i - c|^2``, ``mu = kappa * lambda_2``, and the LLE penalty
   ``alpha |(I - W) X|^2`` in the global matrix; then the uniform scale that
   best restores the edge lengths;
2. **projected-gradient refinement** (the kernel,
   :func:`canonforms.canon.unfold.unfold`): ``iterations`` ascent steps on
   ``variance - alpha |(I - W) X|^2`` (none by default), ``settle`` Jacobi
   sweeps onto the edge equalities and the 2-ring lower bounds, then the
   polish: Chebyshev-accelerated sweeps onto the edges alone until the
   largest relative edge error is ``<= tol`` or ``max_polish`` sweeps ran.
   (The lower bounds stay out of the polish: on the regions the large-scale
   stage compressed they disagree with the edges, and with them in, the
   averaged sweeps end at a compromise with 10-20 % edge errors.)

Constraints beyond the 1-ring (stage 2): every pair of vertices two edges
apart may not come closer than it is on the input (a lower bound, not an
equality).  A triangle fan can fold onto itself without changing any edge
length (the dihedral angle at an edge is free), which is how edge-only
constraint projection "repairs" stretched edges by crumpling; folding
shortens the 2-ring distances across the fold, so the lower bound forbids
exactly the folds.  (Equality on the 2-ring would fix every dihedral angle
and with it the pose.)  Stage 1 leaves them out: an inactive lower bound
has no restoring force, and with the spread term it would grow without limit.

Edge lengths are kept approximately, not exactly: a closed triangulated
surface is generically rigid in 3-D (Gluck 1975), so any unfolding of a
closed mesh stretches some edges; ``kappa`` trades unfolding against edge
distortion.  After the polish the 1,000-vertex test humanoid's edges hold
to a mean relative error ``<= 5e-3`` and a largest ``<= 0.1``
(tests/test_unfold_methods.py, every backend); over the built-in data set
the mean is 1.1 %, the worst mesh's mean 3.0 % and the largest single edge
0.55 (docs/perf_unfold.md).  The ``tol = 1e-2`` target is met on average,
not on every edge, for the rigidity reason of :mod:`canonforms.canon.unfold`.  The paper's SDP has the same trade hidden in its
projection of a high-dimensional solution to 3-D.

Departures from the paper, all stated: coordinates instead of an SDP; the
2-ring lower bounds; ``kappa`` and ``alpha`` are not the paper's (it has no
such stage) but were searched on the built-in data set (see :func:`liu`).  Needs no
geodesics; no random numbers (deterministic).  :func:`liu_form` refuses a
mesh whose edge graph is disconnected (``ValueError``: the spread would
separate the components without bound); the registered ``liu`` unfolds such
a mesh one connected component at a time.
"""

from __future__ import annotations

import numpy as np

from ..mesh import Mesh
from ..registry import register
from ..unfold import (DistanceConstraints, edge_constraints, edge_scale, lle_penalty, lle_weights, normalise_rms,
                      polish_sweeps, two_ring_pairs, unfold)
from ..unfold_global import distance_local_global

__all__ = ["liu_form"]


def liu_form(V, F, *, alpha: float = 1.0, kappa: float = 0.3, two_ring: bool = True, global_iterations: int = 30,
             iterations: int = 0, eta: float = 0.01, settle: int = 300, tol: float = 1e-2,
             max_polish: int | None = None, lle_reg: float = 1e-3, device=None, tuning=None):
    """Liu et al.'s MVU canonical form of ``(V, F)``; see the module docstring.

    Returns
    -------
    X : (n, 3) float64
        At the input's scale (edge lengths kept), centred at the origin.
    info : UnfoldResult
        Of the refinement stage (``violation``, ``converged``, ...).
    """
    if alpha < 0:
        raise ValueError(f"alpha must be >= 0, got {alpha}")
    if not 0 <= kappa < 1:
        raise ValueError(f"kappa must lie in [0, 1), got {kappa}")
    X, r = normalise_rms(np.asarray(V, dtype=np.float64))
    n = len(X)
    cons = edge_constraints(X, F)
    if two_ring:
        P = two_ring_pairs(F, n)
        lo = np.linalg.norm(X[P[:, 1]] - X[P[:, 0]], axis=1)
        cons = DistanceConstraints.concat(cons, DistanceConstraints.from_lengths(P, lo, lower_only=True))
    Q = lle_penalty(lle_weights(X, F, reg=lle_reg), alpha) if alpha > 0 else None
    E = cons.pairs[np.isfinite(cons.hi)]
    L0 = cons.lo[np.isfinite(cons.hi)]
    # large-scale stage on the edges only: an inactive lower bound gives no restoring force, so with
    # the spread term it would grow without limit
    X = distance_local_global(X, E, L0, np.ones(len(L0)), Q=Q, kappa=kappa, iterations=global_iterations)
    X = X * edge_scale(X, E, L0)
    if Q is not None:
        # explicit ascent is stable while eta * ||A|| stays below about 1
        eta = min(eta, 0.5 / max(float(abs(Q).sum(axis=1).max()), 1e-300))
    if max_polish is None:
        max_polish = polish_sweeps(len(X))
    res = unfold(X, cons, A=Q, a=1.0, eta=eta, iterations=iterations, settle=settle, tol=tol, max_polish=max_polish,
                 device=device, tuning=tuning)
    return (res.X - res.X.mean(axis=0)) * r, res


@register("liu", label="Liu", approximation=(
    "MVU solved in 3-D coordinates (projective-dynamics unfolding, then the projected-gradient kernel) instead of"
    " an SDP; 2-ring lower-bound constraints against folding"))
def liu(mesh: Mesh, *, alpha: float = 1.0, kappa: float = 0.3, two_ring: bool = True, global_iterations: int = 30,
        iterations: int = 0, eta: float = 0.01, settle: int = 300, tol: float = 1e-2, max_polish: int | None = None,
        lle_reg: float = 1e-3, tuning=None, device=None):
    """Liu, Lian & Xiao (2017) maximum-variance-unfolding canonical form.

    Parameters
    ----------
    alpha : float
        Weight of the LLE reconstruction term (default 1; 0 is plain MVU).
        Searched on the built-in data set (0.3, 1, 3; ``bench/tune_unfold.py``,
        docs/perf_unfold.md): CM-BOF FT / DCG, edge error and pose residual
        differ by less than their spread over 3 codebook seeds, so 1 stays.
    kappa : float
        Spread weight of the large-scale stage, as a fraction of the smallest
        non-zero eigenvalue of its system (default 0.3; in ``[0, 1)``).
        Searched on the built-in data set (0.1, 0.3, 0.6, 0.9; docs/perf_unfold.md):
        0.3 has the best CM-BOF FT / DCG beyond their spread over 3 codebook
        seeds; a larger kappa unfolds a little more and stretches more edges,
        and near 1 the limbs are blown apart.
    two_ring : bool
        Add the 2-ring lower-bound constraints (default True).
    global_iterations : int
        Local/global iterations of the large-scale stage (default 30).
    iterations, eta, settle, tol, max_polish :
        Projected-gradient refinement: ascent iterations (default 0: the
        variance ascent of the kernel is a pure dilation that its Jacobi sweeps
        undo only slowly, so by default the kernel only projects the
        large-scale result onto the constraints), step (default 0.01 on the
        shape scaled to unit RMS radius, capped at ``0.5 / ||A||_inf``),
        ``settle``: sweeps onto edges and 2-ring bounds (default 300);
        ``tol``: target largest relative edge error of the polish (default
        1e-2); ``max_polish``: most polish sweeps (default
        :func:`canonforms.canon.unfold.polish_sweeps`: 1,000 per 2,000 vertices).  The polish
        stops at whichever comes first; on articulated meshes at the sweep cap
        (the form is then returned as it stands, see ``info.converged``).
    lle_reg : float
        Gram-matrix regularisation of the LLE weights, relative to its trace (default 1e-3).
    tuning : UnfoldTuning, optional
        Non-algorithmic kernel knobs.

    A disconnected mesh is unfolded one connected component at a time, each
    form moved rigidly onto its component's place in the input
    (:func:`canonforms.canon.methods.components.per_component`); pieces
    of fewer than 4 vertices and vertices in no face stay where they are.
    """
    from .components import per_component

    def form(V, F):
        return liu_form(V, F, alpha=alpha, kappa=kappa, two_ring=two_ring, global_iterations=global_iterations,
                        iterations=iterations, eta=eta, settle=settle, tol=tol, max_polish=max_polish,
                        lle_reg=lle_reg, device=device, tuning=tuning)[0]

    return per_component(mesh, form, align=True)
