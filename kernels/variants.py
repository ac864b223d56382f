"""One builder of Warp kernel variants: fast math on CUDA and compile-time constants.

A kernel family often needs several builds of one kernel body: the same code
compiled with fast math (approximate ``sqrt`` and division) for CUDA, or with
some of its loop bounds and accumulator widths fixed at compile time. Those
builds are made here, in one place, instead of as hand-written twins next to
every kernel (the pattern of ``warp/fem/cache.py``):

* :func:`kernel_variant` rebuilds an existing ``@wp.kernel`` with other module
  options (``fast_math``) as a module of its own, once per option set;
* :func:`for_device` picks, for a resolved :class:`~canonforms.kernels.device.Device`,
  the fast-math build on CUDA when asked for and the precise one everywhere
  else (the Warp CPU must stay bit-equal to the OpenCL twins, and on the CPU
  fast math would let the compiler reassociate compensated sums away);
* :func:`cached_builder` memoises a factory of kernels whose compile-time
  constants are its (hashable) arguments, for kernels generated from a
  closure (``wp.static`` on the captured constants).

Every build is cached for the life of the process; nothing here is module
state that changes behaviour: which build runs is chosen by the caller's
tuning object.
"""

from __future__ import annotations

import functools

from .device import Device, warp

__all__ = ["kernel_variant", "for_device", "cached_builder"]

wp = warp()


@functools.lru_cache(maxsize=None)
def kernel_variant(kernel, *, fast_math: bool = False):
    """``kernel``'s body compiled as its own module with the given options.

    Parameters
    ----------
    kernel : warp.Kernel
        A kernel defined with ``@wp.kernel``.
    fast_math : bool
        Compile with fast math (CUDA: approximate ``sqrt``, division, flush to zero).

    Returns
    -------
    warp.Kernel
        ``kernel`` itself when no option differs from the default build.
    """
    if not fast_math:
        return kernel
    return wp.kernel(kernel.func, module="unique", module_options={"fast_math": True})


def for_device(kernel, device: Device, *, fast_math: bool):
    """The build of ``kernel`` that runs on ``device``: fast math only on CUDA and only if asked."""
    return kernel_variant(kernel, fast_math=bool(fast_math) and device.is_cuda)


def cached_builder(factory):
    """Memoise a kernel factory whose arguments are its compile-time constants.

    ``factory(*constants)`` must return a ``warp.Kernel`` built from a closure
    over the constants; the decorated factory builds each combination once.
    """
    return functools.lru_cache(maxsize=None)(factory)
