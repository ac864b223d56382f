"""Tuning of the geodesic propagation: one frozen dataclass, passed as ``tuning=``.

Nothing in it changes a result beyond the ``rtol``-sized differences that any
two schedules (or two GPU runs of one schedule) already show: it picks which
schedule a batch runs on CUDA, how often the host looks at the work list, and
which builds and launch forms are used. The defaults are the choices measured
fastest (``docs/performance.md`` lists the figures and the command that
reproduces each). Being frozen and hashable, a tuning object is part of every
cache key that depends on it.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["GeodesicTuning", "SCHEDULES"]

#: the schedules a caller may name (``"auto"`` picks one of them per device and batch)
SCHEDULES = ("march", "sweep", "lanes")


@dataclass(frozen=True)
class GeodesicTuning:
    """How :class:`~canonforms.kernels.geodesic.Propagator` runs its schedules.

    Attributes
    ----------
    cuda_schedule : {"lanes", "sweep", "march"}
        What ``schedule="auto"`` runs on CUDA (``march`` elsewhere).
    lanes_min_rows : int
        With ``cuda_schedule="lanes"``, batches of fewer rows run ``sweep``:
        ``lanes`` puts 32 rows on one warp, so a handful of rows leaves most of
        the GPU idle.
    march_inner, march_delta_edges : int, float
        Settings handed to ``march`` (which has no inner iterations or
        threshold; kept so that every schedule has a pair).
    sweep_inner, sweep_delta_edges : int, float
        ``sweep``: in-place iterations per visited block, and the
        Delta-stepping threshold's growth per sweep in mean edge lengths.
    lanes_inner, lanes_delta_edges : int, float
        ``lanes``: the cap on Gauss-Seidel passes per visited block (a lane
        stops at its first pass without a change) and the threshold's growth.
    few_rows : int
        On CUDA, ``sweep`` batches of at most this many rows (farthest-point
        sampling, single-source queries) use ``few_rows_inner`` /
        ``few_rows_delta_edges``: a mostly idle GPU gains from fewer, longer sweeps.
    few_rows_inner, few_rows_delta_edges : int, float
    inner, delta_edges : int or float, optional
        When set, override the per-schedule value for every schedule.
    check_every : int
        Sweeps between two host reads of the work-list length.
    fast_math : bool
        Compile the ``sweep``/``lanes`` update kernels with fast math on CUDA
        (the Warp CPU and OpenCL always run the precise build).
    graph_sweeps : bool
        On CUDA, replay the ``check_every`` sweeps between two host checks as
        one captured CUDA graph.
    device_fps : bool
        Farthest-point sampling on the device (:meth:`Propagator.farthest`)
        where one-row batches run ``sweep``.
    device_fps_graph : bool
        On CUDA, one captured graph a sample, its convergence loop a device-side
        conditional while node (CUDA 12.4); a failed capture falls back to the
        same launches uncaptured, with a warning.
    workspace_cells : int
        Batches of at most this many (row, vertex) cells keep their device
        scratch and captured graph for the next run of the same shape.
    tile_rows : int, optional
        Rows a tile of the device-resident all-pairs matrix
        (``GeodesicSolver.all_pairs(out="device")``); default the fewest tiles
        of fewer than ``2^31`` entries (one tile up to n = 46,340).  Changes
        no value, only how the matrix is split (tests force small tiles).
    threads : int, optional
        Warp CPU ``march``: Python threads launching disjoint row ranges
        (default ``os.cpu_count()``; Warp releases the GIL during a CPU launch).
    """

    cuda_schedule: str = "lanes"
    lanes_min_rows: int = 1024
    march_inner: int = 1
    march_delta_edges: float = 1.0
    sweep_inner: int = 2
    sweep_delta_edges: float = 2.0
    lanes_inner: int = 2
    lanes_delta_edges: float = 2.0
    few_rows: int = 32
    few_rows_inner: int = 4
    few_rows_delta_edges: float = 4.0
    inner: int | None = None
    delta_edges: float | None = None
    check_every: int = 8
    fast_math: bool = True
    graph_sweeps: bool = True
    device_fps: bool = True
    device_fps_graph: bool = True
    workspace_cells: int = 1 << 22
    threads: int | None = None
    tile_rows: int | None = None

    def __post_init__(self):
        if self.cuda_schedule not in SCHEDULES:
            raise ValueError(f"cuda_schedule must be one of {SCHEDULES}, got {self.cuda_schedule!r}")
        for name in ("lanes_min_rows", "few_rows", "workspace_cells"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if int(self.check_every) < 1:
            raise ValueError(f"check_every must be >= 1, got {self.check_every!r}")
        if self.tile_rows is not None and int(self.tile_rows) < 1:
            raise ValueError(f"tile_rows must be >= 1, got {self.tile_rows!r}")
        if self.threads is not None and int(self.threads) < 1:
            raise ValueError(f"threads must be >= 1, got {self.threads!r}")

    def settings(self, schedule: str, *, few_rows: bool = False) -> tuple[int, float]:
        """``(inner, delta_edges)`` of ``schedule`` (for ``sweep`` batches of few rows on
        CUDA, ``few_rows=True``), the overrides applied."""
        if schedule == "sweep" and few_rows:
            inner, delta = self.few_rows_inner, self.few_rows_delta_edges
        else:
            inner = getattr(self, f"{schedule}_inner")
            delta = getattr(self, f"{schedule}_delta_edges")
        if self.inner is not None:
            inner = self.inner
        if self.delta_edges is not None:
            delta = self.delta_edges
        return inner, delta
