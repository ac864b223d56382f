"""Device and backend resolution: the one place that turns ``device=`` into a backend.

Every public function of canonforms takes ``device=None | "cpu" | "cuda" |
"cuda:i" | "opencl" | "opencl:i"``.

* ``"cpu"`` and ``"cuda[:i]"`` run NVIDIA Warp kernels on that Warp device.
* ``"opencl[:i]"`` runs the OpenCL twin of the kernel through pyopencl on the
  i-th usable OpenCL device, counting over all platforms in the order pyopencl
  lists them (PoCL's CPU device on a machine without a GPU).  A device is
  usable when it builds a one-line kernel; one that cannot (PoCL 3.0's LLVM 14
  does not know processors newer than it, AMD Zen 5 among them, and fails every
  build with "unknown target CPU 'generic'") is left out of the count, and
  asking for it raises :class:`BackendUnavailableError` with its build error.
* ``None`` follows the data (a ``warp.array`` runs where it lives; an object
  with ``__cuda_array_interface__`` runs on ``cuda``), otherwise the default
  device: ``"cpu"`` unless changed with :func:`set_default_device`, the
  :func:`use_device` context manager, or the ``CANONFORMS_DEVICE`` environment
  variable.

Only this package imports ``warp`` and ``pyopencl``; both are imported lazily
so that ``import canonforms.canon`` stays cheap.
"""

from __future__ import annotations

import contextlib
import functools
import os
import re
import threading
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "Device",
    "BackendUnavailableError",
    "resolve_device",
    "available_backends",
    "set_default_device",
    "get_default_device",
    "use_device",
    "warp",
    "opencl_context",
    "opencl_program",
    "opencl_unusable",
]


class BackendUnavailableError(RuntimeError):
    """A backend (CUDA, an OpenCL device) was asked for and is not present."""


@dataclass(frozen=True)
class Device:
    """A resolved device.

    Attributes
    ----------
    backend : {"warp", "opencl"}
    name : str
        ``"cpu"``, ``"cuda:0"``, ``"opencl:0"``: the canonical spelling.
    index : int
        Device ordinal within the backend (0 for the Warp CPU).
    """

    backend: str
    name: str
    index: int = 0

    @property
    def is_warp(self) -> bool:
        return self.backend == "warp"

    @property
    def is_opencl(self) -> bool:
        return self.backend == "opencl"

    @property
    def is_cuda(self) -> bool:
        """True for a Warp CUDA device (``"cuda:i"``)."""
        return self.backend == "warp" and self.name.startswith("cuda")

    @property
    def is_cpu(self) -> bool:
        """True for host execution (Warp CPU or an OpenCL CPU device)."""
        if self.backend == "warp":
            return self.name == "cpu"
        import pyopencl as cl

        return bool(_opencl_devices()[self.index].type & cl.device_type.CPU)

    @property
    def warp_name(self) -> str:
        if not self.is_warp:
            raise ValueError(f"{self.name} is not a Warp device")
        return self.name

    def __str__(self) -> str:  # pragma: no cover - trivial
        return self.name


_state = threading.local()
_env_default = os.environ.get("CANONFORMS_DEVICE", "cpu")


def get_default_device() -> str:
    return getattr(_state, "default", _env_default)


def set_default_device(device: str) -> None:
    """Set the device used when ``device=None`` and the data says nothing."""
    resolve_device(device)  # validate now, not at first use
    _state.default = device


@contextlib.contextmanager
def use_device(device: str):
    """Scoped override of the default device: ``with use_device("cuda"): ...``."""
    old = get_default_device()
    set_default_device(device)
    try:
        yield
    finally:
        _state.default = old


# ----------------------------------------------------------------------------- Warp

