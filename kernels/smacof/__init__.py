"""SMACOF on a device: Guttman-transform kernels (Warp, OpenCL twin), operators and their backends.

Data: a dense dissimilarity matrix ``D (n, n) float32`` resident on the
device, a configuration ``X (n, 3) float32``, optional dense weights
``W (n, n) float32`` and, for weighted problems, the Moore-Penrose inverse
``V+ (n, n) float32`` of the weight Laplacian (computed once on the host in
float64).

The package, by job:

:mod:`.passes`
    the Guttman pass factory (compile-time forms: rows a block, columns a
    trip, compensation, fast math), the ``V+`` product, the on-device
    stress reduction and stopping rule;
:mod:`.nonmetric_kernels`
    tie groups, pool-adjacent violators and the pair-order Guttman pass;
:mod:`.backend`
    :class:`SmacofBackend`, the :class:`typing.Protocol` the operators drive,
    implemented by :mod:`.warp_backend` and :mod:`.opencl_backend`;
:mod:`.operator`
    :class:`GuttmanOperator` (metric SMACOF) and the shared iteration loop;
:mod:`.nonmetric`
    :class:`SortedPairs`, :class:`NonmetricOperator`, :func:`isotonic_regression`;
:mod:`.tuning`
    :class:`SmacofTuning`, the frozen settings of the CUDA pass and the
    non-metric update.

Accuracy: thread sums are float32 (Kahan-compensated where one thread walks a
whole row, as on the Warp CPU), block sums a tree reduction, sums over rows
float64. Measured against float64 numpy (``tests/test_smacof.py``): relative
error of ``B X`` and of the stress below ``1e-5`` for ``n`` up to a few
thousand, on every backend.
"""

from .backend import PairsBackend, SmacofBackend, backend_for
from .nonmetric import NonmetricOperator, SortedPairs, isotonic_regression
from .operator import GuttmanOperator, guttman_step
from .passes import guttman_pass_kernel, matvec_pass_kernel
from .tuning import GUTTMAN_ROWS, GUTTMAN_THREADS, SmacofTuning

__all__ = [
    "GUTTMAN_ROWS",
    "GUTTMAN_THREADS",
    "GuttmanOperator",
    "NonmetricOperator",
    "PairsBackend",
    "SmacofBackend",
    "SmacofTuning",
    "SortedPairs",
    "backend_for",
    "guttman_pass_kernel",
    "guttman_step",
    "isotonic_regression",
    "matvec_pass_kernel",
]
