"""Topological mapping with weak sensory data (thesis Ch.5).

A robot in an embedded graph world senses only the degree of its vertex and
orders the edges there cyclically relative to the edge it arrived by.  From
its trace it infers the map: an exploration tree of consistent partial
embedded graphs, searched with the heuristic weighted (beam) search, the
Dudek size-threshold baseline, or the off-line doubling of N.

    from sensorcal_jax.exploration import infer_map, random_world
    world = random_world(10, edge_ratio=1.4, seed=0)
    res = infer_map(world, strategy="lbe", p=0.99, n=100, seed=0)
    res.solved, res.true_rank, res.summary(); res.plot("top.png"); res.to_json("hypotheses.json")

Modules: ``world`` (EmbeddedGraph, delta, validation, world.json),
``strategies`` (BFT, BFET, LBE, the walk), ``hypotheses`` (models and their
expansion), ``search`` (beam, DST, unbounded, doubling), ``isomorphism``
(canonical codes of rotation systems), ``result`` (MappingResult, ``infer_map``, the
experiments' figures), ``trials`` (one trial of each Ch.5 experiment, table rows).
Plain Python / NumPy; no JAX.
"""

from . import result, trials
from .hypotheses import Model, build_model, candidates, expand, initial_model, materialize, model_key, replays
from .isomorphism import WorldMatcher, canonical_form, dart_digraph, is_isomorphic, rooted_code
from .result import *  # noqa: F403  (its __all__: the names are written once, there)
from .search import METHODS, SearchResult, beam_search, doubling_search, dst_search, run_search, unbounded_search
from .strategies import BFET, BFT, LBE, STRATEGIES, Exploration, explore, make_strategy, strategy_label
from .world import EmbeddedGraph, load_world, random_world, save_world, world_from_arrays

__all__ = [
    "EmbeddedGraph",
    "load_world",
    "save_world",
    "world_from_arrays",
    "random_world",
    "BFT",
    "BFET",
    "LBE",
    "STRATEGIES",
    "make_strategy",
    "strategy_label",
    "explore",
    "Exploration",
    "Model",
    "initial_model",
    "candidates",
    "materialize",
    "expand",
    "replays",
    "model_key",
    "build_model",
    "METHODS",
    "SearchResult",
    "beam_search",
    "dst_search",
    "unbounded_search",
    "doubling_search",
    "run_search",
    "rooted_code",
    "canonical_form",
    "is_isomorphic",
    "WorldMatcher",
    "dart_digraph",
    *result.__all__,
    "trials",
]
