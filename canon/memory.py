"""Memory plans for all-pairs jobs: the peak bytes a job needs, checked before it allocates.

An all-pairs geodesic matrix grows as ``n^2``: 3.2 GB in float64 at
n = 20,000, 28.8 GB at 60,000.  Every all-pairs job (the geodesic matrix
alone, or followed by classical scaling or SMACOF) first builds a
:class:`MemoryPlan` -- the estimated peak host and device bytes -- and
compares it with what is free.  If it does not fit, :class:`MemoryPlanError`
is raised *before* any large allocation, naming the need, the free memory,
the largest ``n`` that would fit and the options (``simplify_to=``, an
accelerated method, another device, a disk-backed matrix).  A job that could
only run by swapping (or be killed by the kernel's out-of-memory killer) is
refused instead.

Estimates (``s`` = bytes of the matrix dtype, 8 for float64, 4 for float32;
``b`` = source rows per propagation batch):

* propagation on the Warp CPU: host ``2 n^2 s`` (the kernel's matrix and the
  result) ``+ 12 b n`` (march scratch);
* propagation on a GPU: device ``n^2 s + 12 b n``; host ``n^2 s`` for the
  copy (none with ``out="warp"``);
* propagation into a memory-mapped ``out=`` file: ``12 b n`` (rows stream
  to the file);
* heat method: host ``2 n^2 s`` (the matrix and its symmetrised copy)
  ``+ 1600 n`` (factor and solves);
* classical scaling: the matrix ``+ n^2 s`` for ``D^2`` (host), or
  ``+ 4 n^2`` for a float32 ``D^2`` on a GPU;
* metric SMACOF: the matrix ``+ 4 n^2`` (float32 ``D`` for the Guttman
  pass), on the device where it runs; non-metric ``+ 20 n^2`` more (the
  sorted pair list and, one pair a group at worst, the per-group
  disparities and PAVA blocks: 40 bytes a pair; the host sort's 24 bytes a
  pair come and go before).

* device row tiles (``GeodesicSolver.all_pairs(dtype=float32, out="device")``,
  :func:`plan_device_tiles`): device ``4 n^2 + c b n`` (the tiles and one
  propagation batch, ``c`` the schedule's bytes per cell, ``b`` chosen from
  what the tiles leave free); classical scaling and metric SMACOF read the
  tiles in place (O(n) more), non-metric SMACOF adds its sorted pairs
  (``40`` bytes a pair on the device, ``24`` on the host while sorted).

The plan of each memory is the larger of its two phases (the propagation's
scratch is gone when the consumer starts).
On the Warp CPU the "device" is host memory, so its bytes are added to the
host column.  The estimates are upper bounds of the measured peak resident
memory (``tests/test_memory.py`` checks the bound on small meshes) and ignore
the O(n) terms below 64 MiB.  A margin of the free memory (``reserve``, 10%
by default) is kept for everything else.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "MemoryPlan",
    "MemoryPlanError",
    "available_host_bytes",
    "available_device_bytes",
    "plan_all_pairs",
    "plan_device_tiles",
]

#: the consumers of an all-pairs matrix that :func:`plan_all_pairs` knows
CONSUMERS = ("none", "classical", "smacof", "smacof_nonmetric")

_GIB = 2.0 ** 30
_O_N_FLOOR = 64 * 2 ** 20  # bytes of O(n) terms below which they are ignored


class MemoryPlanError(MemoryError):
    """An all-pairs job would not fit the free memory (raised before it allocates)."""

    def __init__(self, plan: "MemoryPlan"):
        self.plan = plan
        super().__init__(plan.explain())


def available_host_bytes() -> int:
    """Bytes of host memory available without swapping (``MemAvailable`` on Linux)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # not POSIX: assume the job fits
        return 1 << 62


