import pytest
from conftest import _only, needs_opencl

from canonforms.kernels import device as dev


def test_requested_backends_found():
    names = dev.available_backends()
    assert names[0] == "cpu"
    if _only:  # a restricted run (CANONFORMS_TEST_BACKENDS): every backend it names is there
        assert set(_only) <= set(names), (_only, names)
    elif not any(n.startswith("opencl:") for n in names) and dev.opencl_unusable():
        # PoCL is installed but its compiler does not know this processor: the OpenCL tests skip,
        # and this says why in the run's summary
        pytest.skip(f"OpenCL present but unusable here: {dev.opencl_unusable()}")
    else:  # CI installs pocl-binary-distribution: a PoCL CPU device must be there
        assert any(n.startswith("opencl:") for n in names), names


def test_device_that_cannot_build_is_left_out_with_its_reason():
    class Fake:
        def __init__(self, name, log=None):
            self.name, self.log = name, log

    def probe(d):
        if d.log is not None:
            raise RuntimeError(d.log)

    devices = [Fake("good"), Fake("zen5 ", "clBuildProgram failed\nerror: unknown target CPU 'generic'\n"),
               Fake("bare", "")]
    usable, unusable = dev.split_usable(devices, probe)
    assert [d.name for d in usable] == ["good"]
    assert unusable == [("zen5", "error: unknown target CPU 'generic'"), ("bare", "RuntimeError")]


@pytest.mark.parametrize("spec,backend,name", [
    ("cpu", "warp", "cpu"), ("CPU", "warp", "cpu"),
    pytest.param("opencl", "opencl", "opencl:0", marks=needs_opencl),
    pytest.param("opencl:0", "opencl", "opencl:0", marks=needs_opencl),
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


@needs_opencl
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


@needs_opencl
def test_follows_warp_data():
    wp = dev.warp()
    a = wp.zeros(3, dtype=float, device="cpu")
    with dev.use_device("opencl"):
        assert dev.resolve_device(None, like=a).name == "cpu"


@needs_opencl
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
