"""The canonical-form methods; importing this package registers them.

One module a method family; each adds its rows to ``canonforms.canon.METHODS``
with ``@register``.  Keep the import order = the paper's table order.
"""

from . import original  # noqa: F401  (registers "original")
from . import geodesic_mds  # noqa: F401  (registers the MDS rows: classic, fast, LS, non-metric, accelerated)
from . import spectral  # noqa: F401  (registers "gps")
