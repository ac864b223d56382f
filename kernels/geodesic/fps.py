"""Greedy farthest-point sampling kept on the device (accelerated MDS's landmarks).

:meth:`FarthestRunner.farthest` runs one-row ``sweep`` batches back to back
on the device: the running minimum over the samples and its arg max (ties to
the lowest caller index, as ``numpy.argmax``) are two small kernels, the next
source is read on the device, and on CUDA each sample is one captured graph
whose convergence loop is a conditional while node, so the host waits once,
for the ``(k, n)`` result. Same samples and rows as the row-by-row host loop
of :func:`canonforms.canon.sampling.farthest_point_sampling` (bit-identical on
the Warp CPU, where the loop condition is read on the host).
"""

from __future__ import annotations

import types

import numpy as np

from ..device import warp
from .output import to_host
from .topology import BLOCK_VERTICES
from .update import HALF_BIG_W

__all__ = ["FarthestRunner"]

wp = warp()


@wp.kernel
def sweep_cond_kernel(kbuf: wp.array(dtype=wp.int32), count: wp.array(dtype=wp.int32), max_sweeps: int,
                      irow: wp.array(dtype=wp.int32), cond: wp.array(dtype=wp.int32),
                      sweeps: wp.array(dtype=wp.int32)):
    # the host loop's test on the device: go on while the last sweep had work and the cap is not
    # passed; at the stop, the row's sweep count (negative: stopped by the cap, not converged)
    k = kbuf[0]
    last = count[k - 1]
    if last != 0 and k <= max_sweeps:
        cond[0] = 1
    else:
        cond[0] = 0
        if last != 0:
            sweeps[irow[0]] = 2 - k
        else:
            sweeps[irow[0]] = k - 2


