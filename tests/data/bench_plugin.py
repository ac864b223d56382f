"""A ``bench/run.py --plugin`` for tests/test_bench_run.py: rows that fail, and one that is slow.

``bench_broken`` raises on every mesh; ``bench_flaky`` raises on the meshes
of subject 1 (names ``<class>_s1_...``) and returns the input elsewhere;
``bench_slow`` returns the input after ``delay`` seconds (a run to kill midway).
"""

import time

import numpy as np

from canonforms.canon.registry import register


@register("bench_broken", label="Broken (test)")
def bench_broken(mesh, *, device=None):
    raise RuntimeError("deliberate failure of the test plugin")


@register("bench_flaky", label="Flaky (test)")
def bench_flaky(mesh, *, device=None):
    if "_s1_" in mesh.name:
        raise ValueError(f"deliberate failure on {mesh.name}")
    return np.asarray(mesh.vertices, dtype=np.float64)


@register("bench_slow", label="Slow (test)")
def bench_slow(mesh, *, device=None, delay: float = 0.4):
    time.sleep(delay)
    return 2.0 * np.asarray(mesh.vertices, dtype=np.float64)
