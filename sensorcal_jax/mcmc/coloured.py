"""Coloured (chromatic) Metropolis-within-Gibbs: a whole colour class of sites per step.

Sites that share no factor of the log density are conditionally independent given
the rest.  Colour the model's interaction graph (two sites adjacent when some term
of the density reads both, or when a site's *proposal* reads the other's position)
so that no two sites of a class are adjacent: then, given the sites outside a
class, the class's sites are independent, and updating all of them at once, each
with its own Metropolis-Hastings accept/reject, is exactly the same transition as
updating them one after another in any order.  A sweep is (number of colours)
vectorised steps instead of N sequential ones; the chain is the systematic-scan
single-site chain of :mod:`sensorcal_jax.mcmc.single_site` with the sites visited
class by class (``tests/test_coloured.py`` replays it with a plain NumPy loop over
the sites, fed the same random numbers).

The proposal machinery is single_site's (:class:`~sensorcal_jax.mcmc.single_site.SiteProposal`,
per-site scales, ``coord_mask``); ``proposal.fn`` and ``local_delta`` are
``jax.vmap``-ed over the sites of a class, the position shared.  Layout as in
single_site: positions ``(n_sites, site_dim, *chains)``, chains in the trailing axes.

Classes are a padded ``(n_colours, max_size)`` int32 table (:func:`colour_classes`):
padding slots hold ``n_sites`` (one past the last site), whose proposals are never accepted,
so a padded class costs its width but changes nothing.  Pad the
table further (:func:`pad_classes`) to stack problems with different colourings
and ``jax.vmap`` over them.

Randomness of a sweep is drawn up front by :func:`coloured_randomness`: the colour
order (fixed, or a random permutation of the classes each sweep), and per slot the
normal noise, the proposal's uniforms and log U.  The proposal's shared rows
(``n_shared_aux``) are shared by every chain and every site of a colour step (single_site
shares them by the chains of a step): a mixture's move type is drawn once per class, so a
:class:`BranchProposal` runs one branch per step.  Each site's update is still a Metropolis-
Hastings step for its own conditional (the move type is drawn independently of the state).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import networkx as nx
import numpy as np

from .base import metropolis
from .single_site import SamplingAlgorithm, SingleSiteState, SiteProposal, SweepInfo, gaussian_site_proposal, init

Array = jax.Array

__all__ = [
    "BranchProposal",
    "site_proposal",
    "colour_classes",
    "pad_classes",
    "check_colouring",
    "interaction_graph",
    "ColouredRandomness",
    "coloured_randomness",
    "build_coloured_sweep",
    "coloured",
    "COLOUR_ORDERS",
]

COLOUR_ORDERS = ("systematic", "shuffle")


class BranchProposal(NamedTuple):
    """A mixture of moves whose type is drawn from the shared uniforms (the same for every chain).

    select(shared) -> int32 scalar, the branch, from ``shared`` (n_shared_aux,) uniforms;
    branches[k](position, site, current, noise, aux, scale, coord_mask) -> (new, log_hastings, move),
    as ``SiteProposal.fn`` (a branch falls back to another move where its own is impossible for
    the site, and says so in ``move``).  In the coloured sweep the shared uniforms are drawn once
    per colour step, so the whole class makes one branch and ``lax.switch`` runs only that one,
    vmapped over the sites (a per-site switch under vmap computes every branch: 4x slower for
    the ring mixture).  :func:`site_proposal` is the same mixture as a single-site ``SiteProposal``.
    """

    select: Callable
    branches: tuple
    n_aux: int
    n_moves: int
    n_shared_aux: int


def site_proposal(bp: BranchProposal) -> SiteProposal:
    """The mixture as a ``SiteProposal`` (for ``single_site.build_sweep``); one chain or many."""
    if bp.n_shared_aux < 1:
        raise ValueError("a BranchProposal draws its branch from n_shared_aux >= 1 shared uniforms")

    def fn(position, i, cur, noise, aux, scale, coord_mask):
        if cur.ndim == 1:  # a single chain: add a chain axis of 1
            new, lh, mv = fn(
                position[..., None], i, cur[:, None], noise[:, None], aux[:, None], jnp.reshape(scale, (1,)), coord_mask
            )
            return new[:, 0], lh[0], mv[0]
        b = bp.select(aux[: bp.n_shared_aux].reshape(bp.n_shared_aux, -1)[:, 0])
        return jax.lax.switch(b, bp.branches, position, i, cur, noise, aux, scale, coord_mask)

    return SiteProposal(fn, n_aux=bp.n_aux, n_moves=bp.n_moves, n_shared_aux=bp.n_shared_aux)


def interaction_graph(neighbours, n_sites: int | None = None):
    """A networkx Graph from a ``(N, K)`` neighbour table or a Graph (an edge list: ``nx.Graph(edges)``).

    Table: row i lists i's neighbours; entries equal to i (padding, as in ``RangeData.nbr``)
    or negative are ignored.  The graph is made symmetric (an edge either way counts).
    """
    if isinstance(neighbours, nx.Graph):
        g = nx.Graph(neighbours)
        if n_sites is not None:
            g.add_nodes_from(range(n_sites))
        return g
    a = np.asarray(neighbours)
    if a.ndim != 2 or not np.issubdtype(a.dtype, np.integer):
        raise ValueError(
            f"neighbours must be an integer (N, K) neighbour table or a networkx Graph; "
            f"got dtype {a.dtype} shape {a.shape}"
        )
    if a.size and a.max() >= a.shape[0]:
        raise ValueError(f"neighbour table of {a.shape[0]} rows names node {int(a.max())}")
    g = nx.Graph()
    g.add_nodes_from(range(a.shape[0] if n_sites is None else n_sites))
    rows = np.repeat(np.arange(a.shape[0]), a.shape[1])
    cols = a.reshape(-1)
    keep = (cols >= 0) & (cols != rows)
    g.add_edges_from(zip(rows[keep].tolist(), cols[keep].tolist()))
    return g


def colour_classes(graph, sites=None, strategy: str = "largest_first", n_sites: int | None = None) -> np.ndarray:
    """Greedy colouring (networkx ``greedy_color``) of ``sites`` in the interaction graph.

    graph: a networkx Graph, or a ``(N, K)`` neighbour table (see :func:`interaction_graph`).
    sites: the sites a sweep updates (default: every node); other nodes are not coloured
    (they never move, so they cannot conflict).  Returns ``(n_colours, max_size)`` int32,
    each row one class in increasing site order, padded with ``n_sites`` (the pad value;
    default the number of rows of the table / nodes of the graph).
    """
    g = interaction_graph(graph, n_sites)
    n = g.number_of_nodes() if n_sites is None else n_sites
    nodes = list(range(n)) if sites is None else [int(s) for s in np.asarray(sites).reshape(-1)]
    if len(set(nodes)) != len(nodes):
        raise ValueError("colour_classes: sites must be distinct")
    if nodes and (min(nodes) < 0 or max(nodes) >= n):
        raise ValueError(f"colour_classes: sites must lie in [0, {n}), got {min(nodes)}..{max(nodes)}")
    colour = nx.greedy_color(g.subgraph(nodes), strategy=strategy) if nodes else {}
    n_col = max(colour.values()) + 1 if colour else 0
    members = [sorted(s for s, c in colour.items() if c == k) for k in range(n_col)]
    width = max([len(m) for m in members] + [1])
    out = np.full((max(n_col, 1), width), n, np.int32)
    for k, m in enumerate(members):
        out[k, : len(m)] = m
    return out


def pad_classes(classes: np.ndarray, n_colours: int, width: int, pad: int) -> np.ndarray:
    """A class table padded to ``(n_colours, width)`` with ``pad`` (to stack several problems)."""
    classes = np.asarray(classes)
    if classes.shape[0] > n_colours or classes.shape[1] > width:
        raise ValueError(f"pad_classes: table {classes.shape} larger than ({n_colours}, {width})")
    out = np.full((n_colours, width), pad, np.int32)
    out[: classes.shape[0], : classes.shape[1]] = classes
    return out


def check_colouring(graph, classes: np.ndarray, n_sites: int) -> None:
    """Raise ValueError if two neighbours share a class or a site appears twice."""
    g = interaction_graph(graph, n_sites)
    seen = {}
    for k, row in enumerate(np.asarray(classes)):
        for s in row[row < n_sites]:
            s = int(s)
            if s in seen:
                raise ValueError(f"site {s} in classes {seen[s]} and {k}")
            seen[s] = k
    for u, v in g.edges():
        if u in seen and v in seen and seen[u] == seen[v]:
            raise ValueError(f"neighbours {u} and {v} share colour class {seen[u]}")


class ColouredRandomness(NamedTuple):
    """All random numbers one coloured sweep consumes (exposed for reference kernels)."""

    colour: Array  # (n_colours,) int32, the class updated at each step
    noise: Array  # (n_colours, width, site_dim, *chains) standard normal, per slot of the class table
    aux: Array  # (n_colours, width, n_aux, *chains) U(0, 1)
    log_u: Array  # (n_colours, width, *chains) log U(0, 1)


def coloured_randomness(
    key, classes_shape, site_dim, chain_shape, order="systematic", dtype=jnp.float32, n_aux=0, n_shared_aux=0
) -> ColouredRandomness:
    """Draw the colour order and the noise of one sweep; slot (c, s) belongs to ``classes[c, s]``."""
    n_col, width = classes_shape
    k_order, k_noise, k_u, k_aux = jax.random.split(key, 4)
    if order == "systematic":
        colour = jnp.arange(n_col, dtype=jnp.int32)
    elif order == "shuffle":
        colour = jax.random.permutation(k_order, n_col).astype(jnp.int32)
    else:
        raise ValueError(f"colour order must be one of {COLOUR_ORDERS}, got {order!r}")
    cs = tuple(chain_shape)
    noise = jax.random.normal(k_noise, (n_col, width, site_dim) + cs, dtype)
    u = jax.random.uniform(k_u, (n_col, width) + cs, dtype, minval=1e-38, maxval=1.0)
    aux = jax.random.uniform(k_aux, (n_col, width, n_aux) + cs, dtype)
    if n_shared_aux:  # one value per colour step: shared by the class's sites and by the chains
        shared = jax.random.uniform(jax.random.fold_in(k_aux, 1), (n_col, 1, n_shared_aux), dtype)
        shared = jnp.broadcast_to(shared.reshape(shared.shape + (1,) * len(cs)), (n_col, width, n_shared_aux) + cs)
        aux = aux.at[:, :, :n_shared_aux].set(shared)
    return ColouredRandomness(colour, noise, aux, jnp.log(u))


def build_coloured_sweep(
    local_delta: Callable,
    order: str = "systematic",
    proposal: SiteProposal | BranchProposal = gaussian_site_proposal,
    unroll: int = 1,
):
    """Build ``sweep(key, state, scales, classes, coord_mask) -> (state, SweepInfo)``.

    local_delta(position, site, new_value) -> (*chains,), as for single_site.build_sweep; it
    and ``proposal.fn`` must read only the site's neighbours in the graph that was coloured.
    classes: ``(n_colours, width)`` from :func:`colour_classes` (padding = n_sites).
    scales: (n_sites, *chains) or (n_sites,); coord_mask: (n_sites, site_dim) 0/1.
    """
    if order not in COLOUR_ORDERS:
        raise ValueError(f"order must be one of {COLOUR_ORDERS}, got {order!r}")
    branched = isinstance(proposal, BranchProposal)
    if branched and proposal.n_shared_aux < 1:
        raise ValueError("a BranchProposal draws its branch from n_shared_aux >= 1 shared uniforms")
    if local_delta is None:
        raise ValueError("build_coloured_sweep needs a local_delta (the coloured sweep is for sparse models)")

    def sweep(key, state: SingleSiteState, scales, classes, coord_mask=None):
        position = state.position
        n_sites, site_dim = position.shape[:2]
        chain_shape = tuple(position.shape[2:])
        if coord_mask is None:
            coord_mask = jnp.ones((n_sites, site_dim), position.dtype)
        scales = jnp.asarray(scales, position.dtype)
        if scales.ndim == 1:
            scales = scales.reshape((n_sites,) + (1,) * len(chain_shape))
        scales = jnp.broadcast_to(scales, (n_sites,) + chain_shape)
        classes = jnp.asarray(classes, jnp.int32)
        rnd = coloured_randomness(
            key, classes.shape, site_dim, chain_shape, order, position.dtype, proposal.n_aux, proposal.n_shared_aux
        )
        n_moves = proposal.n_moves

        def one_site(fn, pos, i, eps, aux, log_u):
            ic = jnp.minimum(i, n_sites - 1)  # padding slot: computed on the last site, never accepted
            cur = pos[ic]
            new, log_h, move = fn(pos, ic, cur, eps, aux, scales[ic], coord_mask[ic])
            delta = local_delta(pos, ic, new)
            value, accept = metropolis(log_u, delta, new, cur, log_h, valid=i < n_sites)
            return value, jnp.where(accept, delta, 0.0), accept, move

        fns = proposal.branches if branched else (proposal.fn,)
        vsites = [jax.vmap(functools.partial(one_site, f), in_axes=(None, 0, 0, 0, 0)) for f in fns]
        bshape = (-1,) + (1,) * (1 + len(chain_shape))

        def step(carry, c):
            pos, logd, acc, prop = carry
            idx = classes[c]
            args = (pos, idx, rnd.noise[c], rnd.aux[c], rnd.log_u[c])
            if branched:  # one branch for the class (the shared uniforms of slot 0, chain 0)
                b = proposal.select(rnd.aux[c, 0, : proposal.n_shared_aux].reshape(proposal.n_shared_aux, -1)[:, 0])
                out, d, accept, move = jax.lax.switch(b, vsites, *args)
            else:
                out, d, accept, move = vsites[0](*args)
            # padding slots write slot 0's result to slot 0's site (duplicates of one value: a plain
            # in-place scatter; XLA's mode="drop" scatter ran ~3x slower on CPU).  In an empty class
            # slot 0 is padding itself and writes the unchanged last site.
            real = idx < n_sites
            tgt = jnp.where(real, idx, jnp.minimum(idx[0], n_sites - 1))
            out = jnp.where(real.reshape(bshape), out, out[0][None])
            pos = pos.at[tgt].set(out)
            logd = logd + jnp.sum(d, axis=0)
            realc = real.astype(acc.dtype).reshape((-1,) + (1,) * len(chain_shape))
            if n_moves == 1:
                acc = acc.at[0, tgt].add(accept.astype(acc.dtype))
                prop = prop.at[0, tgt].add(jnp.broadcast_to(realc, accept.shape))
            else:
                onehot = jnp.arange(n_moves).reshape((-1, 1) + (1,) * len(chain_shape)) == move[None]
                onehot = onehot.astype(acc.dtype)
                acc = acc.at[:, tgt].add(onehot * accept.astype(acc.dtype)[None])
                prop = prop.at[:, tgt].add(onehot * realc[None])
            return (pos, logd, acc, prop), None

        z = jnp.zeros((n_moves, n_sites) + chain_shape, position.dtype)
        (pos, logd, acc, prop), _ = jax.lax.scan(step, (position, state.logdensity, z, z), rnd.colour, unroll=unroll)
        return SingleSiteState(pos, logd), SweepInfo(acc, prop)

    return sweep


def coloured(
    local_delta: Callable,
    logdensity_fn: Callable,
    order: str = "systematic",
    proposal: SiteProposal | BranchProposal = gaussian_site_proposal,
    unroll: int = 1,
) -> SamplingAlgorithm:
    """Coloured Metropolis-within-Gibbs as ``SamplingAlgorithm(init, step)``.

    step = :func:`build_coloured_sweep` ``(key, state, scales, classes, coord_mask=None)``.
    """
    step = build_coloured_sweep(local_delta, order=order, proposal=proposal, unroll=unroll)
    return SamplingAlgorithm(lambda position: init(position, logdensity_fn), step)
