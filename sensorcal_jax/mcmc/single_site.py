"""Single-site (component-wise) Metropolis-Hastings, many chains at once.

The kernel updates one *site* (a small block of coordinates, e.g. one sensor's
(x, y)) at a time and asks the model only for the *local* change of the log
density, ``local_delta(position, site, new_value)``, which a model with sparse
interactions evaluates in O(neighbours of the site) rather than O(N^2).

Layout (a measured deviation from "vmap a single-chain kernel"): positions are
``(n_sites, site_dim, *chains)``, i.e. chains sit in the *trailing* axes.  A
single site of every chain is then one contiguous ``(site_dim, *chains)`` block
and a neighbour gather is a gather of contiguous rows.  On the 2-core CPU this
layout ran the Ch.6 range model 4-5x faster than ``jax.vmap`` over a
single-chain kernel (vmap puts the chain axis first, so every site read is a
strided gather).  Model ``local_delta`` functions are written with broadcasting
over the trailing chain axes, so the same function serves one chain
(``chains == ()``) or thousands; ``jax.vmap`` is still used on top for
independent problems (trials, restarts, grid points).

States and infos are NamedTuples (pytrees), kernels are pure functions, in the
style of ``blackjax.mcmc.random_walk``: :func:`single_site` returns the
``SamplingAlgorithm(init, step)`` pair (``init`` computes the log density,
``step`` is the sweep of :func:`build_sweep`); ``mcmc.runner`` runs it.  Randomness for a sweep is drawn up
front by :func:`sweep_randomness`, so a plain NumPy reference fed with the same
draws must reproduce the chain exactly (see ``tests/test_single_site.py``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .base import Info, State, init, metropolis

Array = jax.Array

__all__ = [
    "SingleSiteState",
    "SweepInfo",
    "SweepRandomness",
    "sweep_randomness",
    "gaussian_site_proposal",
    "random_walk_move",
    "SiteProposal",
    "build_sweep",
    "init",
    "SamplingAlgorithm",
    "single_site",
]


#: The core's state (``base.State``): position (n_sites, site_dim, *chains), logdensity (*chains,).
SingleSiteState = State

#: A sweep's info is the core's ``base.Info``: accepted / proposed ``(n_moves, n_sites, *chains)`` per move
#: type and site (``n_moves == 1`` for a plain random walk); candidates and extra are ``None``.
SweepInfo = Info


class SweepRandomness(NamedTuple):
    """All random numbers one sweep consumes (exposed for reference kernels)."""

    site: Array  # (n_steps,) int32, the site updated at each step
    noise: Array  # (n_steps, site_dim, *chains) standard normal
    aux: Array  # (n_steps, n_aux, *chains) U(0, 1) for the proposal's discrete choices
    log_u: Array  # (n_steps, *chains) log of U(0, 1)


class SiteProposal(NamedTuple):
    """A single-site proposal.

    fn(position, site, current, noise, aux, scale, coord_mask) -> (new, log_hastings, move)
      current/noise: (site_dim, *chains); aux: (n_aux, *chains) uniforms;
      scale: (*chains,); move: (*chains,) int in [0, n_moves), the move type used.
    n_shared_aux: the first n_shared_aux rows of aux are the same for every chain at a
      step (drawn once per step), like the site order.  A proposal whose move type is
      drawn from a shared row can branch with ``lax.switch`` and compute only the move
      it makes.  Every chain is still a valid Metropolis chain (the move type is drawn
      independently of its state); chains share the schedule of move types as they
      share the schedule of sites.
    """

    fn: Callable
    n_aux: int = 0
    n_moves: int = 1
    n_shared_aux: int = 0


class SamplingAlgorithm(NamedTuple):
    """A kernel as an ``(init, step)`` pair (blackjax style).

    init(position) -> state; step(key, state, *args) -> (state, info).
    """

    init: Callable
    step: Callable


def sweep_randomness(
    key: Array,
    sites: Array,
    site_dim: int,
    chain_shape: tuple,
    order: str,
    dtype=jnp.float32,
    n_aux: int = 0,
    n_shared_aux: int = 0,
) -> SweepRandomness:
    """Draw the visiting order and the noise for one sweep of ``len(sites)`` steps.

    order="systematic": every site in ``sites`` once, in the given order.
    order="random": ``len(sites)`` sites drawn uniformly with replacement (the
    thesis' "choose a single sensor uniformly at random").
    order="shuffle": every site once, in a random order (Ch.7 §3.1's "iterated rounds of
    random selection without replacement": a sweep is one round).
    """
    sites = jnp.asarray(sites, dtype=jnp.int32)
    n_steps = sites.shape[0]
    k_order, k_noise, k_u, k_aux = jax.random.split(key, 4)
    if order == "systematic":
        site = sites
    elif order == "random":
        site = sites[jax.random.randint(k_order, (n_steps,), 0, n_steps)]
    elif order == "shuffle":
        site = jax.random.permutation(k_order, sites)
    else:
        raise ValueError(f"order must be 'systematic', 'random' or 'shuffle', got {order!r}")
    noise = jax.random.normal(k_noise, (n_steps, site_dim) + tuple(chain_shape), dtype)
    u = jax.random.uniform(k_u, (n_steps,) + tuple(chain_shape), dtype, minval=1e-38, maxval=1.0)
    aux = jax.random.uniform(k_aux, (n_steps, n_aux) + tuple(chain_shape), dtype)
    if n_shared_aux:
        shared = jax.random.uniform(jax.random.fold_in(k_aux, 1), (n_steps, n_shared_aux), dtype)
        shared = jnp.broadcast_to(
            shared.reshape(shared.shape + (1,) * len(chain_shape)), (n_steps, n_shared_aux) + tuple(chain_shape)
        )
        aux = aux.at[:, :n_shared_aux].set(shared)
    return SweepRandomness(site, noise, aux, jnp.log(u))


def random_walk_move(current: Array, noise: Array, scale: Array, coord_mask: Array) -> Array:
    """x' = x + scale * mask * eps (symmetric)."""
    cm = coord_mask.reshape(coord_mask.shape + (1,) * (current.ndim - 1))
    return current + scale * cm * noise


def _gaussian_fn(position, site, current, noise, aux, scale, coord_mask):
    z = jnp.zeros(current.shape[1:], current.dtype)
    return random_walk_move(current, noise, scale, coord_mask), z, z.astype(jnp.int32)


#: Symmetric Gaussian random walk on one site.
gaussian_site_proposal = SiteProposal(_gaussian_fn, n_aux=0, n_moves=1)


ORDERS = ("systematic", "random", "shuffle")


def build_sweep(
    local_delta: Callable[[Array, Array, Array], Array] | None,
    order: str = "systematic",
    proposal: SiteProposal = gaussian_site_proposal,
    unroll: int = 1,
    logdensity_fn: Callable[[Array], Array] | None = None,
):
    """Build ``sweep(key, state, scales, sites, coord_mask) -> (state, SweepInfo)``.

    local_delta(position, site, new_value) -> (*chains,): log pi(x with site
        replaced by new_value) - log pi(x); -inf rejects.
    scales: (n_sites, *chains) or (n_sites,) proposal scale per site.
    sites: (n_steps,) int array of the sites a sweep visits (fixed sites are
        simply not listed).
    coord_mask: (n_sites, site_dim) 0/1, which coordinates of a site may move
        (e.g. a frame-fixing node that may only slide along the x axis).
    local_delta=None: the delta is ``logdensity_fn(proposed position) - running log density``
        and an accepted step stores the proposed position's full log density (no drift).  For
        a model whose every site touches most terms (Ch.7's odometry increments move every
        later pose), where a local term would cost as much as the whole density.
    """
    if order not in ORDERS:
        raise ValueError(f"order must be one of {ORDERS}, got {order!r}")
    if local_delta is None:
        if logdensity_fn is None:
            raise ValueError("build_sweep needs local_delta or logdensity_fn")

    def sweep(key, state: SingleSiteState, scales, sites, coord_mask=None):
        position = state.position
        n_sites, site_dim = position.shape[:2]
        chain_shape = position.shape[2:]
        if coord_mask is None:
            coord_mask = jnp.ones((n_sites, site_dim), position.dtype)
        scales = jnp.asarray(scales, position.dtype)
        if scales.ndim == 1:  # one scale per site, shared by all chains
            scales = scales.reshape((n_sites,) + (1,) * len(chain_shape))
        scales = jnp.broadcast_to(scales, (n_sites,) + tuple(chain_shape))
        rnd = sweep_randomness(
            key, sites, site_dim, chain_shape, order, position.dtype, proposal.n_aux, proposal.n_shared_aux
        )
        n_moves = proposal.n_moves

        def step(carry, inp):
            pos, logd, acc, prop = carry
            i, eps, aux, log_u = inp
            cur = pos[i]
            new, log_h, move = proposal.fn(pos, i, cur, eps, aux, scales[i], coord_mask[i])
            if local_delta is None:
                proposed = pos.at[i].set(new)
                new_logd = logdensity_fn(proposed)
                delta = new_logd - logd
            else:
                delta = local_delta(pos, i, new)
            value, accept = metropolis(log_u, delta, new, cur, log_h)
            pos = pos.at[i].set(value)
            if local_delta is None:
                logd = jnp.where(accept, new_logd, logd)
            else:
                logd = logd + jnp.where(accept, delta, 0.0)
            if n_moves == 1:
                acc = acc.at[0, i].add(accept.astype(acc.dtype))
                prop = prop.at[0, i].add(1.0)
            else:
                onehot = (jnp.arange(n_moves).reshape((-1,) + (1,) * move.ndim) == move).astype(acc.dtype)
                acc = acc.at[:, i].add(onehot * accept.astype(acc.dtype))
                prop = prop.at[:, i].add(onehot)
            return (pos, logd, acc, prop), None

        z = jnp.zeros((n_moves, n_sites) + tuple(chain_shape), position.dtype)
        (pos, logd, acc, prop), _ = jax.lax.scan(
            step,
            (position, state.logdensity, z, z),
            (rnd.site, rnd.noise, rnd.aux, rnd.log_u),
            unroll=unroll,
        )
        return SingleSiteState(pos, logd), SweepInfo(acc, prop)

    return sweep


def single_site(
    local_delta: Callable[[Array, Array, Array], Array] | None,
    logdensity_fn: Callable[[Array], Array],
    order: str = "systematic",
    proposal: SiteProposal = gaussian_site_proposal,
    unroll: int = 1,
) -> SamplingAlgorithm:
    """Single-site Metropolis-Hastings as ``SamplingAlgorithm(init, step)``.

    init(position) -> SingleSiteState with ``logdensity_fn(position)``;
    step = :func:`build_sweep` ``(key, state, scales, sites, coord_mask=None) -> (state, SweepInfo)``.
    ``local_delta`` must be the change of ``logdensity_fn`` (the state's log density is kept
    as the running sum of accepted deltas); ``None`` evaluates ``logdensity_fn`` at each proposal.
    """
    step = build_sweep(local_delta, order=order, proposal=proposal, unroll=unroll, logdensity_fn=logdensity_fn)
    return SamplingAlgorithm(lambda position: init(position, logdensity_fn), step)
