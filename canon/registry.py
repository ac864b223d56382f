"""The method registry: ``canonical_form(mesh, method, device=..., **params)``.

A method is a function ``f(mesh: Mesh, *, device, **params) -> (n, 3) array``
registered with :func:`register`.  :func:`canonical_form` validates the mesh,
calls the method, checks its output (finite, right shape) and returns
``mesh.with_vertices(X)`` tagged with the method name and parameters.

Only methods that are implemented are registered: ``METHODS`` is the list a
benchmark can run.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from .mesh import Mesh

__all__ = ["MethodInfo", "METHODS", "register", "canonical_form", "method_defaults"]


@dataclass(frozen=True)
class MethodInfo:
    """What the registry knows of a method.

    Attributes
    ----------
    name : registry key (a row of the paper's tables)
    func : the implementation
    label : the paper's row label
    needs_manifold : whether the method requires an edge-manifold mesh
    approximation : "" or a sentence saying how it departs from the paper
    defaults : keyword defaults of ``func`` (part of the cache key)
    """

    name: str
    func: Callable[..., np.ndarray]
    label: str
    needs_manifold: bool = False
    approximation: str = ""
    defaults: Mapping[str, Any] = field(default_factory=dict)


#: name -> MethodInfo, in registration order (the paper's table order)
METHODS: dict[str, MethodInfo] = {}


def register(name: str, *, label: str, needs_manifold: bool = False, approximation: str = ""):
    """Decorator registering a canonical-form method under ``name``."""

    def deco(func):
        if name in METHODS:
            raise ValueError(f"method {name!r} registered twice")
        sig = inspect.signature(func)
        defaults = {
            k: p.default
            for k, p in sig.parameters.items()
            if p.kind == p.KEYWORD_ONLY and p.default is not p.empty and k != "device"
        }
        METHODS[name] = MethodInfo(name, func, label, needs_manifold, approximation, defaults)
        return func

    return deco


def method_defaults(method: str) -> dict:
    return dict(_lookup(method).defaults)


def _lookup(method: str) -> MethodInfo:
    try:
        return METHODS[method]
    except KeyError:
        raise ValueError(
            f"unknown canonical-form method {method!r}; registered: {', '.join(METHODS)}"
        ) from None


def canonical_form(mesh: Mesh, method: str, *, device=None, **params) -> Mesh:
    """Compute the canonical form of ``mesh`` with a registered method.

    Parameters
    ----------
    mesh : Mesh
    method : str
        A key of :data:`METHODS`.
    device : None or str
        See :func:`canonforms.kernels.resolve_device`.
    **params
        Method parameters (see each method's docstring); unknown names raise.

    Returns
    -------
    Mesh
        Same faces, canonical vertex positions; ``metadata["canonical_form"]``
        holds the method name and the full parameter set used.
    """
    if not isinstance(mesh, Mesh):
        raise TypeError(f"canonical_form needs a canonforms Mesh, got {type(mesh).__name__}")
    info = _lookup(method)
    unknown = set(params) - set(info.defaults)
    if unknown:
        raise TypeError(
            f"{method}: unknown parameter(s) {sorted(unknown)}; accepted: {sorted(info.defaults)}"
        )
    if info.needs_manifold:
        from .validate import validate_mesh

        report = validate_mesh(mesh)
        if not report.is_edge_manifold:
            from .validate import NonManifoldError

            raise NonManifoldError(
                f"{method} needs an edge-manifold mesh; {mesh.name or 'mesh'} has"
                f" {report.n_nonmanifold_edges} non-manifold edge(s)"
            )
    if method != "original" and mesh.n_faces:
        # every face degenerate (e.g. all vertices at one point): no surface to measure distances on,
        # and the methods would return a silent all-zero "canonical form"
        from .tolerances import TOL

        h = mesh.mean_edge_length
        if not np.any(mesh.face_areas > TOL.degenerate_area * max(h * h, np.finfo(float).tiny)):
            raise ValueError(
                f"{method}: {mesh.name or 'mesh'} has no non-degenerate face (zero surface area);"
                " nothing to canonicalise"
            )
    full = dict(info.defaults)
    full.update(params)
    X = np.asarray(info.func(mesh, device=device, **params), dtype=np.float64)
    if X.shape != (mesh.n_vertices, 3):
        raise RuntimeError(f"{method} returned shape {X.shape}, expected ({mesh.n_vertices}, 3)")
    if not np.all(np.isfinite(X)):
        raise RuntimeError(f"{method} produced non-finite coordinates on {mesh.name or 'mesh'}")
    return mesh.with_vertices(X, canonical_form={"method": method, "params": full})
