"""The benchmark's result cache: canonical forms and retrieval distance matrices.

Every file is written to a temporary name in its final folder and moved into
place with :func:`os.replace` (atomic on POSIX and Windows): an interrupted
run leaves either a whole result or none, and a rerun skips whatever exists.

Keys are SHA-1 hashes of JSON blobs:

* a form: the mesh fingerprint (vertices + faces), the method, its
  parameters (the protocol's simplification included) and the method's code
  version (:func:`form_versions`: a hash of the sources its module imports,
  transitively, so editing one row recomputes that row's forms only);
* a retrieval result: the framework, its options, the codebook seed, the
  code version of ``retrieval`` and ``kernels``, and the keys of the forms
  it ranks (so a different subset of models, e.g. ``--limit``, is a
  different result).
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib
import importlib.util
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

__all__ = ["source_hash", "method_sources", "form_versions", "form_key", "retrieval_key", "atomic_savez", "load_npz", "Cache"]


def _package_dir(folder: str) -> Path:
    mod = importlib.import_module(f"canonforms.{folder}")
    return Path(mod.__file__).resolve().parent


def source_hash(folders=("canon", "kernels")) -> str:
    """Hash of the library sources under ``folders``: a code change invalidates cached results."""
    h = hashlib.sha1()
    for folder in folders:
        base = _package_dir(folder)
        for p in sorted(base.rglob("*")):
            if p.suffix in (".py", ".cl", ".h") and "__pycache__" not in p.parts:
                h.update(f"{folder}/{p.relative_to(base)}".encode())
                h.update(p.read_bytes())
    return h.hexdigest()[:12]


@functools.lru_cache(maxsize=None)
def _module_file(name: str):
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError, AttributeError):
        return None
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin).resolve()


@functools.lru_cache(maxsize=None)
def _imported_names(path: Path, modname: str) -> frozenset:
    """Every module an ``import`` anywhere in the file may name (top level and inside functions).

    Cached: the methods' closures share most of their modules, and each file is parsed once a run."""
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg = modname if path.name == "__init__.py" else modname.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = pkg.split(".")
                parts = parts[: len(parts) - node.level + 1]
                mod = ".".join(parts + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)  # "from pkg import submodule"
    return frozenset(out)


def method_sources(method: str) -> list:
    """The source files a registered method's forms can depend on, sorted.

    The method's own module and, transitively, every ``canonforms`` module
    any of them imports (at the top or inside a function: the import
    statements are read, not executed), plus ``canon/registry.py`` (the
    ``canonical_form`` wrapper), this benchmark's ``forms.py`` (the job that
    runs it) and, when the closure reaches ``canonforms.kernels``, every
    OpenCL source (``kernels/cl``).  A package's ``__init__`` counts only when
    it is imported itself.  Modules outside ``canonforms`` other than the
    method's own (a plugin) are not followed: an installed dependency's
    version is not part of the key.
    """
    from canonforms.canon import METHODS

    root = METHODS[method].func.__module__
    seen, todo = {}, [root]
    while todo:
        name = todo.pop()
        if name in seen or not (name == root or name.startswith("canonforms.")):
            continue
        path = _module_file(name)
        if path is None:
            continue
        seen[name] = path
        todo.extend(_imported_names(path, name) - set(seen))
    files = set(seen.values()) | {_module_file("canonforms.canon.registry"), Path(__file__).with_name("forms.py")}
    if any(n.startswith("canonforms.kernels") for n in seen):
        cl = _package_dir("kernels") / "cl"
        files.update(p for p in cl.rglob("*") if p.suffix in (".cl", ".h"))
    return sorted(p.resolve() for p in files)


def form_versions(methods) -> dict:
    """``{method: hash}`` of :func:`method_sources`: an edit invalidates only the forms of the methods
    whose sources it touches."""
    out = {}
    for m in methods:
        h = hashlib.sha1()
        for p in method_sources(m):
            h.update(p.name.encode())
            h.update(p.read_bytes())
        out[m] = h.hexdigest()[:12]
    return out


def _hash(blob: dict) -> str:
    return hashlib.sha1(json.dumps(blob, sort_keys=True, default=str).encode()).hexdigest()


def form_key(fingerprint: str, method: str, params: dict, version: str) -> str:
    """Cache key of one (mesh, method, parameters, code version) canonical form."""
    return _hash({"mesh": fingerprint, "method": method, "params": params, "version": version})


def retrieval_key(framework: str, options: dict, seed: int, form_keys, version: str) -> str:
    """Cache key of one (framework, options, codebook seed, ranked forms) distance matrix."""
    return _hash({"framework": framework, "options": options, "seed": int(seed),
                  "forms": list(form_keys), "version": version})


def _atomic_write(path: Path, mode: str, write) -> Path:
    """``write(fh)`` into a temporary file beside ``path``, then :func:`os.replace` onto it.

    A reader sees either the old file or the whole new one, never a partial
    write; a killed writer leaves at most a ``*.tmp`` file that is never read.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def atomic_savez(path: Path, **arrays) -> Path:
    """``np.savez`` to ``path`` atomically (:func:`_atomic_write`)."""
    return _atomic_write(path, "wb", lambda fh: np.savez(fh, **arrays))


def atomic_write_text(path: Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (:func:`_atomic_write`)."""
    return _atomic_write(path, "w", lambda fh: fh.write(text))


def load_npz(path: Path) -> dict | None:
    """The arrays of a cached ``.npz``, or None when absent or unreadable (then recomputed)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, KeyError, ValueError, EOFError):
        return None


class Cache:
    """The cache folder: ``forms/<method>/<key>.npz`` and ``retrieval/<framework>/<key>.npz``."""

    def __init__(self, root):
        self.root = Path(root)

    def sweep_stale(self, max_age_s: float = 3600.0) -> int:
        """Delete ``*.tmp`` files a killed writer left, if older than ``max_age_s``; their count.

        Younger ones may belong to a writer still running (another worker or run
        sharing the folder), so they stay; no reader ever opens a ``*.tmp``.
        """
        now, n = time.time(), 0
        for p in self.root.rglob("*.tmp") if self.root.is_dir() else ():
            try:
                if now - p.stat().st_mtime > max_age_s:
                    p.unlink()
                    n += 1
            except FileNotFoundError:  # its writer finished or another sweep took it
                pass
        return n

    def form_path(self, method: str, key: str) -> Path:
        return self.root / "forms" / method / f"{key}.npz"

    def retrieval_path(self, framework: str, key: str) -> Path:
        return self.root / "retrieval" / framework / f"{key}.npz"
