"""The kernel-variant builder (kernels/variants.py) and Device.is_cuda."""

from __future__ import annotations

import numpy as np
import pytest

from canonforms.kernels.device import Device, warp
from canonforms.kernels.variants import cached_builder, for_device, kernel_variant
from conftest import BACKENDS

wp = warp()


@wp.kernel
def _hypot_kernel(x: wp.array(dtype=float), y: wp.array(dtype=float), out: wp.array(dtype=float)):
    i = wp.tid()
    out[i] = wp.sqrt(x[i] * x[i] + y[i] * y[i]) / (1.0 + x[i])


def test_device_kinds():
    assert Device("warp", "cuda:1", 1).is_cuda
    assert not Device("warp", "cpu", 0).is_cuda
    assert not Device("opencl", "opencl:0", 0).is_cuda


def test_kernel_variant_is_built_once_and_runs(rng):
    # the precise build is the kernel itself; the fast-math build is another module, cached
    assert kernel_variant(_hypot_kernel) is _hypot_kernel
    fast = kernel_variant(_hypot_kernel, fast_math=True)
    assert fast is not _hypot_kernel and kernel_variant(_hypot_kernel, fast_math=True) is fast
    cpu = Device("warp", "cpu", 0)
    # only CUDA gets the fast build: the Warp CPU stays bit-equal to the OpenCL twins
    assert for_device(_hypot_kernel, cpu, fast_math=True) is _hypot_kernel
    assert for_device(_hypot_kernel, Device("warp", "cuda:0", 0), fast_math=True) is fast
    assert for_device(_hypot_kernel, Device("warp", "cuda:0", 0), fast_math=False) is _hypot_kernel
    dev = next((b for b in BACKENDS if not b.startswith("opencl")), None)
    if dev is None:
        pytest.skip("no Warp device in this run")
    x, y = rng.uniform(0.1, 2.0, 257).astype(np.float32), rng.uniform(0.1, 2.0, 257).astype(np.float32)
    ref = np.hypot(x.astype(np.float64), y) / (1.0 + x.astype(np.float64))
    for k in (_hypot_kernel, fast):
        out = wp.zeros(257, dtype=float, device=dev)
        wp.launch(k, dim=257, device=dev, inputs=[wp.array(x, device=dev), wp.array(y, device=dev), out])
        np.testing.assert_allclose(out.numpy(), ref, rtol=2e-6)


def test_cached_builder_builds_each_constant_once():
    calls = []

    @cached_builder
    def build(width: int):
        calls.append(width)
        return ("kernel", width)

    assert build(4) is build(4) and build(8) == ("kernel", 8)
    assert calls == [4, 8]
