"""``--plugin MODULE_OR_PATH``: import modules that register extra canonical-form methods.

A plugin is any module (an importable name such as ``mypkg.mymethod``, or a
path to a ``.py`` file) whose import calls
:func:`canonforms.canon.registry.register`::

    import numpy as np
    from canonforms.canon.registry import register

    @register("my_method", label="My method")
    def my_method(mesh, *, device=None, scale: float = 1.0):
        return scale * np.asarray(mesh.vertices)

``--methods all`` then includes ``my_method`` (after the built-in rows) and
every table, plot and cache treats it like a built-in row.  Local worker
processes and Dask workers import the same plugins before their first task
(a path must then exist on the workers too).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path

__all__ = ["load_plugins"]


def load_plugins(plugins) -> list:
    """Import each plugin once per process; returns the module objects."""
    mods = []
    for p in plugins:
        path = Path(p)
        if p.endswith(".py") or path.is_file():
            if not path.is_file():
                raise SystemExit(f"--plugin {p}: no such file")
            name = "canonforms_plugin_" + hashlib.sha1(str(path.resolve()).encode()).hexdigest()[:10]
            if name not in sys.modules:
                spec = importlib.util.spec_from_file_location(name, path)
                mod = importlib.util.module_from_spec(spec)
                sys.modules[name] = mod
                try:
                    spec.loader.exec_module(mod)
                except BaseException:
                    del sys.modules[name]
                    raise
            mods.append(sys.modules[name])
        else:
            mods.append(importlib.import_module(p))
    return mods
