"""Ch.4: topology from the order of detections alone.

    from sensorcal_jax.topology.ordering import order_topology
    r = order_topology("events.csv")              # N searched; a time,sensor or sensor-only CSV
    r.summary(); r.plot(); r.graph

- ``cover``: sliding windows, candidate lists, tally, greedy / exact set cover;
- ``nico``: NICO's co-occurrence EM (Rabbat, Figueiredo & Nowak 2008) on the same windows;
- ``infer``: ``order_topology`` (one N, or the search over N);
- ``result``: ``OrderingResult`` (its ``initial_A()`` warm-starts ``topology.infer_topology``);
- ``warm_start``: what the ordering start saves the Ch.3 MCEM (delays of the inferred edges, paired runs);
- ``reference``: plain-Python references of the ``cover`` kernels (tests).
"""

from ..._deprecated import moved_attribute
from .infer import order_topology
from .result import OrderingResult

__all__ = ["order_topology", "OrderingResult"]


def __getattr__(name):
    """The other names of the module this package was (``ordering.py``), with a DeprecationWarning, for one release."""
    return moved_attribute(__name__, name)
