"""Shared fixtures: every kernel test runs on every backend this machine has."""

from __future__ import annotations

import os

import numpy as np
import pytest

from canonforms.kernels import available_backends

# CANONFORMS_TEST_BACKENDS=cuda:0,opencl:0 restricts the run (the GPU box's Warp has no CPU compiler)
_only = [b.strip() for b in os.environ.get("CANONFORMS_TEST_BACKENDS", "").split(",") if b.strip()]
BACKENDS = [b for b in available_backends() if not _only or b in _only]


def _warp_cpu_compiles() -> bool:
    """Whether this Warp can build CPU kernels (the GPU box's Warp ships without its CPU compiler)."""
    import warp as wp

    wp.init()
    return bool(wp.is_cpu_available())


#: tests that need the Warp CPU by design (a Warp == OpenCL comparison, the CUDA thread layout
#: emulated on the CPU): skipped, not failed, where Warp cannot compile for the CPU
needs_warp_cpu = pytest.mark.skipif(not _warp_cpu_compiles(),
                                    reason="this Warp cannot compile CPU kernels (no CPU compiler)")


#: tests that name the OpenCL backend: skipped where the run has none, because CANONFORMS_TEST_BACKENDS
#: restricts it (the GPU box's cuda:0 run) or because the OpenCL device present cannot build kernels;
#: test_device.test_requested_backends_found fails an unrestricted run that has no OpenCL at all
needs_opencl = pytest.mark.skipif(not any(b.startswith("opencl") for b in BACKENDS),
                                  reason="no usable OpenCL backend in this run")


def pytest_report_header(config):
    return f"canonforms backends: {', '.join(BACKENDS)}"


@pytest.fixture(params=BACKENDS)
def device(request):
    """Each available backend in turn: 'cpu' (Warp), 'opencl:i' (PoCL in CI), 'cuda:i'."""
    return request.param


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
