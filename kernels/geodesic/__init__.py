"""Geodesic propagation on triangle meshes: Warp kernels, their OpenCL twin and the launchers.

Data: a triangle mesh ``V (n, 3) float64``, ``F (m, 3) int64`` and a batch of
source groups; result: a ``(batch, n)`` block of distances (each row the
distance to the nearest vertex of that row's source group), float32 in the
kernels, ``BIG = 1e30`` for "not reached" (``inf`` after the output kernel).

The package, by job:

:mod:`.topology`
    the one packed per-corner layout, in Morton vertex order (host, once a mesh);
:mod:`.update`
    the one local update (Novotni & Klein's point-source update) and the heap helpers;
:mod:`.march`
    ``march``: a label-correcting heap march a row (Warp CPU, OpenCL twin);
:mod:`.sweep`
    ``sweep`` and ``lanes``: Fu, Kirby & Whitaker's block fast iterative method
    with Delta-stepping thresholds (GPU);
:mod:`.fps`
    farthest-point sampling kept on the device;
:mod:`.output`
    caller-order output, ``BIG`` -> ``inf``, host copies;
:mod:`.propagator`
    :class:`Propagator`, which picks the schedule a batch runs;
:mod:`.tuning`
    :class:`GeodesicTuning`, the frozen settings of how the schedules run.

Every schedule iterates the update to the same fixed point (a value changes
only if it drops by more than ``rtol`` relative); ``march`` is deterministic
and bit-equal between Warp and OpenCL, ``sweep``/``lanes`` on a GPU agree with
it to ``rtol``-sized differences. A row whose source group has several
vertices mixes their fronts where they meet, so the point-source update is
only run on one source a row by the API (:mod:`canonforms.canon.geodesics`
marches group members one at a time and takes the minimum); the edge-graph
mode (``tri=0``, exact min-plus) marches a group at once.
"""

from .output import Prefault, propagate, propagate_all_pairs, propagate_all_pairs_tiles, to_host
from .propagator import Propagator
from .sweep import LANE_ROWS
from .topology import BLOCK_VERTICES, GeodesicTopology, build_topology
from .tuning import SCHEDULES, GeodesicTuning
from .update import BIG, TICKS_PER_SWEEP

__all__ = [
    "BIG",
    "BLOCK_VERTICES",
    "LANE_ROWS",
    "SCHEDULES",
    "TICKS_PER_SWEEP",
    "GeodesicTopology",
    "GeodesicTuning",
    "Prefault",
    "Propagator",
    "build_topology",
    "propagate",
    "propagate_all_pairs",
    "propagate_all_pairs_tiles",
    "to_host",
]
