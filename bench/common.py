"""What every benchmark shares: timing, versions, the machine's names, and the test meshes.

Each ``bench/bench_<family>.py`` takes ``--device`` (``cpu`` / ``cuda`` /
``opencl``), checks its results against a reference before timing them,
warms up outside the timed region, reports medians of repeats, prints the
device and CPU model, and writes ``bench/results/bench_<family>_<device>.md``
and ``.json``. Everything here is numpy or the standard library (plus
canonforms), so it runs on the GPU machine, whose Warp has no CPU compiler.

Meshes are said once, here: :func:`icosphere` (from
:mod:`canonforms.canon.meshops`), :func:`bent_tube` (evenly meshed capsule,
its axis bent), :func:`smacof_tube` (the bent tube of the SMACOF benchmark),
:func:`decimate`, :func:`fibonacci_sphere`, :func:`bumps`,
:func:`uv_sphere_mesh` and :func:`bumpy_torus`.
"""

from __future__ import annotations

import math
import os
import platform
import statistics
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from canonforms.canon.meshops import icosphere  # noqa: F401  (one icosphere for every bench)

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"

__all__ = ["HERE", "RESULTS", "PeakRSS", "Timing", "timed", "stats", "have", "cpu_model", "device_name",
           "versions", "release_label", "icosphere", "bent_tube", "smacof_tube", "decimate", "fibonacci_sphere",
           "bumps", "uv_sphere_mesh", "bumpy_torus", "perturbed"]


# ----------------------------------------------------------------------------- timing

class PeakRSS:
    """Peak growth of the resident set during a block, sampled by a thread (native allocations count)."""

    def __init__(self, interval=0.01):
        self.interval = interval
        self.peak = 0
        self.bytes = 0

    @staticmethod
    def rss() -> int:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")

    def __enter__(self):
        self.base = self.rss()
        self.peak = self.base
        self._stop = threading.Event()

        def run():
            while not self._stop.is_set():
                self.peak = max(self.peak, self.rss())
                time.sleep(self.interval)

        self._t = threading.Thread(target=run, daemon=True)
        self._t.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._t.join()
        self.peak = max(self.peak, self.rss())
        self.bytes = self.peak - self.base


@dataclass
class Timing:
    """Wall and process CPU times of repeated runs, the last result and the peak RSS growth.

    The CPU time is the load-robust number on a shared host: for a one-thread
    run (Warp CPU, numpy) it is what the wall time would be on an idle machine.
    """

    times: list = field(default_factory=list)
    cpu_times: list = field(default_factory=list)
    out: object = None
    peak_rss: int = 0

    @property
    def median(self) -> float:
        return statistics.median(self.times)

    @property
    def min(self) -> float:
        return min(self.times)

    @property
    def max(self) -> float:
        return max(self.times)

    def stats(self) -> dict:
        """``{median_s, min_s, max_s, repeat, cpu_median_s}``."""
        return {"median_s": self.median, "min_s": self.min, "max_s": self.max, "repeat": len(self.times),
                "cpu_median_s": statistics.median(self.cpu_times)}


def timed(fn, repeat: int, *, sync=None, warmup: bool = False, memory: bool = False) -> Timing:
    """Run ``fn`` ``repeat`` times (after one untimed run if ``warmup``); ``sync()`` (a device
    synchronisation) is inside the timed region; ``memory`` samples the peak RSS growth."""
    if warmup:
        fn()
        if sync:
            sync()
    t = Timing()
    for _ in range(repeat):
        t.out = None  # free the previous result (an (n, n) matrix) before the next run
        with PeakRSS() if memory else _Null() as m:
            c0 = time.process_time()
            t0 = time.perf_counter()
            t.out = fn()
            if sync:
                sync()
            t.times.append(time.perf_counter() - t0)
            t.cpu_times.append(time.process_time() - c0)
        if memory:
            t.peak_rss = max(t.peak_rss, m.bytes)
    return t


class _Null:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def stats(xs) -> dict:
    """``{median, min, max, n}`` of a list of numbers."""
    xs = [float(x) for x in xs]
    return {"median": statistics.median(xs), "min": min(xs), "max": max(xs), "n": len(xs)}


def have(mod: str) -> bool:
    """Whether ``mod`` imports (an installed but broken peer counts as missing)."""
    try:
        __import__(mod)
        return True
    except Exception:  # noqa: BLE001
        return False


# ----------------------------------------------------------------------------- names and versions

def cpu_model() -> str:
    """The CPU model from /proc/cpuinfo (``platform.processor()`` elsewhere)."""
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def device_name(device) -> str:
    """``"cuda:0 (NVIDIA ...)"``, ``"opencl:0 (pthread-...)"`` or ``"cpu (<CPU model>, Warp CPU)"``."""
    from canonforms.kernels.device import opencl_context, resolve_device, warp

    d = resolve_device(device)
    if d.is_cuda:
        return f"{d.name} ({warp().get_device(d.name).name})"
    if d.is_opencl:
        return f"{d.name} ({opencl_context(d.index)[2].name.strip()})"
    return f"{d.name} ({cpu_model()}, Warp CPU: one thread a launch)"


