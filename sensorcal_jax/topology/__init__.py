"""Topology inference from non-discriminating detections (thesis Ch.3), Level One.

    from sensorcal_jax.topology import MCEMSettings, infer_topology
    res = infer_topology("events.csv", n_agents=4, ln_ssl=-10.0, settings=MCEMSettings(K=20), seed=0)
    res.summary(); res.plot(); res.graph        # networkx DiGraph
    res.save("out"); TopologyResult.load("out")

- ``sensorcal_jax.models.ownership``: p(L, O | theta), its NumPy oracle, local deltas;
- ``sampler``: the vectorised E-step (blocked parallel Observation Exchange Metropolis);
- ``reference``: the thesis' plain NumPy sampler and the sequential reference of a blocked step;
- ``mstep``: closed-form M-step; ``em``: the MCEM loop (``infer_topology_batch``: several ln SSL at one N
  as one vectorised run); ``metrics``: §4.1 errors;
- ``level2``: Level Two (§3), Q_simp over a grid of agent counts and ln(SSL);
- ``baselines``: Ellis, Makris & Black delay histograms; Martin-Pryer-Zanetti estimator;
- Ch.4, the order of detections alone: the package ``ordering`` (``cover``: windows, greedy / exact set
  cover, tally; ``nico``: NICO's co-occurrence EM; ``infer.order_topology``: one N or the search over N;
  ``result.OrderingResult``: its ``initial_A()`` warm-starts ``infer_topology``).
"""

from .baselines import ellis_topology, mpz_transition_matrix
from .em import MCEMSettings, as_events, infer_topology, infer_topology_batch
from .level2 import Level2Result, level_two, q_simp
from .metrics import THRESHOLD, delay_error, edge_rhat, err_a, hamming_error_per_edge, topology_metrics
from .ordering import OrderingResult, order_topology
from .result import SOURCE_SINK, TopologyResult

__all__ = [
    "MCEMSettings",
    "infer_topology",
    "infer_topology_batch",
    "as_events",
    "TopologyResult",
    "SOURCE_SINK",
    "THRESHOLD",
    "edge_rhat",
    "hamming_error_per_edge",
    "err_a",
    "delay_error",
    "topology_metrics",
    "ellis_topology",
    "mpz_transition_matrix",
    "level_two",
    "q_simp",
    "Level2Result",
    "order_topology",
    "OrderingResult",
]