@wp.kernel
def fps_seed_kernel(chosen: wp.array(dtype=wp.int32), irow: wp.array(dtype=wp.int32),
                    inv: wp.array(dtype=wp.int32), block: int, D: wp.array2d(dtype=float),
                    stamp: wp.array2d(dtype=wp.int32)):
    # one thread: the sample of row irow (caller numbering) is the source of the one-row batch
    v = inv[chosen[irow[0]]]
    D[0, v] = 0.0
    stamp[0, v // block] = 1


@wp.kernel
def fps_row_kernel(K: wp.array2d(dtype=float), inv: wp.array(dtype=wp.int32), irow: wp.array(dtype=wp.int32),
                   chosen: wp.array(dtype=wp.int32), res: wp.array2d(dtype=wp.float64),
                   nearest: wp.array(dtype=float), best: wp.array(dtype=float)):
    # caller vertex j: the row into res (BIG -> inf, as emit_kernel), the running minimum over
    # the samples (-inf at a sample: never picked again) and its maximum.  The values are float32
    # ones, so the float32 minimum equals the host's float64 one.
    j = wp.tid()
    i = irow[0]
    d = K[0, inv[j]]
    val = d
    if d >= HALF_BIG_W:
        val = float(wp.inf)
    res[i, j] = wp.float64(val)
    m = wp.min(nearest[j], val)
    if j == chosen[i]:
        m = -float(wp.inf)
    nearest[j] = m
    wp.atomic_max(best, 0, m)


@wp.kernel
def fps_pick_kernel(nearest: wp.array(dtype=float), best: wp.array(dtype=float),
                    irow: wp.array(dtype=wp.int32), chosen: wp.array(dtype=wp.int32)):
    # the next sample: the lowest caller index holding the maximum (numpy.argmax's tie rule);
    # chosen[i + 1] starts at n
    j = wp.tid()
    i = irow[0]
    if nearest[j] == best[0]:
        wp.atomic_min(chosen, i + 1, j)


@wp.kernel
def fps_next_kernel(irow: wp.array(dtype=wp.int32)):
    irow[0] = irow[0] + 1


class FarthestRunner:
    """The device farthest-point sampling of :class:`~canonforms.kernels.geodesic.Propagator`."""

    #: set when a graph capture of one sample failed: later samples run uncaptured
    fps_graph_failed = False

    def farthest(self, start: int, k: int, *, tri: bool = True):
        """Greedy farthest-point sampling from caller vertex ``start``, on the device.

        The same samples and rows as :func:`canonforms.canon.sampling.farthest_point_sampling`
        run row by row through :func:`propagate` (the same one-row ``sweep`` runs, the running
        minimum in float32, which holds the float32 distances exactly, ties to the lowest
        caller index), without a host round trip per row: each sample is reset, seed, the
        sweeps until the work list is empty (``capture_while``), the row written into the
        result, the minimum updated and its arg max taken, all on the device.  On CUDA with
        ``GeodesicTuning.device_fps_graph`` one sample is one captured graph (the convergence loop a
        conditional node), replayed ``k`` times; elsewhere the same launches run uncaptured
        (``capture_while`` then reads its condition on the host).

        Returns ``(idx, D)``: ``(k,)`` int64 samples in caller order, ``(k, n)`` float64 rows
        (``inf`` = not reached); ``None`` when ``GeodesicTuning.device_fps`` is off or this propagator's
        one-row batches do not run the ``sweep`` schedule on Warp (then the caller samples row
        by row).
        """
        if not self.tuning.device_fps or not self.dev.is_warp or self.schedule_for(1) != "sweep":
            return None
        n, d = self.topo.n, self.dev.name
        if not 1 <= k <= n or not 0 <= start < n:
            raise ValueError(f"need 1 <= k <= n = {n} and 0 <= start < n, got k={k}, start={start}")
        inner, _, delta = self._settings("sweep", 1)
        with self._ws_lock:
            ws, max_sweeps = self._sweep_workspace(1, tri, inner, delta)
            # the workspace is this shape's already (n, tri, settings): its sampling scratch and
            # graph are kept per sample count
            f = getattr(ws, "fps", None)
            if f is None or f.k != k:
                f = ws.fps = types.SimpleNamespace(
                    k=k, graph=None,
                    res=wp.empty((k, n), dtype=wp.float64, device=d),
                    nearest=wp.empty(n, dtype=wp.float32, device=d),
                    chosen=wp.empty(k + 1, dtype=wp.int32, device=d),
                    sweeps=wp.zeros(k + 1, dtype=wp.int32, device=d),
                    irow=wp.zeros(1, dtype=wp.int32, device=d),
                    best=wp.zeros(1, dtype=wp.float32, device=d),
                    cond=wp.zeros(1, dtype=wp.int32, device=d))
            first = np.full(k + 1, n, dtype=np.int32)
            first[0] = start
            f.chosen.assign(first)
            f.nearest.fill_(np.inf)
            f.irow.zero_()
            inv = self._wtopo.inv

            def sweeps_until_done():
                self._launch_sweeps(ws)
                wp.launch(sweep_cond_kernel, dim=1, device=d,
                          inputs=[ws.kbuf, ws.count, max_sweeps, f.irow, f.cond, f.sweeps])

            def one_sample():
                # dirty tick 1, as _run_sweep
                self._reset_state(ws, 1)
                f.cond.fill_(1)
                f.best.fill_(-np.inf)
                wp.launch(fps_seed_kernel, dim=1, device=d, inputs=[f.chosen, f.irow, inv, BLOCK_VERTICES, ws.D, ws.stamp])
                wp.capture_while(f.cond, sweeps_until_done)
                wp.launch(fps_row_kernel, dim=n, device=d,
                          inputs=[ws.D, inv, f.irow, f.chosen, f.res, f.nearest, f.best])
                wp.launch(fps_pick_kernel, dim=n, device=d, inputs=[f.nearest, f.best, f.irow, f.chosen])
                wp.launch(fps_next_kernel, dim=1, device=d, inputs=[f.irow])

            run = one_sample
            if self.tuning.device_fps_graph and self.dev.is_cuda and not self.fps_graph_failed:
                if f.graph is None:
                    f.graph = self._capture_or_none(one_sample)
                if f.graph is not None:
                    run = lambda: wp.capture_launch(f.graph)  # noqa: E731
            for _ in range(k):
                run()
            D = to_host(f.res, np.empty((k, n), dtype=np.float64))
            idx = f.chosen.numpy()[:k].astype(np.int64)
            sweeps = f.sweeps.numpy()[:k]
        if (sweeps < 0).any():
            raise RuntimeError(f"geodesic sweep did not converge in {max_sweeps} sweeps")
        self.last_sweeps = int(sweeps[-1])
        self.last_block_visits, self.last_evals = 0.0, None
        return idx, D

    def _capture_or_none(self, body):
        """``body``'s launches captured as a CUDA graph, or None when the capture fails (a
        driver without CUDA 12.4 conditional nodes); this propagator then runs them uncaptured
        (:attr:`fps_graph_failed`), with a warning."""
        try:
            with wp.ScopedCapture(device=self.dev.name) as cap:
                body()
            return cap.graph
        except Exception as exc:  # noqa: BLE001 - any capture failure falls back to the same launches
            import warnings

            self.fps_graph_failed = True
            warnings.warn(f"farthest-point sampling runs uncaptured: graph capture failed ({exc!r})",
                          RuntimeWarning, stacklevel=3)
            return None
