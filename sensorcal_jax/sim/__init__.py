"""Simulators: range and RSS networks (Ch.6), agent traffic (Ch.3), planar graph worlds (Ch.3, Ch.5).

Submodules load on first use, so the JAX-free ones (``planar_graphs``,
``traffic``) stay JAX-free: ``from sensorcal_jax.sim.planar_graphs import
random_planar_graph`` does not import JAX.
"""

import importlib

__all__ = [
    "simulate_range_network",
    "simulate_rss_network",
    "sample_rss",
    "random_planar_graph",
    "simulate_traffic",
    "graph_from_undirected",
]

_WHERE = {
    "simulate_range_network": "range_network",
    "simulate_rss_network": "rss_network",
    "sample_rss": "rss_network",
    "random_planar_graph": "planar_graphs",
    "simulate_traffic": "traffic",
    "graph_from_undirected": "traffic",
    "simulate_robot": "robot",
    "simulate_robot_with_world": "robot",
}


def __getattr__(name):
    if name in _WHERE:
        return getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
    if name in ("range_network", "rss_network", "planar_graphs", "traffic", "robot"):
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
