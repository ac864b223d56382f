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


#: components of fewer vertices than this have no canonical form: the methods leave them as they are
MIN_COMPONENT_VERTICES = 4


def _shaped_vertices(mesh: Mesh, method: str) -> np.ndarray:
    """``(n,) bool``: the vertices in connected pieces of at least ``MIN_COMPONENT_VERTICES`` vertices.

    The others (in no face, or in a piece too small to have a shape) are
    not computed on and keep their input positions.  A mesh with no such
    piece (an unwelded triangle soup) would come back unchanged, a silent
    non-answer, so it is refused; a mesh where most vertices lie outside
    them gets a warning for the same reason.
    """
    from .meshops import connected_components

    n_comp, label = connected_components(mesh)
    sizes = np.bincount(label[label >= 0], minlength=n_comp)
    small = sizes < MIN_COMPONENT_VERTICES
    name = mesh.name or "mesh"
    hint = ("weld coincident vertices first (canonforms.canon.meshops.merge_duplicate_vertices, or"
            " load_mesh(path, merge_vertices=True), as an STL file needs)")
    if n_comp == 0 or small.all():
        raise ValueError(f"{method}: {name} is {n_comp} piece(s) of at most {int(sizes.max())} vertices (an"
                         f" unwelded triangle soup?): no piece has a shape to canonicalise; {hint}")
    loose = int(sizes[small].sum())
    if loose > 0.5 * mesh.n_vertices:
        import warnings

        warnings.warn(f"{method}: {loose} of {mesh.n_vertices} vertices of {name} lie in {int(small.sum())}"
                      f" piece(s) of fewer than {MIN_COMPONENT_VERTICES} vertices, which keep their input"
                      f" positions; {hint}", stacklevel=3)
    return (label >= 0) & ~small[np.maximum(label, 0)]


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

    Raises
    ------
    ValueError
        The mesh has no non-degenerate face, or no connected piece of at
        least ``MIN_COMPONENT_VERTICES`` vertices (an unwelded soup).
    NonManifoldError
        A method that needs an edge-manifold mesh got one that is not.

    Notes
    -----
    Vertices in no face, and pieces of fewer than ``MIN_COMPONENT_VERTICES``
    vertices, are left out of the computation and keep their input
    positions; every method embeds each remaining connected piece on its own
    (see the method's docstring for how the pieces are placed).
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
        keep = _shaped_vertices(mesh, method)
    full = dict(info.defaults)
    full.update(params)
    if method != "original" and mesh.n_faces and not keep.all():
        # vertices in no face or in too small a piece: the method sees the mesh without them, and
        # they keep their input positions
        from .meshops import remove_unreferenced

        inner = remove_unreferenced(Mesh(mesh.vertices, mesh.faces[keep[mesh.faces[:, 0]]], mesh.name))
        X = mesh.vertices.copy()
        X[keep] = _run(info, method, inner, device, params)
    else:
        X = _run(info, method, mesh, device, params)
    return mesh.with_vertices(X, canonical_form={"method": method, "params": full})


def _run(info, method: str, mesh: Mesh, device, params) -> np.ndarray:
    X = np.asarray(info.func(mesh, device=device, **params), dtype=np.float64)
    if X.shape != (mesh.n_vertices, 3):
        raise RuntimeError(f"{method} returned shape {X.shape}, expected ({mesh.n_vertices}, 3)")
    if not np.all(np.isfinite(X)):
        raise RuntimeError(f"{method} produced non-finite coordinates on {mesh.name or 'mesh'}")
    return X
