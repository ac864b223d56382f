"""canonforms.canon: meshes, geometric operators, geodesic and MDS solvers, the canonical-form methods.

``METHODS`` lists the methods registered in this installation (``canon/methods/``,
one module a method family); the paper's tables have fifteen rows.

    from canonforms.canon import Mesh, load_mesh, canonical_form, METHODS
    cf = canonical_form(load_mesh("cat0.off"), "ls_mds", device="cuda")
"""

from .mesh import Mesh
from .registry import METHODS, MethodInfo, canonical_form, register
from .tolerances import TOL, Tolerances
from .io import load_mesh, save_mesh
from .validate import validate_mesh, MeshReport, MeshError, NonManifoldError
from .meshops import normalize, simplify, largest_component, connected_components
from .geodesics import geodesic_distances, GeodesicSolver, finite_distances
from .heat import HeatSolver, heat_geodesic_gradient
from .sampling import farthest_point_sampling
from . import methods as _methods  # noqa: F401  (registers the methods)

__all__ = [
    "Mesh",
    "METHODS",
    "MethodInfo",
    "canonical_form",
    "register",
    "TOL",
    "Tolerances",
    "load_mesh",
    "save_mesh",
    "validate_mesh",
    "MeshReport",
    "MeshError",
    "NonManifoldError",
    "normalize",
    "simplify",
    "largest_component",
    "connected_components",
    "geodesic_distances",
    "GeodesicSolver",
    "finite_distances",
    "HeatSolver",
    "heat_geodesic_gradient",
    "farthest_point_sampling",
]
