"""Every numerical epsilon of canonforms, in one named object.

Change a value with ``dataclasses.replace(TOL, ...)`` passed where a function
takes ``tol=``, never by editing a literal inside an algorithm.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Tolerances:
    #: a face whose area is below ``degenerate_area * mean_edge_length**2`` is degenerate
    degenerate_area: float = 1e-12
    #: clamp for edge lengths and cotangent angles (Pickup's MATLAB code uses 1e-8)
    clamp: float = 1e-8
    #: largest |cot| allowed in the cotangent Laplacian (an angle of about 1e-8 rad)
    max_cot: float = 1e8
    #: relative float32 tolerance stated for kernels that accumulate in float32
    float32_rel: float = 1e-4
    #: geodesic propagation replaces a distance only when it drops by more than this (relative)
    geodesic_rtol: float = 1e-6
    #: MDS inputs: largest |D - D.T| and |D_ii|, relative to max |D|, accepted as symmetric / zero
    symmetric_rel: float = 1e-6
    #: device classical scaling: stop when every wanted Ritz residual ||B v - lambda v|| <= this * |lambda_1|
    subspace_rtol: float = 1e-6


TOL = Tolerances()
