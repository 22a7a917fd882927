"""Run any blackjax-style kernel on many chains: ``vmap`` over chains, ``lax.scan`` over steps; with several
devices the chains are split over them (:mod:`.sharding`)."""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp

from .sharding import shard_axis

__all__ = ["sample_chains"]


def sample_chains(step: Callable, key, states, n_samples: int, thin: int = 1, extract: Callable = lambda s: s.position):
    """Draw ``n_samples`` (every ``thin``-th state) from each chain.

    step(key, state) -> (state, info) for ONE chain (e.g.
    ``lambda k, s: blackjax.rmh(...).step(k, s)``); ``states`` is the batched
    (leading chain axis) initial state.  Returns (final_states, draws) where
    draws has shape (chain, n_samples, ...) and an acceptance-rate array when
    the kernel's info has ``acceptance_rate``/``is_accepted``.
    """
    n_chains = jax.tree_util.tree_leaves(states)[0].shape[0]
    states = shard_axis(states, 0, size=n_chains, what="the chains")  # several devices: chains split over them
    vstep = jax.vmap(step)

    def one_draw(carry, k):
        def inner(c, kk):
            s, acc = c
            s, info = vstep(jax.random.split(kk, n_chains), s)
            a = getattr(info, "acceptance_rate", getattr(info, "is_accepted", jnp.zeros(n_chains)))
            return (s, acc + jnp.asarray(a, jnp.float32)), None

        (s, acc), _ = jax.lax.scan(inner, carry, jax.random.split(k, thin))
        return (s, acc), extract(s)

    (final, acc), draws = jax.lax.scan(
        one_draw, (states, jnp.zeros(n_chains, jnp.float32)), jax.random.split(key, n_samples)
    )
    draws = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 0, 1), draws)
    return final, draws, acc / (n_samples * thin)