@functools.lru_cache(maxsize=1)
def warp():
    """Import and initialise Warp once, quietly, with its kernel cache.

    Returns the ``warp`` module.
    """
    import warp as wp

    # log_level replaced config.quiet in recent Warp; a missing driver is not a warning here
    if hasattr(wp, "LOG_ERROR") and hasattr(wp.config, "log_level"):
        wp.config.log_level = wp.LOG_ERROR
    wp.config.quiet = True
    cache = os.environ.get("CANONFORMS_WARP_CACHE")
    if cache:
        wp.config.kernel_cache_dir = cache
    wp.init()
    return wp


def _warp_cuda_count() -> int:
    try:
        return int(warp().get_cuda_device_count())
    except Exception:  # Warp without a driver reports errors differently across versions
        return 0


# ----------------------------------------------------------------------------- OpenCL

_PROBE_SOURCE = "__kernel void probe(__global float* a) { a[get_global_id(0)] = 1.0f; }"


def _build_probe(dev) -> None:
    """Build a one-line kernel on ``dev``; raises what the OpenCL compiler raises."""
    import pyopencl as cl

    cl.Program(cl.Context([dev]), _PROBE_SOURCE).build()


def split_usable(devices, probe=_build_probe):
    """``(usable, unusable)``: the devices ``probe`` builds on, and ``(device name, reason)`` of the rest.

    The reason is the compiler's first error line (the whole message when it
    names none), so the error raised for such a device says what went wrong.
    """
    usable, unusable = [], []
    for dev in devices:
        try:
            probe(dev)
        except Exception as exc:  # noqa: BLE001 - any compiler failure makes the device unusable, not a crash
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
            errors = [ln for ln in lines if ln.lower().startswith("error")]
            reason = (errors or lines or [type(exc).__name__])[0]
            unusable.append((str(getattr(dev, "name", dev)).strip(), reason))
        else:
            usable.append(dev)
    return usable, unusable


@functools.lru_cache(maxsize=1)
def _opencl_scan():
    try:
        import pyopencl as cl
    except ImportError:  # pragma: no cover - pyopencl is a hard dependency
        return [], []
    devices = []
    try:
        for platform in cl.get_platforms():
            devices.extend(platform.get_devices())
    except cl.Error:
        return [], []
    return split_usable(devices)


def _opencl_devices():
    """The usable OpenCL devices, in pyopencl's order (``opencl:i`` is the i-th)."""
    return _opencl_scan()[0]


def opencl_unusable() -> list[tuple[str, str]]:
    """``(device name, reason)`` of every OpenCL device present that cannot build kernels."""
    return list(_opencl_scan()[1])


def _unusable_note() -> str:
    bad = opencl_unusable()
    return "".join(f"; {name} is present but cannot build kernels ({why})" for name, why in bad)


@functools.lru_cache(maxsize=None)
def opencl_context(index: int = 0):
    """Return a cached ``(context, queue, device)`` for OpenCL device ``index``."""
    import pyopencl as cl

    devs = _opencl_devices()
    if index >= len(devs):
        raise BackendUnavailableError(
            f"OpenCL device {index} requested but {len(devs)} usable OpenCL device(s) found"
            f" (install pocl-binary-distribution for a CPU device){_unusable_note()}"
        )
    dev = devs[index]
    ctx = cl.Context([dev])
    queue = cl.CommandQueue(ctx)
    return ctx, queue, dev


_CL_DIR = Path(__file__).resolve().parent / "cl"
_INCLUDE = re.compile(r'^#include "([A-Za-z0-9_.]+)"[ \t]*$', re.M)


@functools.lru_cache(maxsize=None)
def _opencl_program_cached(index: int, filename: str, defines: tuple, directory: Path):
    import pyopencl as cl

    ctx, _, dev = opencl_context(index)
    path = directory / filename
    if not path.is_file():
        raise FileNotFoundError(f"OpenCL source {path} not found")
    header = "".join(f"#define {k} {v}\n" for k, v in defines)
    # ``#include "x.h"`` lines are replaced by kernels/cl/x.h, so the program text (and with it
    # pyopencl's binary cache key) holds every shared piece it uses
    src = header + _INCLUDE.sub(lambda m: (directory / m.group(1)).read_text(), path.read_text())
    try:
        return cl.Program(ctx, src).build(options=["-cl-std=CL1.2"])
    except cl.RuntimeError as exc:  # keep the build log: it is the only useful part
        raise RuntimeError(f"building {filename} for {dev.name} failed:\n{exc}") from exc


