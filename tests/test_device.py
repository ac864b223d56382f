import pytest

from canonforms.kernels import device as dev


def test_cpu_and_opencl_found():
    names = dev.available_backends()
    assert names[0] == "cpu"
    # CI installs pocl-binary-distribution: a PoCL CPU device must be there
    assert any(n.startswith("opencl:") for n in names), names


@pytest.mark.parametrize("spec,backend,name", [
    ("cpu", "warp", "cpu"), ("CPU", "warp", "cpu"), ("opencl", "opencl", "opencl:0"),
    ("opencl:0", "opencl", "opencl:0"),
])
def test_resolve(spec, backend, name):
    d = dev.resolve_device(spec)
    assert (d.backend, d.name) == (backend, name)


@pytest.mark.parametrize("spec", ["tpu", "cuda:x", "cpu:1", "opencl:-1", ""])
def test_resolve_bad_name(spec):
    with pytest.raises(ValueError):
        dev.resolve_device(spec)


def test_missing_backend_is_clear():
    with pytest.raises(dev.BackendUnavailableError, match="CUDA"):
        dev.resolve_device(f"cuda:{dev._warp_cuda_count()}")
    with pytest.raises(dev.BackendUnavailableError, match="OpenCL"):
        dev.resolve_device("opencl:99")


def test_default_and_scoped_override():
    # the default is "cpu" unless CANONFORMS_DEVICE names another (the GPU box's test runs do)
    before = dev.resolve_device(None).name
    assert before == dev.resolve_device(dev.get_default_device()).name
    with dev.use_device("opencl"):
        assert dev.resolve_device(None).name == "opencl:0"
    assert dev.resolve_device(None).name == before
    with dev.use_device("cpu"):
        assert dev.resolve_device(None).name == "cpu"
    assert dev.resolve_device(None).name == before


def test_follows_warp_data():
    wp = dev.warp()
    a = wp.zeros(3, dtype=float, device="cpu")
    with dev.use_device("opencl"):
        assert dev.resolve_device(None, like=a).name == "cpu"


def test_opencl_program_defines(tmp_path):
    import numpy as np
    import pyopencl as cl

    (tmp_path / "t.cl").write_text(
        "__kernel void fill(__global float* a) { a[get_global_id(0)] = VALUE; }\n"
    )
    ctx, q, _ = dev.opencl_context(0)
    prg = dev.opencl_program(0, "t.cl", directory=tmp_path, VALUE="2.5f")
    out = np.zeros(7, np.float32)
    buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, out.nbytes)
    prg.fill(q, (7,), None, buf)
    cl.enqueue_copy(q, out, buf)
    assert np.all(out == 2.5)


def test_importing_canon_and_retrieval_loads_no_device_runtime():
    """docs/architecture.md: only kernels/ imports warp or pyopencl, lazily, so the library imports cheaply."""
    import subprocess
    import sys

    code = ("import sys, canonforms.canon, canonforms.retrieval; "
            "print(sorted(m for m in ('warp', 'pyopencl') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]", out.stdout