def available_device_bytes(device) -> int | None:
    """Free bytes on a resolved GPU device; None for host devices (Warp CPU, OpenCL on the CPU)."""
    if device.is_warp:
        if device.name == "cpu":
            return None
        from ..kernels.device import warp

        try:
            return int(warp().get_device(device.name).free_memory)
        except Exception:  # an older Warp without free_memory: say nothing rather than guess
            return None
    if device.is_cpu:
        return None
    from ..kernels.device import opencl_context

    _, _, cl_dev = opencl_context(device.index)
    return int(cl_dev.global_mem_size)


@dataclass(frozen=True)
class MemoryPlan:
    """Estimated peak bytes of one all-pairs job and the memory free for it.

    Attributes
    ----------
    job : str
        What runs, in words ("all-pairs geodesics (fmm) + classical scaling").
    n : int
        Vertices (the matrix is ``n x n``).
    device : str
        The resolved device name.
    host_bytes, device_bytes : int
        Estimated peaks (``device_bytes`` 0 on host devices).
    host_free : int
    device_free : int or None
    parts : dict
        The terms of the estimate, for reports.
    reserve : float
        Fraction of the free memory left for everything else.
    host_per_n2, device_per_n2 : float
        Bytes per ``n^2`` of the quadratic terms (for :meth:`largest_n`).
    """

    job: str
    n: int
    device: str
    host_bytes: int
    device_bytes: int
    host_free: int
    device_free: int | None
    parts: dict = field(default_factory=dict)
    reserve: float = 0.1
    host_per_n2: float = field(default=0.0, repr=False)
    device_per_n2: float = field(default=0.0, repr=False)
    tile_rows: int | None = None
    batch_rows: int | None = None

    @property
    def fits(self) -> bool:
        if self.batch_rows is not None and self.batch_rows < 1:
            return False
        if self.host_bytes > (1.0 - self.reserve) * self.host_free:
            return False
        if self.device_free is not None and self.device_bytes > (1.0 - self.reserve) * self.device_free:
            return False
        return True

    def largest_n(self) -> int:
        """The largest ``n`` whose quadratic terms fit (the O(n) terms kept as they are)."""
        limits = []
        n2 = float(self.n) ** 2
        # the scratch is a fixed budget, not O(n^2): keep it as it is
        if self.host_per_n2 > 0:
            fixed = max(0.0, self.host_bytes - self.host_per_n2 * n2)
            limits.append(max(0.0, (1.0 - self.reserve) * self.host_free - fixed) / self.host_per_n2)
        if self.device_free is not None and self.device_per_n2 > 0:
            fixed = max(0.0, self.device_bytes - self.device_per_n2 * n2)
            limits.append(max(0.0, (1.0 - self.reserve) * self.device_free - fixed) / self.device_per_n2)
        return int(np.sqrt(min(limits))) if limits else self.n

    def explain(self) -> str:
        if self.tile_rows is not None and self.batch_rows is not None and self.batch_rows < 1:
            free = self.device_free if self.device_free is not None else self.host_free
            return (f"{self.job} at n = {self.n:,}: the {4 * self.n ** 2 / _GIB:.1f} GiB float32 matrix leaves "
                    f"no room for a propagation batch of one row ({free / _GIB:.1f} GiB free on {self.device}, "
                    f"{int((1 - self.reserve) * 100)}% usable). " + self._options())
        need = [f"{self.host_bytes / _GIB:.1f} GiB of host memory ({self.host_free / _GIB:.1f} GiB free)"]
        if self.device_free is not None:
            need.append(f"{self.device_bytes / _GIB:.1f} GiB on {self.device} "
                        f"({self.device_free / _GIB:.1f} GiB free)")
        terms = ", ".join(f"{k} {v / _GIB:.2f} GiB" for k, v in self.parts.items())
        return (
            f"{self.job} at n = {self.n:,} needs about {' and '.join(need)} [{terms}]; "
            f"{int((1 - self.reserve) * 100)}% of the free memory may be used. " + self._options())

    def _options(self) -> str:
        return (
            f"Options: simplify the mesh (simplify_to={self.largest_n():,} or fewer vertices fits), "
            "use a method that needs no all-pairs matrix (accelerated_mds_10, accelerated_mds_20, "
            "fast_mds, gps), run on a device with more memory (device='cuda'), or, for the geodesic "
            "matrix alone on the CPU, write it to disk: "
            "geodesic_distances(V, F, out=numpy.lib.format.open_memmap(path, 'w+', dtype, (n, n)))."
        )

    def check(self) -> "MemoryPlan":
        """Return the plan if it fits, else raise :class:`MemoryPlanError`."""
        if not self.fits:
            raise MemoryPlanError(self)
        return self