def opencl_program(index: int, filename: str, *, directory: str | Path | None = None, **defines):
    """Build (once) the ``kernels/cl/<filename>`` source with ``#define``s prepended.

    ``opencl_program(0, "geodesic.cl", REAL="float")`` prepends
    ``#define REAL float``.  ``directory`` reads the source and its includes
    from another folder instead of ``kernels/cl``.  Programs are cached per
    (device, file, defines, folder).
    """
    folder = _CL_DIR if directory is None else Path(directory).resolve()
    return _opencl_program_cached(index, filename, tuple(sorted(defines.items())), folder)


def opencl_has_fp64(index: int = 0) -> bool:
    """Whether OpenCL device ``index`` supports double precision."""
    _, _, dev = opencl_context(index)
    return "cl_khr_fp64" in dev.extensions or bool(getattr(dev, "double_fp_config", 0))


# ----------------------------------------------------------------------------- resolution

def available_backends() -> list[str]:
    """Canonical names of every device present: ``["cpu", "opencl:0", "cuda:0", ...]``.

    Tests parametrise over this list so that each kernel runs on every backend
    the machine has.
    """
    names = ["cpu"]
    names += [f"opencl:{i}" for i in range(len(_opencl_devices()))]
    names += [f"cuda:{i}" for i in range(_warp_cuda_count())]
    return names


def _from_data(like) -> str | None:
    if like is None:
        return None
    try:
        import warp as wp  # only if already importable; do not init for numpy data

        if isinstance(like, wp.array):
            return str(like.device)
    except ImportError:  # pragma: no cover
        pass
    if hasattr(like, "__cuda_array_interface__"):
        return "cuda"
    return None


def resolve_device(device=None, like=None) -> Device:
    """Turn a ``device`` argument into a :class:`Device`.

    Parameters
    ----------
    device : None, str or Device
        See the module docstring.
    like : array, optional
        Data the call works on; consulted when ``device`` is None.

    Raises
    ------
    ValueError
        The string is not a device name.
    BackendUnavailableError
        The device is well-formed but this machine does not have it.
    """
    if isinstance(device, Device):
        return device
    if device is None:
        device = _from_data(like) or get_default_device()
    if not isinstance(device, str):
        # warp.context.Device and torch.device both stringify to "cuda:0"/"cpu"
        device = str(device)
    spec = device.strip().lower()
    kind, _, idx = spec.partition(":")
    if idx and not idx.isdigit():
        raise ValueError(f"device index must be an integer, got {device!r}")
    index = int(idx) if idx else 0
    if kind == "cpu":
        if idx and index != 0:
            raise ValueError(f"there is one CPU device, got {device!r}")
        return Device("warp", "cpu", 0)
    if kind in ("cuda", "gpu"):
        count = _warp_cuda_count()
        if index >= count:
            raise BackendUnavailableError(
                f"device {device!r} requested but Warp sees {count} CUDA device(s)"
            )
        return Device("warp", f"cuda:{index}", index)
    if kind in ("opencl", "cl"):
        count = len(_opencl_devices())
        if index >= count:
            raise BackendUnavailableError(
                f"device {device!r} requested but {count} usable OpenCL device(s) found"
                f" (pip install pocl-binary-distribution gives a CPU device){_unusable_note()}"
            )
        return Device("opencl", f"opencl:{index}", index)
    raise ValueError(
        f"unknown device {device!r}: use None, 'cpu', 'cuda', 'cuda:<i>', 'opencl' or 'opencl:<i>'"
    )
