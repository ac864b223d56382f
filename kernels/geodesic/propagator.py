"""The propagator: one mesh's topology on one device, and the schedule each batch runs.

:class:`Propagator` uploads a :class:`~.topology.GeodesicTopology` once and
runs batches of source rows with one of the schedules (``march`` in
:mod:`.march`, ``sweep``/``lanes`` in :mod:`.sweep`, device farthest-point
sampling in :mod:`.fps`); how they run (which schedule ``auto`` picks on
CUDA, inner iterations, graphs, fast math) is a
:class:`~.tuning.GeodesicTuning`. Results are in kernel (Morton) vertex
order; :mod:`.output` turns them into the caller's order.
"""

from __future__ import annotations

import os
import threading

import numpy as np

from ..device import Device, opencl_context, resolve_device, warp
from .fps import FarthestRunner
from .march import MarchRunner
from .sweep import SweepRunner
from .topology import GeodesicTopology
from .tuning import SCHEDULES, GeodesicTuning
from .update import TICKS_PER_SWEEP

__all__ = ["Propagator"]

wp = warp()

#: the topology arrays every backend reads
_TOPO_FIELDS = ("ptr", "cv", "cab", "geo", "lb", "rel_ptr", "rel_k", "bptr", "badj", "relv_ptr", "relv")
_WARP_DTYPES = {"cab": wp.vec2i, "geo": wp.vec4, "lb": wp.float32}


class _WarpTopo:
    """The topology arrays uploaded once to one Warp device."""

    def __init__(self, topo: GeodesicTopology, device: str):
        for f in _TOPO_FIELDS:
            a = getattr(topo, f)
            if a.shape[0] == 0:  # a mesh with only degenerate faces: keep the arrays non-empty
                a = np.zeros((1,) + a.shape[1:], a.dtype)
            setattr(self, f, wp.array(a, dtype=_WARP_DTYPES.get(f, wp.int32), device=device))
        self.inv = wp.array(topo.inv.astype(np.int32), dtype=wp.int32, device=device)


class _CLTopo:
    """The topology arrays uploaded once to one OpenCL device."""

    def __init__(self, topo: GeodesicTopology, index: int):
        import pyopencl as cl

        self.ctx, self.queue, _ = opencl_context(index)
        mf = cl.mem_flags
        for f in _TOPO_FIELDS:
            a = np.ascontiguousarray(getattr(topo, f))
            buf = cl.Buffer(self.ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a) if a.size else \
                cl.Buffer(self.ctx, mf.READ_ONLY, 16)
            setattr(self, f, buf)


def _source_csr(groups) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(groups, np.ndarray):
        # one source vertex per row: the all-pairs path, no per-row Python work
        idx = np.ascontiguousarray(groups.reshape(-1), dtype=np.int32)
        return np.arange(idx.size + 1, dtype=np.int32), idx
    sizes = np.fromiter((len(g) for g in groups), dtype=np.int64, count=len(groups))
    ptr = np.zeros(len(groups) + 1, dtype=np.int32)
    ptr[1:] = np.cumsum(sizes)
    idx = np.concatenate([np.asarray(g, dtype=np.int32) for g in groups]) if len(groups) else \
        np.zeros(0, dtype=np.int32)
    return ptr, np.ascontiguousarray(idx, dtype=np.int32)


