"""How this process's CUDA contexts wait for the GPU: spin, yield or block.

A host thread that waits for the GPU (a synchronisation, a device-to-host
copy) follows its context's scheduling flag (CUDA driver API,
``cuDevicePrimaryCtxSetFlags``): ``spin`` busy-waits on a core, ``yield``
spins but yields the core to other threads, ``blocking`` sleeps on an OS
primitive until the GPU signals.  The driver's default, ``auto``, spins
whenever the process has fewer contexts than the host has cores -- which is
every one-context process on a many-core host.  Several processes sharing
one card while the host does other CPU work (the benchmark's form processes
beside CM-BOF's SIFT threads) then burn a core each on waiting; ``blocking``
gives those cycles back at the price of a wake-up latency of some
microseconds a wait.

The flag belongs to the device's *primary* context, the one Warp uses, and
applies to the whole process; set it before the process's first CUDA work
(the benchmark does, in each worker process's initialiser).  The driver is
reached through ``ctypes`` (``libcuda.so.1`` / ``nvcuda.dll``); without one,
:func:`set_cuda_wait` does nothing and says so.  Only the three scheduling
bits of the flags are changed.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import sys

__all__ = ["CUDA_WAIT_POLICIES", "set_cuda_wait", "cuda_wait"]

#: policy name -> CU_CTX_SCHED_* value (cuda.h)
CUDA_WAIT_POLICIES = {"auto": 0x0, "spin": 0x1, "yield": 0x2, "blocking": 0x4}
_SCHED_MASK = 0x7


@functools.lru_cache(maxsize=1)
def _driver():
    """The CUDA driver library after ``cuInit(0)``, or None (no driver, no device)."""
    names = ["nvcuda.dll"] if sys.platform == "win32" else ["libcuda.so.1", ctypes.util.find_library("cuda")]
    for name in names:
        if not name:
            continue
        try:
            lib = ctypes.CDLL(name)
        except OSError:
            continue
        try:
            if lib.cuInit(0) != 0:
                return None
        except AttributeError:
            return None
        return lib
    return None


def _devices(lib) -> list:
    count = ctypes.c_int(0)
    if lib.cuDeviceGetCount(ctypes.byref(count)) != 0:
        return []
    out = []
    for i in range(count.value):
        dev = ctypes.c_int(0)
        if lib.cuDeviceGet(ctypes.byref(dev), i) == 0:
            out.append(dev)
    return out


def _state(lib, dev) -> int:
    flags, active = ctypes.c_uint(0), ctypes.c_int(0)
    rc = lib.cuDevicePrimaryCtxGetState(dev, ctypes.byref(flags), ctypes.byref(active))
    if rc != 0:
        raise RuntimeError(f"cuDevicePrimaryCtxGetState failed with CUDA error {rc}")
    return int(flags.value)


def set_cuda_wait(policy: str) -> bool:
    """Set how every CUDA device's primary context of this process waits for the GPU.

    Parameters
    ----------
    policy : {"auto", "spin", "yield", "blocking"}
        See the module docstring.

    Returns
    -------
    bool
        True when the flag was set on every device; False when this process
        has no CUDA driver or device (nothing to set).

    Raises
    ------
    ValueError
        For an unknown policy.
    RuntimeError
        When the driver refuses the flag (its error code is given).
    """
    if policy not in CUDA_WAIT_POLICIES:
        raise ValueError(f"policy must be one of {', '.join(CUDA_WAIT_POLICIES)}; got {policy!r}")
    lib = _driver()
    if lib is None:
        return False
    devices = _devices(lib)
    if not devices:
        return False
    setter = getattr(lib, "cuDevicePrimaryCtxSetFlags_v2", None) or lib.cuDevicePrimaryCtxSetFlags
    for dev in devices:
        flags = (_state(lib, dev) & ~_SCHED_MASK) | CUDA_WAIT_POLICIES[policy]
        rc = setter(dev, ctypes.c_uint(flags))
        if rc != 0:
            raise RuntimeError(f"cuDevicePrimaryCtxSetFlags({policy!r}) failed with CUDA error {rc}")
    return True


def cuda_wait(ordinal: int = 0) -> str | None:
    """The wait policy of CUDA device ``ordinal``'s primary context, or None without a driver or device."""
    lib = _driver()
    if lib is None:
        return None
    devices = _devices(lib)
    if not 0 <= ordinal < len(devices):
        return None
    bits = _state(lib, devices[ordinal]) & _SCHED_MASK
    return next((k for k, v in CUDA_WAIT_POLICIES.items() if v == bits), f"0x{bits:x}")