def _itemsize(dtype) -> int:
    s = np.dtype(dtype).itemsize
    if s not in (4, 8):
        raise ValueError(f"dtype must be float32 or float64, got {np.dtype(dtype)}")
    return s


def plan_all_pairs(n: int, *, device, method: str = "fmm", dtype=np.float64, consumer: str = "none",
                   batch_rows: int | None = None, to_disk: bool = False, keep_on_device: bool = False,
                   host_free: int | None = None, device_free: int | None = None,
                   reserve: float = 0.1) -> MemoryPlan:
    """The memory plan of an ``n x n`` geodesic matrix and what consumes it.

    Parameters
    ----------
    n : int
        Vertices.
    device : str, Device or None
        Where the propagation (and the consumer) runs; resolved with
        :func:`canonforms.kernels.resolve_device`.
    method : {"fmm", "graph", "heat"}
    dtype : {float64, float32}
        Of the geodesic matrix.
    consumer : {"none", "classical", "smacof", "smacof_nonmetric"}
        What uses the matrix afterwards (the MDS rows).
    batch_rows : int, optional
        Source rows per propagation batch (default: the solver's budget,
        256 MiB of scratch on host devices, 2 GiB on GPUs).
    to_disk : bool
        The matrix is written to a memory-mapped file (``out=`` an
        ``numpy.memmap``): only the batch scratch stays in memory.
    keep_on_device : bool
        The matrix stays on the GPU (``out="warp"``): no host copy.
    host_free, device_free : int, optional
        Free bytes to plan against (default: measured now).  Given
        explicitly by tests and by callers planning for another machine.
    reserve : float
        Fraction of the free memory kept for everything else.

    Returns
    -------
    MemoryPlan
        Call ``.check()`` to raise :class:`MemoryPlanError` if it does not fit.
    """
    from ..kernels.device import resolve_device

    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if consumer not in CONSUMERS:
        raise ValueError(f"consumer must be one of {CONSUMERS}, got {consumer!r}")
    if method not in ("fmm", "graph", "heat"):
        raise ValueError(f"method must be 'fmm', 'graph' or 'heat', got {method!r}")
    if not 0.0 <= reserve < 1.0:
        raise ValueError(f"reserve must be in [0, 1), got {reserve!r}")
    dev = resolve_device(device)
    s = _itemsize(dtype)
    n = int(n)
    n2 = float(n) * n
    host_dev = dev.is_cpu  # Warp CPU or an OpenCL CPU device: "device" memory is host memory
    gpu = not host_dev
    if batch_rows is None:
        budget = 2 * _GIB if gpu else 256 * 2 ** 20
        batch_rows = max(1, min(n, int(budget // (12 * n))))
    scratch = 12.0 * batch_rows * n

    # Two phases, whose peaks do not add up: the propagation (scratch and, on the Warp CPU, the
    # kernel's own matrix next to the result) and the consumer (the resident matrix and the
    # consumer's working copies).  Each memory's plan is the larger of its two phases.
    prop_h: dict[str, float] = {}
    prop_d: dict[str, float] = {}
    resident_h = resident_d = 0.0  # per n^2: the matrix as the consumer finds it
    if method == "heat":
        prop_h["factor and solves"] = 200.0 * n * 8
        if to_disk:
            prop_h["rows in flight"] = scratch
        else:
            prop_h["matrix + symmetrised copy"] = 2 * n2 * s
            resident_h = s
    elif gpu:
        prop_d["device matrix"] = n2 * s
        prop_d["propagation scratch"] = scratch
        resident_d = s
        if not keep_on_device and not to_disk:
            prop_h["host copy"] = n2 * s
            resident_h = s
    elif dev.is_warp and not to_disk:
        prop_h["kernel matrix + result"] = 2 * n2 * s
        prop_h["propagation scratch"] = scratch
        resident_h = s
    else:
        prop_h["propagation scratch"] = scratch
        if not to_disk:
            prop_h["matrix"] = n2 * s
            resident_h = s
    extra = {"none": {}, "classical": {"squared matrix (D^2)": 4.0 if gpu else float(s)},
             "smacof": {"float32 D": 4.0},
             "smacof_nonmetric": {"float32 D": 4.0, "sorted pairs and group buffers": 20.0}}[consumer]
    cons_h: dict[str, float] = {}
    cons_d: dict[str, float] = {}
    if consumer != "none":
        if resident_h:
            cons_h["matrix"] = resident_h * n2
        if resident_d:
            cons_d["matrix"] = resident_d * n2
        for k, per in extra.items():
            (cons_d if gpu else cons_h)[k] = per * n2

    def peak(a, b):
        return (a, sum(a.values())) if sum(a.values()) >= sum(b.values()) else (b, sum(b.values()))

    host, host_bytes = peak(prop_h, cons_h)
    devb, dev_bytes = peak(prop_d, cons_d)
    host_q = max(sum(v for k, v in prop_h.items() if "scratch" not in k and "factor" not in k
                     and "flight" not in k), sum(cons_h.values())) / n2
    dev_q = max(sum(v for k, v in prop_d.items() if "scratch" not in k), sum(cons_d.values())) / n2
    for d in (host, devb):
        for k in [k for k, v in d.items() if v < _O_N_FLOOR and "scratch" not in k]:
            del d[k]
    parts = {**{f"host {k}": v for k, v in host.items()}, **{f"device {k}": v for k, v in devb.items()}}
    job = f"all-pairs geodesics ({method})"
    if consumer != "none":
        job += {"classical": " + classical scaling", "smacof": " + SMACOF",
                "smacof_nonmetric": " + non-metric SMACOF"}[consumer]
    return MemoryPlan(
        job=job,
        n=n,
        device=dev.name,
        host_bytes=int(host_bytes),
        device_bytes=int(dev_bytes),
        host_free=int(available_host_bytes() if host_free is None else host_free),
        device_free=(available_device_bytes(dev) if device_free is None else int(device_free)) if gpu else None,
        parts=parts,
        reserve=float(reserve),
        host_per_n2=host_q,
        device_per_n2=dev_q,
    )


def plan_device_tiles(n: int, *, device, method: str = "fmm", consumer: str = "none", bytes_per_cell: int = 12,
                      tile_rows: int | None = None, batch_rows: int | None = None,
                      host_free: int | None = None, device_free: int | None = None, reserve: float = 0.1,
                      scratch_budget: int = 2 * 2 ** 30) -> MemoryPlan:
    """The memory plan of an all-pairs matrix kept on a Warp device as float32 row tiles.

    The matrix (``4 n^2`` bytes, :class:`canonforms.kernels.tiles.DeviceDistances`)
    is allocated first; the propagation then runs batches of source rows
    whose scratch (``bytes_per_cell`` per (row, vertex) cell) must fit what
    is left.  The consumers read the tiles in place -- classical scaling
    squares entries on the fly, the Guttman pass streams them -- so their
    phase adds only O(n) vectors to the matrix: the plan is ``4 n^2 +
    bytes_per_cell * batch_rows * n`` bytes on the device (on the Warp CPU,
    where the device is host memory, in the host column), O(n) on the host.

    Parameters
    ----------
    n : int
    device : str or Device
        A Warp device (``"cpu"`` or ``"cuda[:i]"``).
    method : {"fmm", "graph"}
    consumer : {"none", "classical", "smacof", "smacof_nonmetric"}
        Non-metric SMACOF adds its sorted pair list (at most ``40`` bytes a
        pair on the device, ``24`` on the host while it is sorted).
    bytes_per_cell : int
        Propagation scratch per (row, vertex) cell
        (:attr:`canonforms.kernels.geodesic.Propagator.bytes_per_cell`).
    tile_rows : int, optional
        Rows a tile (default :func:`canonforms.kernels.tiles.tile_layout`'s).
    batch_rows : int, optional
        Source rows a propagation batch; default the most that fit
        ``scratch_budget`` and the memory left after the matrix, at most a tile.
    host_free, device_free : int, optional
        Free bytes to plan against (default: measured now).
    reserve : float
    scratch_budget : int
        Most bytes of propagation scratch a batch takes by default.

    Returns
    -------
    MemoryPlan
        With ``tile_rows`` and ``batch_rows`` set (``batch_rows`` 0 when not
        even one row fits); ``.check()`` raises :class:`MemoryPlanError`.
    """
    from ..kernels.device import resolve_device
    from ..kernels.tiles import tile_layout

    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if consumer not in CONSUMERS:
        raise ValueError(f"consumer must be one of {CONSUMERS}, got {consumer!r}")
    if method not in ("fmm", "graph"):
        raise ValueError(f"device tiles come from method 'fmm' or 'graph', got {method!r}")
    if not 0.0 <= reserve < 1.0:
        raise ValueError(f"reserve must be in [0, 1), got {reserve!r}")
    dev = resolve_device(device)
    if not dev.is_warp:
        raise ValueError(f"device tiles need a Warp device ('cpu' or 'cuda'), got {dev.name!r}")
    n = int(n)
    starts = tile_layout(n, tile_rows)
    trows = int(np.diff(starts).max())
    hfree = int(available_host_bytes() if host_free is None else host_free)
    gpu = not dev.is_cpu
    dfree = (available_device_bytes(dev) if device_free is None else int(device_free)) if gpu else None
    free = dfree if gpu and dfree is not None else hfree
    matrix = 4.0 * n * n
    per_row = float(bytes_per_cell) * n
    if batch_rows is None:
        room = (1.0 - reserve) * free - matrix
        batch = int(min(trows, scratch_budget // per_row, max(0.0, room) // per_row))
    else:
        batch = max(1, min(int(batch_rows), trows))
    scratch = per_row * max(batch, 1)
    where = "device" if gpu else "host"
    parts = {f"{where} float32 matrix tiles": matrix}
    dev_b = matrix  # the device column (host memory on the Warp CPU)
    host_b = 0.0
    # the consumer phase: the tiles and, for non-metric SMACOF, the sorted pair list
    # (m = n (n - 1) / 2 pairs: 4 m bytes of packed pairs and, one pair a group at worst, 36 m of
    # per-group disparities and PAVA blocks on the device; 24 m on the host while they are sorted)
    m = n * (n - 1) / 2.0
    cons_d = 40.0 * m if consumer == "smacof_nonmetric" else 0.0
    cons_h = 24.0 * m if consumer == "smacof_nonmetric" else 0.0
    if cons_d > scratch:
        parts[f"{where} sorted pairs and group buffers"] = cons_d
    else:
        parts[f"{where} propagation scratch"] = scratch
    dev_b += max(scratch, cons_d)
    if cons_h:
        parts["host pair sort"] = cons_h
        host_b += cons_h
    job = f"all-pairs geodesics ({method}, device tiles)"
    if consumer != "none":
        job += {"classical": " + classical scaling", "smacof": " + SMACOF",
                "smacof_nonmetric": " + non-metric SMACOF"}[consumer]
    per_n2 = 4.0 + (20.0 if consumer == "smacof_nonmetric" else 0.0)
    return MemoryPlan(
        job=job, n=n, device=dev.name,
        host_bytes=int(host_b) if gpu else int(host_b + dev_b),
        device_bytes=int(dev_b) if gpu else 0,
        host_free=hfree, device_free=dfree,
        parts=parts,
        reserve=float(reserve),
        host_per_n2=(12.0 if consumer == "smacof_nonmetric" else 0.0) if gpu else per_n2 + (
            12.0 if consumer == "smacof_nonmetric" else 0.0),
        device_per_n2=per_n2 if gpu else 0.0,
        tile_rows=trows, batch_rows=batch,
    )
