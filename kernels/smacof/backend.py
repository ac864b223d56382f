"""The interface the SMACOF operators drive: one :class:`typing.Protocol` both backends satisfy.

:class:`~canonforms.kernels.smacof.GuttmanOperator` and
:class:`~canonforms.kernels.smacof.NonmetricOperator` hold no device code:
they call a backend -- :class:`~.warp_backend.WarpBackend` (Warp CPU and CUDA)
or :class:`~.opencl_backend.OpenCLBackend` -- through the methods below.
Buffers are opaque to the operators (``warp.array`` or ``pyopencl.Buffer``).
Every launch after :meth:`SmacofBackend.scratch` reads the on-device run
state (``-1`` while running, else the iterate the stopping rule stopped at)
and returns at once once the run has stopped, so a host loop may issue
passes past convergence. A new backend implements this protocol (and, for
the pair-list non-metric form, :class:`PairsBackend`); tests check both
existing ones against it.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["SmacofBackend", "PairsBackend", "backend_for"]


@runtime_checkable
class SmacofBackend(Protocol):
    """Device buffers and launches of the metric and matrix-form non-metric SMACOF."""

    n: int

    # ----------------------------------------------------------------- buffers
    def matrix(self, A32: np.ndarray) -> Any:
        """An ``(n, n)`` float32 matrix on the device, copied from ``A32``."""

    def empty_matrix(self) -> Any:
        """A zeroed ``(n, n)`` float32 matrix."""

    def config(self, X32: np.ndarray | None = None) -> Any:
        """An ``(n, 3)`` float32 configuration (zeroed when ``X32`` is None)."""

    def scratch(self, n_hist: int) -> None:
        """Row statistics, a stress history of ``n_hist`` iterates and the run state."""

    def f32(self, a: np.ndarray) -> Any:
        """A float32 vector copied from ``a``."""

    def i32(self, a: np.ndarray) -> Any:
        """An int32 vector copied from ``a``."""

    def empty_f32(self, m: int) -> Any:
        """An uninitialised float32 vector of ``max(m, 1)`` entries."""

    def assign_f32(self, dst: Any, host: np.ndarray) -> None:
        """Overwrite ``dst`` with ``host`` (float32)."""

    def copy(self, dst: Any, src: Any) -> None:
        """Device copy ``dst <- src``."""

    def host_f32(self, a: Any) -> np.ndarray:
        """``a`` copied to a float32 numpy vector."""

    # ----------------------------------------------------------------- metric passes
    def reset_state(self) -> None:
        """Mark the run as running (state ``-1``)."""

    def step(self, D: Any, W: Any | None, X_in: Any, scale: float, X_out: Any) -> None:
        """One Guttman pass: ``X_out = scale * B(X_in) X_in`` and the row statistics of ``X_in``."""

    def matvec(self, A: Any, Y: Any, X_out: Any) -> None:
        """``X_out = A @ Y`` (the ``V+`` product of weighted SMACOF)."""

    def reduce(self, it: int, max_iter: int, rtol: float, stress1: bool = False) -> None:
        """Sum the row statistics into history row ``it`` and apply the stopping rule."""

    def read_state(self) -> int:
        """The run state (``-1``: running; else the final iterate); synchronises."""

    def read_history(self, m: int) -> np.ndarray:
        """The first ``m`` rows of the stress history, ``(m, 2)`` float64."""

    def read_config(self, X: Any) -> np.ndarray:
        """A configuration copied to the host, ``(n, 3)`` float64."""

    def sync(self) -> None:
        """Wait for every launch issued so far."""

    # ----------------------------------------------------------------- non-metric (sorted pairs)
    def nm_setup(self, pairs: Any) -> None:
        """Upload a :class:`~canonforms.kernels.smacof.SortedPairs` and allocate the group buffers."""

    def nm_scratch(self, G: int) -> None:
        """The PAVA block stack and info for ``G`` groups."""

    def nm_gather(self, X: Any) -> None:
        """Per tie group the sum of the distances ``d_ij(X)``."""

    def nm_pava(self, target_ss: float, *, X: Any | None = None, mode: int = 1, gsum: Any | None = None,
                gw: Any | None = None, gfit: Any | None = None) -> None:
        """Pool-adjacent violators over the group sums, normalised to ``target_ss``."""

    def nm_scatter(self, gfit: Any, M: Any) -> None:
        """Scatter the group disparities into the symmetric matrix ``M``."""

    def group_sums(self, y: Any, w: Any | None, starts: Any, grouped: int, G: int, gsum: Any, gw: Any) -> None:
        """Weighted sums and weights per group (the standalone isotonic regression)."""

    def ungroup(self, starts: Any, grouped: int, G: int, gfit: Any, out: Any) -> None:
        """``out[p] = gfit[group of p]``."""


@runtime_checkable
class PairsBackend(SmacofBackend, Protocol):
    """A backend that also runs the Guttman pass in pair order (needs float atomics)."""

    def nm_reset_pairs(self) -> None:
        """Clear the pair-order accumulators."""

    def nm_guttman(self, X_in: Any, gfit: Any) -> None:
        """``B(X) X`` in pair order with the group disparities ``gfit``, and the stress sums."""

    def nm_finish(self, X_out: Any, it: int, max_iter: int, rtol: float) -> None:
        """``X_out = B(X) X / n``, record the stress of iterate ``it``, stopping rule on Stress-1."""


def backend_for(dev, n: int, tuning) -> SmacofBackend:
    """The backend of a resolved device: Warp for ``cpu``/``cuda``, OpenCL for ``opencl``."""
    if dev.is_warp:
        from .warp_backend import WarpBackend

        return WarpBackend(dev, n, tuning)
    from .opencl_backend import OpenCLBackend

    return OpenCLBackend(dev, n, tuning)
