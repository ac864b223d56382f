"""The canonical-form methods; importing this package registers them.

One module a method family; each adds its rows to ``canonforms.canon.METHODS``
with ``@register``.  After the imports the registry is put in the order of
the paper's tables (Pickup et al. 2018), so benchmarks list rows as the
paper does.
"""

from ..registry import METHODS
from . import original  # noqa: F401  (registers "original")
from . import geodesic_mds  # noqa: F401  (registers the MDS rows: classic, fast, LS, non-metric, accelerated)
from . import constrained_mds  # noqa: F401  (registers "constrained_mds")
from . import spectral  # noqa: F401  (registers "gps")
from . import euclidean  # noqa: F401  (registers "euclidean_random", "euclidean_normalised")
from . import skeleton  # noqa: F401  (registers "skeleton")
from . import lian  # noqa: F401  (registers "lian")
from . import yusuf  # noqa: F401  (registers "yusuf")
from . import liu  # noqa: F401  (registers "liu")

#: the rows of the paper's tables, in its order
PAPER_ORDER = (
    "original", "classic_mds", "fast_mds", "nonmetric_mds", "ls_mds", "constrained_mds",
    "accelerated_mds_10", "accelerated_mds_20", "gps", "euclidean_random", "euclidean_normalised",
    "skeleton", "lian", "yusuf", "liu",
)

_rank = {name: i for i, name in enumerate(PAPER_ORDER)}
_ordered = sorted(METHODS.items(), key=lambda kv: _rank.get(kv[0], len(_rank)))
METHODS.clear()
METHODS.update(_ordered)
