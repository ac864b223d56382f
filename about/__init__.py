"""canonforms: canonical forms of non-rigid triangle meshes and their 3D shape-retrieval benchmark.

The distribution maps four folders into this namespace (``pyproject.toml``,
``[tool.setuptools] package-dir``): ``kernels/`` -> :mod:`canonforms.kernels`,
``canon/`` -> :mod:`canonforms.canon`, ``retrieval/`` ->
:mod:`canonforms.retrieval`, and this one, which only names the code
version (results and caches record it).
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