class Propagator(MarchRunner, SweepRunner, FarthestRunner):
    """Run the propagation kernels for one mesh on one device; topology uploaded once.

    Parameters
    ----------
    topo : GeodesicTopology
    device : str or Device
    schedule : {"auto", "march", "sweep", "lanes"}
        ``auto``: ``tuning.cuda_schedule`` on CUDA (``lanes``; batches of fewer
        than ``tuning.lanes_min_rows`` rows run ``sweep``), ``march`` on the
        Warp CPU and on OpenCL. The OpenCL twin implements ``march`` only.
    rtol : float
        A value is replaced only when it drops by more than ``rtol`` relative.
    tuning : GeodesicTuning, optional
        How the schedules run (default :class:`GeodesicTuning()`).

    Raises
    ------
    ValueError
        Unknown schedule, a schedule the backend lacks, or invalid tuning settings.
    """

    def __init__(self, topo: GeodesicTopology, device=None, *, schedule: str = "auto",
                 rtol: float = 1e-6, tuning: GeodesicTuning | None = None):
        self.topo = topo
        self.dev: Device = resolve_device(device)
        self.tuning = GeodesicTuning() if tuning is None else tuning
        if not isinstance(self.tuning, GeodesicTuning):
            raise ValueError(f"tuning must be a GeodesicTuning, got {type(tuning).__name__}")
        if schedule != "auto" and schedule not in SCHEDULES:
            raise ValueError(f"schedule must be 'auto' or one of {SCHEDULES}, got {schedule!r}")
        #: auto on CUDA with ``lanes``: batches of fewer than ``lanes_min_rows`` rows run ``sweep``
        self.auto_small = False
        if schedule == "auto":
            if self.dev.is_cuda:
                schedule = self.tuning.cuda_schedule
                self.auto_small = schedule == "lanes"
            else:
                schedule = "march"
        if self.dev.is_opencl and schedule != "march":
            raise ValueError("the OpenCL twin implements schedule='march' only")
        self.schedule = schedule
        self._last_schedule = schedule
        self.rtol = float(rtol)
        self.check_every = int(self.tuning.check_every)
        self.threads = int(self.tuning.threads) if self.tuning.threads is not None else \
            max(1, os.cpu_count() or 1)
        self._edge = float(topo.mean_edge)
        self.inner, self.delta_edges, self.delta = self._settings(schedule)
        if self.auto_small:
            self._settings("sweep")
        self._wtopo = _WarpTopo(topo, self.dev.name) if self.dev.is_warp else None
        self._cltopo = _CLTopo(topo, self.dev.index) if self.dev.is_opencl else None
        self._cl_march = None
        self._perm = None
        self._ws = None  # the kept sweep workspace (see _workspace)
        self._ws_lock = threading.Lock()
        self.last_sweeps = 0
        self.last_block_visits = 0.0
        self.last_evals = None
        self._npop = None

    def _settings(self, schedule: str, rows: int | None = None) -> tuple[int, float, float]:
        """``(inner, delta_edges, delta)`` of a schedule from the tuning (for ``sweep``
        batches of at most ``tuning.few_rows`` rows on CUDA, the few-rows settings)."""
        few = schedule == "sweep" and rows is not None and rows <= self.tuning.few_rows and self.dev.is_cuda
        inner, delta_edges = self.tuning.settings(schedule, few_rows=few)
        if not isinstance(inner, (int, np.integer)) or inner < 1:
            raise ValueError(f"inner must be an int >= 1, got {inner!r}")
        if schedule == "lanes" and inner >= TICKS_PER_SWEEP:
            raise ValueError(f"inner must be < {TICKS_PER_SWEEP} for schedule='lanes', got {inner!r}")
        if not delta_edges > 0:
            raise ValueError(f"delta_edges must be > 0, got {delta_edges!r}")
        # the sweep threshold grows by delta per sweep (Meyer & Sanders' Delta-stepping buckets)
        return int(inner), float(delta_edges), float(delta_edges) * self._edge

    def schedule_for(self, rows: int) -> str:
        """The schedule a batch of ``rows`` source rows runs."""
        if self.auto_small and rows < self.tuning.lanes_min_rows:
            return "sweep"
        return self.schedule

    @property
    def transposed(self) -> bool:
        """True when the last :meth:`run` returned ``(n, rows)`` (the ``lanes`` layout)."""
        return self._last_schedule == "lanes"

    @property
    def deterministic(self) -> bool:
        """Whether a row's values are bit-identical whatever the run and the batch it is in.

        ``march`` only: rows are independent, heap-ordered marches. ``sweep``
        and ``lanes`` reach the same fixed point, but on a GPU the blocks of one
        sweep race on their halos, and ``lanes`` visits a block for all 32 rows
        of a group when one of them needs it, so values may differ by
        ``rtol``-sized steps between runs and batch compositions.
        """
        return self.schedule == "march"

    def last_pops(self) -> np.ndarray | None:
        """Heap pops per row of the last ``march`` batch (``n`` = no re-insertion)."""
        if self._npop is None:
            return None
        return self._npop.numpy() if hasattr(self._npop, "numpy") else self._npop

    @property
    def bytes_per_cell(self) -> int:
        """Bytes of device scratch per (row, vertex) cell: what batch sizing divides by."""
        if self.schedule == "march":
            return 12  # D float32 + heap int32 + pos int32
        return 8 + 1  # D and the dirty stamps, plus block stamps and work-list items

    def run(self, groups, *, tri: bool = True):
        """Distances for one batch of source groups, in kernel (permuted) vertex order.

        Parameters
        ----------
        groups : sequence of sequences of int, or (k,) int array
            Kernel-order vertex ids; row ``r`` gets the distance to the nearest of
            ``groups[r]``; a 1-D array means one source per row.
        tri : bool
            False: edge updates only (edge-graph metric).

        Returns
        -------
        D : float32 ``warp.array`` on the device (Warp), or numpy array (OpenCL), with
            ``BIG`` where a vertex is not reached: ``(len(groups), n)``, or
            ``(n, k32)`` with ``k32`` = ``len(groups)`` rounded up to a multiple of
            ``LANE_ROWS`` when :attr:`transposed` (column ``r`` is row ``r``).
        """
        sp, si = _source_csr(groups)
        if self.dev.is_opencl:
            return self._run_cl(sp, si, tri)
        sched = self.schedule_for(sp.shape[0] - 1)
        self._last_schedule = sched
        if sched == "march":
            return self._run_march(sp, si, tri)
        inner, _, delta = self._settings(sched, sp.shape[0] - 1)
        # the kept workspace (and its graph) serves one run at a time: runs of one Propagator
        # from several threads take turns
        with self._ws_lock:
            if sched == "lanes":
                return self._run_lanes(sp, si, tri, inner, delta)
            return self._run_sweep(sp, si, tri, inner, delta)

    def perm_device(self):
        """``topo.perm`` as an int32 array on this (Warp) device, uploaded once."""
        if self._perm is None:
            self._perm = wp.array(self.topo.perm.astype(np.int32), dtype=wp.int32, device=self.dev.name)
        return self._perm

    def inv_device(self):
        """``topo.inv`` as an int32 array on this (Warp) device."""
        return self._wtopo.inv
