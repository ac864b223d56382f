"""kernels.cuda_wait: the CUDA primary contexts' wait policy (spin / yield / blocking)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from canonforms.kernels.cuda_wait import cuda_wait, set_cuda_wait


def test_unknown_policy_refused():
    with pytest.raises(ValueError, match="policy must be one of auto, spin, yield, blocking"):
        set_cuda_wait("sleep")


def test_policy_set_in_a_fresh_process_and_kept_by_warp():
    # a subprocess: the flag is process-wide, and it must be set before the first CUDA work
    code = (
        "from canonforms.kernels.cuda_wait import set_cuda_wait, cuda_wait\n"
        "ok = set_cuda_wait('blocking')\n"
        "print(ok, cuda_wait())\n"
        "if ok:\n"
        "    import numpy as np\n"
        "    from canonforms.kernels.device import warp\n"
        "    wp = warp()\n"
        "    a = wp.array(np.arange(4, dtype=np.float32), device='cuda:0')\n"
        "    print(float(a.numpy().sum()), cuda_wait())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.split("\n")
    if lines[0] == "False None":  # no CUDA driver or device here: nothing to set, and it says so
        assert cuda_wait() is None
        return
    assert lines[0] == "True blocking", out.stdout
    assert lines[1] == "6.0 blocking", out.stdout  # Warp's context keeps the flag and runs

