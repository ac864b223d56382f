"""Every Warp kernel module of canonforms compiles for CUDA (sm_90) with NVRTC, GPU or not.

Warp's wheel carries NVRTC, so this runs on the CPU-only CI host and catches a CUDA-only build error
(a construct the Warp CPU accepts and the CUDA code generator or NVRTC rejects) before a GPU run.
The check is ``tools/cuda_compile_check.py``: every module registered after importing
``canonforms.kernels``, every live kernel's module and each kernel's fast-math build.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_every_kernel_module_compiles_for_sm90():
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "cuda_compile_check.py"), "--arch", "90"],
                          capture_output=True, text=True, timeout=900, cwd=ROOT, check=False)
    out = proc.stdout + proc.stderr
    if proc.returncode == 3:  # tools/cuda_compile_check.py NO_NVRTC
        pytest.skip(f"this Warp build cannot compile for sm_90: {proc.stdout.strip()}")
    assert proc.returncode == 0, out[-4000:]
    summary = [line for line in proc.stdout.splitlines() if "modules compiled for sm_90" in line]
    assert summary and " 0 failed" in summary[0], out[-4000:]
    assert int(summary[0].split()[0]) >= 60, summary[0]   # the whole kernel library, not an empty import