def release_label() -> str:
    """``canonforms.__version__`` and, in a git checkout, the commit (``+dirty`` with local changes)."""
    import canonforms

    v = getattr(canonforms, "__version__", "unknown")
    try:
        rev = subprocess.run(["git", "-C", str(HERE), "describe", "--always", "--dirty"], capture_output=True,
                             text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        rev = ""
    return f"{v} ({rev})" if rev else v


def versions(*extra: str) -> dict:
    """Python, numpy and the distributions that matter (plus ``extra`` ones), the code version,
    the CPU model and the core count."""
    from importlib import metadata

    v = {"python": platform.python_version(), "numpy": np.__version__, "canonforms": release_label(),
         "cpu": cpu_model(), "cpu_count": os.cpu_count(), "platform": platform.platform()}
    for dist in ("scipy", "warp-lang", "pyopencl", *extra):
        try:
            v[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            v[dist] = None
    return v


# ----------------------------------------------------------------------------- meshes

def bent_tube(n_target: int, *, radius: float = 0.25, length: float = 3.0,
              bend: float = math.pi) -> tuple[np.ndarray, np.ndarray]:
    """Closed capsule (cylinder + hemispherical caps) meshed evenly, axis bent by ``bend`` radians.

    Ring spacing along the profile's arc length equals the circumferential
    spacing, so triangles are close to equilateral-ish right triangles split
    along alternating diagonals; about ``n_target`` vertices.
    """
    arc = length + math.pi * radius  # profile arc length: cylinder + two quarter circles
    # rings * segments ~ n_target with spacing arc / rings ~ 2 pi r / segments
    seg = max(8, int(round(math.sqrt(n_target * 2 * math.pi * radius / arc))))
    rings = max(3, int(round(n_target / seg)))
    s = (np.arange(rings) + 0.5) / rings * arc  # ring positions along the profile (no pole rings)
    z = np.empty(rings)
    r = np.empty(rings)
    q = math.pi * radius / 2
    for i, si in enumerate(s):
        if si < q:  # bottom cap
            ang = si / radius
            z[i], r[i] = -length / 2 - radius * math.cos(ang), radius * math.sin(ang)
        elif si > arc - q:
            ang = (arc - si) / radius
            z[i], r[i] = length / 2 + radius * math.cos(ang), radius * math.sin(ang)
        else:
            z[i], r[i] = -length / 2 + (si - q), radius
    phi = 2 * math.pi * np.arange(seg) / seg
    rows = []
    for i in range(rings):
        off = 0.5 * (i % 2) * 2 * math.pi / seg  # stagger rings: near-equilateral triangles
        rows.append(np.stack([r[i] * np.cos(phi + off), r[i] * np.sin(phi + off),
                              np.full(seg, z[i])], 1))
    P = np.concatenate(rows + [np.array([[0, 0, -length / 2 - radius], [0, 0, length / 2 + radius]])])
    bot, top = rings * seg, rings * seg + 1
    F = []
    for i in range(rings - 1):
        for j in range(seg):
            a, b = i * seg + j, i * seg + (j + 1) % seg
            c, d = (i + 1) * seg + j, (i + 1) * seg + (j + 1) % seg
            if i % 2 == 0:
                F += [[a, b, c], [b, d, c]]
            else:
                F += [[a, b, d], [a, d, c]]
    for j in range(seg):
        F.append([bot, (j + 1) % seg, j])
        F.append([top, (rings - 1) * seg + j, (rings - 1) * seg + (j + 1) % seg])
    F = np.asarray(F, dtype=np.int64)
    # bend: the axis z in [-L/2 - r, L/2 + r] maps onto an arc of angle `bend`
    zmax = length / 2 + radius
    R = zmax * 2 / bend
    theta = P[:, 2] / zmax * bend / 2
    x = P[:, 0]
    V = np.stack([(R + x) * np.cos(theta) - R, P[:, 1], (R + x) * np.sin(theta)], 1)
    return V, F


def decimate(V: np.ndarray, F: np.ndarray, n_target: int) -> tuple[np.ndarray, np.ndarray]:
    """fast-simplification (quadric decimation) down to about ``n_target`` vertices."""
    import fast_simplification

    reduction = 1.0 - n_target / V.shape[0]
    Vd, Fd = fast_simplification.simplify(V.astype(np.float32), F.astype(np.int32),
                                          target_reduction=float(reduction))
    return np.asarray(Vd, dtype=np.float64), np.asarray(Fd, dtype=np.int64)


def smacof_tube(rings, seg, length=20.0, radius=1.0, bend_deg=90.0):
    """Closed bent tube (numpy only, so it runs on the GPU machine)."""
    from canonforms.canon import Mesh

    t = np.linspace(0.0, length, rings)
    z = t - length / 2
    ang = np.deg2rad(bend_deg) * np.clip(z / (length / 4), 0.0, 1.0)
    phi = 2 * np.pi * np.arange(seg) / seg
    cx, cy = radius * np.cos(phi), radius * np.sin(phi)
    V = np.zeros((rings, seg, 3))
    for k in range(rings):
        p = np.stack([cx, cy, np.full(seg, z[k])], axis=1)
        if z[k] > 0:
            c, s = np.cos(ang[k]), np.sin(ang[k])
            p = p @ np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])
        V[k] = p
    V = V.reshape(-1, 3)
    a = (np.arange(rings - 1)[:, None] * seg + np.arange(seg)[None, :]).ravel()
    b = (np.arange(rings - 1)[:, None] * seg + (np.arange(seg)[None, :] + 1) % seg).ravel()
    F = np.concatenate([np.stack([a, b, b + seg], 1), np.stack([a, b + seg, a + seg], 1)])
    nb, nt = len(V), len(V) + 1
    V = np.vstack([V, V[:seg].mean(0) - [0, 0, radius], V[-seg:].mean(0)])
    s = np.arange(seg)
    o = (rings - 1) * seg
    caps = np.concatenate([np.stack([np.full(seg, nb), (s + 1) % seg, s], 1),
                           np.stack([np.full(seg, nt), o + s, o + (s + 1) % seg], 1)])
    return Mesh(V, np.concatenate([F, caps]))


