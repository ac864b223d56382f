"""Compile every canonforms Warp module for a CUDA architecture with NVRTC, no GPU needed.

    python tools/cuda_compile_check.py [--arch 90] [--pytest PYTEST_ARGS...]

Warp's wheel carries NVRTC, so CUDA code generation and compilation run on a machine without a
driver (``warp.compile_aot_module``).  This catches CUDA-only build errors of every kernel before
a GPU run.  The modules checked are those registered after importing every
``canonforms.kernels`` submodule; with ``--pytest``, the given tests run first on the Warp CPU, so
the kernels that factories build at run time are registered and checked too.  Prints one line a
module and exits 1 if any module fails, 3 if this Warp has no NVRTC for the architecture.  The compiled files go to a temporary folder.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
import tempfile
import time
import traceback

#: exit status when this Warp cannot compile for the architecture (a build without CUDA or NVRTC)
NO_NVRTC = 3


def _import_kernels():
    import canonforms.kernels as k

    for info in pkgutil.walk_packages(k.__path__, k.__name__ + "."):
        if ".cl" in info.name:
            continue
        importlib.import_module(info.name)


def _modules(wp, ctx):
    """canonforms' Warp modules: the registered ones, those of every live kernel (factory builds,
    ``module="unique"``), and the fast-math build of each kernel (what ``kernels.variants`` makes on CUDA)."""
    import gc

    from canonforms.kernels.variants import kernel_variant

    mods = {id(m): m for name, m in ctx.user_modules.items() if name.startswith("canonforms")}
    kernels = [o for o in gc.get_objects() if isinstance(o, wp.Kernel)
               and getattr(o.func, "__module__", "").startswith("canonforms")]
    for k in kernels:
        mods.setdefault(id(k.module), k.module)
    for k in kernels:
        if k.is_generic or k.module.options.get("fast_math"):
            continue  # a generic kernel builds in its callers; a fast-math build has no other variant
        v = kernel_variant(k, fast_math=True)
        mods.setdefault(id(v.module), v.module)
    return sorted(mods.values(), key=lambda m: m.name)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", type=int, default=90, help="CUDA compute capability (90: H100 / H200)")
    ap.add_argument("--pytest", action="store_true",
                    help="run pytest first, in this process, with the remaining arguments")
    args, rest = ap.parse_known_args(argv)
    if rest and not args.pytest:
        ap.error(f"unrecognised arguments: {' '.join(rest)} (pytest arguments go after --pytest)")
    if args.pytest:
        import pytest

        rc = pytest.main(["-q", "-p", "no:cacheprovider", *rest])
        if rc not in (0, 5):
            print(f"pytest exited {rc}; checking the modules registered so far")
    _import_kernels()
    import warp as wp
    import warp._src.context as ctx

    wp.init()
    rt = ctx.runtime
    if not (getattr(rt, "is_cuda_enabled", False) and args.arch in (getattr(rt, "nvrtc_supported_archs", None) or ())):
        print(f"no NVRTC for sm_{args.arch} in this Warp build: nothing checked")
        return NO_NVRTC
    mods = _modules(wp, ctx)
    failed = skipped = 0
    with tempfile.TemporaryDirectory() as tmp:
        for m in mods:
            if not m.kernels and not m.functions:
                continue
            t0 = time.perf_counter()
            try:
                wp.compile_aot_module(m, arch=args.arch, module_dir=f"{tmp}/{len(os.listdir(tmp))}")
                print(f"ok    {m.name}  ({len(m.kernels)} kernels, {time.perf_counter() - t0:.1f} s)")
            except RuntimeError as e:
                if "No compilable kernels" not in str(e):
                    raise
                skipped += 1  # functions or unspecialised generic kernels only: built into their callers
                print(f"skip  {m.name}  (no non-generic kernel of its own)")
            except Exception:  # noqa: BLE001 - report every module's failure, then exit non-zero
                failed += 1
                print(f"FAIL  {m.name}")
                traceback.print_exc(limit=3)
    print(f"{len(mods) - failed - skipped} of {len(mods)} modules compiled for sm_{args.arch}, "
          f"{skipped} without kernels of their own, {failed} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
