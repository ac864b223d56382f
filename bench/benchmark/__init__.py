"""The canonical-forms benchmark (Pickup et al. 2018) as a package; ``bench/run.py`` is its command line.

Split by job:

* :mod:`.data`        ``--dataset`` specs, loading, ``--limit``'s stratified subset
* :mod:`.cache`       atomic writes, cache keys (mesh fingerprint, method, parameters, code version)
* :mod:`.forms`       the form stage: (mesh, method) tasks on the driver, local processes or Dask
* :mod:`.frameworks`  the retrieval stage: one cached matrix a (framework, method, codebook seed)
* :mod:`.tables`      Tables 1-7 as Markdown, CSV and JSON
* :mod:`.paper`       the paper's own figures, as data
* :mod:`.index`       ``index.md``
* :mod:`.plugins`     ``--plugin``: user methods registered with ``canonforms.canon.registry.register``
* :mod:`.cli`         argument parsing and the run
* :mod:`.figures`     the gallery (Fig. 6), precision-recall and timing plots
"""

from .cli import main, parse_args

__all__ = ["main", "parse_args"]