def fibonacci_sphere(n: int):
    """Unit sphere: ``n`` Fibonacci-lattice points, triangulated by their convex hull (outward)."""
    from scipy.spatial import ConvexHull

    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    r = np.sqrt(1 - z * z)
    phi = math.pi * (1 + 5 ** 0.5) * i
    V = np.c_[r * np.cos(phi), r * np.sin(phi), z]
    F = ConvexHull(V).simplices.astype(np.int64)
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    flip = np.einsum("ij,ij->i", N, V[F].mean(axis=1)) < 0
    F[flip] = F[flip][:, [0, 2, 1]]
    return V, F


def bumps(V, seed, k=5, width=0.3):
    rng = np.random.default_rng(seed)
    C = rng.normal(size=(k, 3))
    C /= np.linalg.norm(C, axis=1, keepdims=True)
    a = rng.uniform(0.25, 0.6, k)
    return 1 + (a * np.exp(-((V[:, None] - C[None]) ** 2).sum(-1) / (2 * width**2))).sum(1)


def uv_sphere_mesh(n_faces=30000, seed=0):
    """A bumpy uv sphere with about ``n_faces`` triangles (evenly spaced rings)."""
    from canonforms.canon import Mesh

    n_lat = int(round((n_faces / 4) ** 0.5))
    n_lon = 2 * n_lat
    th = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    ph = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    T, P = np.meshgrid(th, ph, indexing="ij")
    V = np.c_[np.sin(T).ravel() * np.cos(P).ravel(), np.sin(T).ravel() * np.sin(P).ravel(), np.cos(T).ravel()]
    V = np.concatenate([[[0, 0, 1]], V, [[0, 0, -1]]])
    idx = lambda i, j: 1 + i * n_lon + (j % n_lon)  # noqa: E731
    F = []
    for j in range(n_lon):
        F.append((0, idx(0, j), idx(0, j + 1)))
        F.append((len(V) - 1, idx(n_lat - 2, j + 1), idx(n_lat - 2, j)))
    for i in range(n_lat - 2):
        for j in range(n_lon):
            a, b, c, d = idx(i, j), idx(i, j + 1), idx(i + 1, j), idx(i + 1, j + 1)
            F += [(a, c, b), (b, c, d)]
    F = np.asarray(F)
    return Mesh(V * bumps(V, seed)[:, None] * [1.0, 0.8, 0.6], F, name=f"uvsphere{len(F)}")


def bumpy_torus(n_faces: int):
    """Closed torus with a bumpy tube, about ``n_faces`` triangles, in the unit ball."""
    nv = max(3, int(round((n_faces / 3.0) ** 0.5)))
    nu = max(3, int(round(n_faces / (2 * nv))))
    a = np.linspace(0, 2 * np.pi, nu, endpoint=False)
    b = np.linspace(0, 2 * np.pi, nv, endpoint=False)
    A, Bb = np.meshgrid(a, b, indexing="ij")
    rr = 0.3 * (1 + 0.15 * np.sin(5 * A) * np.cos(3 * Bb))
    V = np.stack([(0.65 + rr * np.cos(Bb)) * np.cos(A), (0.65 + rr * np.cos(Bb)) * np.sin(A),
                  rr * np.sin(Bb) + 0.1 * np.cos(2 * A)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    p, q = i * nv + j, ((i + 1) % nu) * nv + j
    s, t = i * nv + (j + 1) % nv, ((i + 1) % nu) * nv + (j + 1) % nv
    F = np.concatenate([np.stack([p, q, t], -1).reshape(-1, 3), np.stack([p, t, s], -1).reshape(-1, 3)])
    V -= V.mean(0)
    V /= np.linalg.norm(V, axis=1).max()
    return V, F


def perturbed(meshes, draw: int, scale: float):
    """``meshes`` with every vertex coordinate multiplied by ``1 + scale * N(0, 1)`` (seed ``draw``)."""
    rng = np.random.default_rng(draw)
    return [m.with_vertices(m.vertices * (1 + scale * rng.standard_normal(m.vertices.shape))) for m in meshes]
