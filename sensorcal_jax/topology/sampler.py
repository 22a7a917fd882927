"""E-step: Metropolis over the ownership vector with the Observation Exchange Proposal (Ch.3 §2.2), in JAX.

The proposal is the thesis': pick an observation k, propose moving it from its
agent y to an agent x drawn uniformly from the other N - 1, accept with
min(1, exp(delta)) where delta is the six-edge local change of Eq. 3.2
(``sensorcal_jax.models.ownership.move_delta``).

Vectorisation: *blocked parallel updates*
-----------------------------------------
A step picks a state-independent candidate set C = {o, o + s, o + 2s, ...}
(stride s, offset o).  Consecutive candidates c_i < c_{i+1} leave a *gap* of
s - 1 non-candidate observations between them.  Candidate c_i is *updatable*
when every agent owns at least one observation in its left gap (not required
for the first candidate) and in its right gap (not required for the last).
Then for every agent a the neighbours p_a(c_i), n_a(c_i) are non-candidates
inside the two gaps, so the local conditional of l_{c_i} depends only on the
non-candidate ownerships l_{-C}; and every edge whose presence depends on
l_{c_i} lies between c_{i-1} and c_{i+1}.  Hence, given l_{-C},

    p(l_C | l_{-C}) = prod_{i updatable} g_i(l_{c_i}; l_{-C}) * h(l_{C \\ U}; l_{-C}),

the updatable set U is a function of l_{-C} (unchanged by the step), and one
Metropolis update of each updatable candidate, all at once, is exactly a
product of conditional Metropolis kernels: it leaves p(L | O, theta)
invariant, and it equals applying the same proposals one after the other in
any order (``reference.numpy_blocked_step`` does exactly that, sequentially,
and ``tests/test_topology_sampler.py`` checks the two agree move for move).
Non-updatable candidates are skipped (not counted as proposals).

A sweep visits the s offsets in random order (every observation is a
candidate once per sweep: the thesis' "each of the observations are tested"),
followed by ``n_single`` single-site steps at uniformly random observations
(the same code with stride >= n: one candidate, always updatable).  The
single-site steps make the chain irreducible even in states where some agent
is too sparse for any gap to contain it (e.g. an agent that owns nothing).

Optional second move (not in the thesis; ``n_swap`` > 0): tail swaps, two
agents exchange everything they own after a cut (``swap_step``), updated at
many cuts at once under the same kind of gap condition.  The thesis' single-
observation moves mix slowly on 8000 observations (from a random start the
chain links ~65% of the true consecutive pairs; with 4 swap steps per sweep
~85%), which biases the delay estimates; the swaps fix most of that.

Layout: owner (n, C), chains in the trailing axis, like ``sensorcal_jax.mcmc``.
Each step costs O(n C) (a bitmask OR over each gap for the presence test,
masked max/min reductions for the two agents involved, all vectorised) and
makes ~n/s proposals; the default stride s = ceil(N ln(20 N)) + 1 makes a gap miss
some agent with probability ~ N exp(-s/N) ~ 5% for agents interleaved at random.

Kernels: ``blocked_step`` / ``swap_step`` take their random numbers explicitly
(for the NumPy replay) and return ``mcmc.moves.MoveInfo`` counts in rows
``EXCHANGE`` / ``SWAP``; ``exchange_kernel`` / ``swap_kernel`` / ``sweep_kernel``
are the ``(key, state) -> (state, info)`` kernels.  ``estep`` runs
``sweep_kernel`` on ``mcmc.runner.burn_in_and_draw``: the burn-in heuristic of
§2.1 (sweeps are discarded until the log likelihood, mean over chains, stops
increasing, i.e. the first sweep t >= min_burnin with mean L(t) <= mean L(t-1),
capped at max_burnin), then K sweeps give K samples per chain.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..mcmc import moves
from ..mcmc.base import metropolis
from ..mcmc.runner import Plateau, burn_in_and_draw
from ..models.ownership import OwnershipData, OwnershipParams, edge_tables, loglik, move_delta, swap_delta

__all__ = [
    "EXCHANGE",
    "SWAP",
    "N_MOVES",
    "default_stride",
    "n_blocks",
    "OwnershipState",
    "SweepRandomness",
    "sweep_randomness",
    "blocked_step",
    "swap_step",
    "exchange_kernel",
    "swap_kernel",
    "sweep",
    "sweep_kernel",
    "EStepResult",
    "estep",
]

#: Move types, the rows of every ``MoveInfo`` of this module: (N_MOVES, C) counts.
EXCHANGE, SWAP = 0, 1
N_MOVES = 2


def default_stride(n_agents: int) -> int:
    """ceil(N ln(20 N)) + 1: a gap of s - 1 random observations misses some agent with probability ~5%."""
    n_agents = int(n_agents)
    return max(2, int(math.ceil(n_agents * math.log(20 * n_agents))) + 1)


def n_blocks(n: int, stride: int) -> int:
    """Blocks of the padded layout (one dummy block in front, one behind)."""
    return (n + 2 * stride - 1) // stride + 2


class OwnershipState(NamedTuple):
    """owner: (n, C) int32 ownership, chains in the trailing axis; logdensity: (C,) log p(L, O | theta)."""

    owner: jax.Array
    logdensity: jax.Array


def _info(move, c, accepted, proposed, candidates):
    """MoveInfo (N_MOVES, C) with the (C,) counts of ``move``; the other row zero."""
    return moves.move_info(
        move, N_MOVES, *(jnp.broadcast_to(jnp.asarray(x, jnp.int32), (c,)) for x in (accepted, proposed, candidates))
    )


def _blocks(owner, offset, s: int):
    """The padded block layout of both blocked moves: (B, r, lb (C, B, s), base (B,)).

    Observation q sits at padded position q + s + r, r = (s - offset) % s; ``lb`` is the padded owner array
    (-1 = padding) reshaped to (C, B, s), so the gap reductions run along the last, contiguous axis; ``base[b]``
    is the observation index of block b's position 0.
    """
    n, c = owner.shape
    B = n_blocks(n, s)
    r = ((s - jnp.asarray(offset, jnp.int32)) % s).astype(jnp.int32)
    lp = jax.lax.dynamic_update_slice(jnp.full((c, B * s), -1, owner.dtype), owner.T, (jnp.int32(0), s + r))
    return B, r, lp.reshape(c, B, s), jnp.arange(B, dtype=jnp.int32) * s - s - r


def blocked_step(
    data: OwnershipData,
    theta: OwnershipParams,
    owner,
    offset,
    u_x,
    log_u,
    *,
    n_agents: int,
    stride: int,
    family: str = "truncnorm",
    check_gaps: bool = True,
):
    """One parallel update of the candidates {offset + i * stride} (see module docstring).

    owner: (n, C) int32; offset: scalar int in [0, stride); u_x, log_u: (B - 2, C)
    with B = n_blocks(n, stride): the uniform choosing the new agent and the log
    uniform of the Metropolis test of the candidate in block b sit in row b - 1.
    Observation q lives at padded position q + stride + r, r = (stride - offset) % stride,
    and the blocks are the rows of the padded array reshaped to (B, stride).
    Returns (owner, MoveInfo) with the counts in row ``EXCHANGE``.

    ``check_gaps=False`` updates every candidate regardless of its gaps (with
    neighbours searched only inside the two gaps): the naive simultaneous
    update, which does NOT leave the target invariant; it exists only so the
    tests can show that the gap check is what makes the scheme exact (it may be a traced bool).
    """
    n, c = owner.shape
    s = int(stride)
    B, r, lb, base = _blocks(owner, offset, s)
    real = (base >= 0) & (base < n)  # (B,) the block's candidate is an observation
    cand = jnp.clip(base, 0, n - 1)

    gap = lb[:, :, 1:]  # (C, B, s-1)
    if n_agents <= 30:
        bits = jnp.where(gap >= 0, jnp.left_shift(jnp.int32(1), jnp.clip(gap, 0, 30)), 0)
        seen = jax.lax.reduce(bits, jnp.int32(0), jax.lax.bitwise_or, (2,))  # (C, B)
        present = seen == (1 << n_agents) - 1
    else:
        agents = jnp.arange(n_agents, dtype=owner.dtype).reshape(-1, 1, 1, 1)
        present = jnp.all(jnp.any(gap[None] == agents, axis=3), axis=0)
    if check_gaps is not True:  # False, or a traced bool (one compiled program for both settings)
        present = present | ~jnp.asarray(check_gaps, bool)

    # candidates of blocks 1..B-2 (blocks 0 and B-1 are padding); left gap = block b-1's, right = block b's
    left_ok = ~real[None, :-2] | present[:, :-2]
    right_ok = ~real[None, 2:] | present[:, 1:-1]
    upd = real[None, 1:-1] & left_ok & right_ok  # (C, B-2)

    y = lb[:, 1:-1, 0]
    yc = jnp.clip(y, 0, n_agents - 1)
    step = jnp.minimum(jnp.floor(u_x.T * (n_agents - 1)).astype(owner.dtype), n_agents - 2)
    x = (yc + 1 + step) % n_agents
    yx = jnp.stack([yc, x])[..., None]  # (2, C, B-2, 1)

    # last position of y and x in the left gap (0 = none), first in the right gap (s = none)
    pos = jnp.arange(1, s, dtype=jnp.int32)
    lpos = jnp.max(jnp.where(gap[None, :, :-2] == yx, pos, 0), axis=-1)  # (2, C, B-2)
    rpos = jnp.min(jnp.where(gap[None, :, 1:-1] == yx, pos, s), axis=-1)
    prev = jnp.where(lpos > 0, base[:-2] + lpos, -1)
    nxt = jnp.where(rpos < s, base[1:-1] + rpos, n)

    k = jnp.broadcast_to(cand[1:-1], y.shape)
    delta = move_delta(data, theta, k, prev[0], nxt[0], prev[1], nxt[1], family)
    accept = metropolis(log_u.T, delta, valid=upd)  # NaN delta never accepts
    new = jnp.where(accept, x, y)
    # write the candidates back (dummy candidates point past the end and are dropped)
    out = owner.at[jnp.where(real[1:-1], base[1:-1], n)].set(new.T, mode="drop")
    return out, _info(EXCHANGE, c, accept.sum(1), upd.sum(1), jnp.broadcast_to(real[None, 1:-1], upd.shape).sum(1))


def swap_step(
    data: OwnershipData,
    theta: OwnershipParams,
    owner,
    offset,
    u_pair,
    log_u,
    *,
    n_agents: int,
    stride: int,
    family: str = "truncnorm",
):
    """Tail swaps at the cuts {offset + i * stride}, all at once (an optional move, not in the thesis).

    At cut c (between observations c - 1 and c) two agents x != y, drawn
    uniformly, propose to exchange every observation from c on (their
    trajectory tails): a symmetric proposal whose log acceptance ratio is
    ``swap_delta`` (only the two edges across the cut change).  Blocks are the
    stride-long segments between cuts; a cut is *updatable* when both adjacent
    segments contain every agent (not required of the first / last segment
    holding observations).  Then the edges across that cut join its two
    segments only, the swaps at different updatable cuts change disjoint
    factors of the target (the relative labelling of adjacent segments), and
    the updatable set is unchanged by any swap (relabelling a whole segment
    keeps the set of agents present): the simultaneous update is exact, like
    ``blocked_step``.  Agents are named in the labelling the step starts from;
    the accepted swaps compose into one relabelling per segment (an
    associative scan of permutations), applied to every observation.

    u_pair: (2, B - 2, C) uniforms choosing (x, y); log_u: (B - 2, C).  Returns (owner, MoveInfo) with the
    counts in row ``SWAP``.
    """
    n, c = owner.shape
    s = int(stride)
    B, r, lb, base = _blocks(owner, offset, s)  # block b holds observations base[b] .. base[b] + s - 1
    total = B * s
    if n_agents <= 30:
        bits = jnp.where(lb >= 0, jnp.left_shift(jnp.int32(1), jnp.clip(lb, 0, 30)), 0)
        present = jax.lax.reduce(bits, jnp.int32(0), jax.lax.bitwise_or, (2,)) == (1 << n_agents) - 1
    else:
        agents = jnp.arange(n_agents, dtype=owner.dtype).reshape(-1, 1, 1, 1)
        present = jnp.all(jnp.any(lb[None] == agents, axis=3), axis=0)
    # cuts at the starts of blocks 1..B-2
    bb = base[1:-1]
    is_cut = (bb >= 1) & (bb <= n - 1)
    first_seg = base[:-2] <= 0  # the segment before the cut holds every observation before it
    last_seg = bb + s >= n  # the segment after the cut holds every observation after it
    upd = is_cut[None] & (first_seg[None] | present[:, :-2]) & (last_seg[None] | present[:, 1:-1])  # (C, B-2)

    x = jnp.minimum(jnp.floor(u_pair[0].T * n_agents).astype(owner.dtype), n_agents - 1)
    step = jnp.minimum(jnp.floor(u_pair[1].T * (n_agents - 1)).astype(owner.dtype), n_agents - 2)
    y = (x + 1 + step) % n_agents
    xy = jnp.stack([x, y])[..., None]  # (2, C, B-2, 1)
    pos1 = jnp.arange(1, s + 1, dtype=jnp.int32)
    lpos = jnp.max(jnp.where(lb[None, :, :-2] == xy, pos1, 0), axis=-1)  # last in the segment before, 1-based
    rpos = jnp.min(jnp.where(lb[None, :, 1:-1] == xy, pos1 - 1, s), axis=-1)  # first in the segment after
    prev = jnp.where(lpos > 0, base[:-2] + lpos - 1, -1)
    nxt = jnp.where(rpos < s, bb + rpos, n)
    delta = swap_delta(data, theta, prev[0], nxt[0], prev[1], nxt[1], family)
    accept = metropolis(log_u.T, delta, valid=upd)

    # per-block transposition (identity unless accepted), prefix-composed along the blocks
    ident = jnp.broadcast_to(jnp.arange(n_agents, dtype=owner.dtype), (B, c, n_agents))
    a_t = accept.T[..., None]  # (B-2, C, 1)
    ar = ident[1:-1]
    tau = jnp.where(
        a_t & (ar == x.T[..., None]), y.T[..., None], jnp.where(a_t & (ar == y.T[..., None]), x.T[..., None], ar)
    )
    tau = jnp.concatenate([ident[:1], tau, ident[-1:]], axis=0)  # (B, C, N)
    sigma = jax.lax.associative_scan(lambda f, g: jnp.take_along_axis(f, g, axis=-1), tau, axis=0)
    relab = jnp.take_along_axis(jnp.transpose(sigma, (1, 0, 2)), jnp.clip(lb, 0, n_agents - 1), axis=-1)
    lb = jnp.where(lb >= 0, relab, lb)
    out = jax.lax.dynamic_slice(lb.reshape(c, total), (jnp.int32(0), s + r), (c, n)).T
    return out, _info(SWAP, c, accept.sum(1), upd.sum(1), jnp.broadcast_to(is_cut[None], upd.shape).sum(1))


class SweepRandomness(NamedTuple):
    """Everything one sweep consumes (exposed so the NumPy reference can replay a sweep)."""

    offsets: jax.Array  # (stride,) a permutation of 0..stride-1
    u_x: jax.Array  # (stride, B-2, C)
    log_u: jax.Array  # (stride, B-2, C)
    sites: jax.Array  # (n_single,) single-site steps
    u_x1: jax.Array  # (n_single, B1-2, C), B1 = n_blocks(n, n)
    log_u1: jax.Array
    swap_offsets: jax.Array  # (n_swap,) offsets of the tail-swap steps (optional move)
    swap_u: jax.Array  # (n_swap, 2, B-2, C)
    swap_log_u: jax.Array  # (n_swap, B-2, C)


def sweep_randomness(key, n: int, n_chains: int, *, stride: int, n_single: int, n_swap: int = 0, dtype=jnp.float32):
    k1, k2, k3, k4, k5, k6, k7, k8, k9 = jax.random.split(key, 9)
    b = n_blocks(n, stride) - 2
    b1 = n_blocks(n, n) - 2
    offsets = jax.random.permutation(k1, stride).astype(jnp.int32)
    u_x = jax.random.uniform(k2, (stride, b, n_chains), dtype)
    log_u = jnp.log(jax.random.uniform(k3, (stride, b, n_chains), dtype, minval=1e-38, maxval=1.0))
    sites = jax.random.randint(k4, (n_single,), 0, n, dtype=jnp.int32)
    u_x1 = jax.random.uniform(k5, (n_single, b1, n_chains), dtype)
    log_u1 = jnp.log(jax.random.uniform(k6, (n_single, b1, n_chains), dtype, minval=1e-38, maxval=1.0))
    swap_offsets = jax.random.randint(k7, (n_swap,), 0, stride, dtype=jnp.int32)
    swap_u = jax.random.uniform(k8, (n_swap, 2, b, n_chains), dtype)
    swap_log_u = jnp.log(jax.random.uniform(k9, (n_swap, b, n_chains), dtype, minval=1e-38, maxval=1.0))
    return SweepRandomness(offsets, u_x, log_u, sites, u_x1, log_u1, swap_offsets, swap_u, swap_log_u)


def _uniforms(key, shape, dtype):
    """(U(0, 1) of ``shape``, log U(0, 1) of ``shape[1:]``): a move's proposal and acceptance uniforms."""
    k_u, k_log = jax.random.split(key)
    return (
        jax.random.uniform(k_u, shape, dtype),
        jnp.log(jax.random.uniform(k_log, shape[1:], dtype, minval=1e-38, maxval=1.0)),
    )


def exchange_kernel(data, theta, *, n_agents: int, stride: int, family: str = "truncnorm"):
    """``(key, owner, params=None) -> (owner, MoveInfo)``: one ``blocked_step`` at a uniformly drawn offset."""

    def draw(key, owner):
        k_off, k_u = jax.random.split(key)
        u_x, log_u = _uniforms(k_u, (1, n_blocks(owner.shape[0], stride) - 2, owner.shape[1]), data.times.dtype)
        return jax.random.randint(k_off, (), 0, stride, jnp.int32), u_x[0], log_u

    step = partial(blocked_step, data, theta, n_agents=n_agents, stride=stride, family=family)
    return moves.kernel(step, draw)


def swap_kernel(data, theta, *, n_agents: int, stride: int, family: str = "truncnorm"):
    """``(key, owner, params=None) -> (owner, MoveInfo)``: one ``swap_step`` at a uniformly drawn offset."""

    def draw(key, owner):
        k_off, k_u = jax.random.split(key)
        u_pair, log_u = _uniforms(k_u, (2, n_blocks(owner.shape[0], stride) - 2, owner.shape[1]), data.times.dtype)
        return jax.random.randint(k_off, (), 0, stride, jnp.int32), u_pair, log_u

    step = partial(swap_step, data, theta, n_agents=n_agents, stride=stride, family=family)
    return moves.kernel(step, draw)


def sweep(
    data,
    theta,
    owner,
    rnd: SweepRandomness,
    *,
    n_agents: int,
    stride: int,
    family: str = "truncnorm",
    check_gaps: bool = True,
):
    """The s blocked steps in the order ``rnd.offsets``, then the single-site steps, then the tail-swap steps
    (none unless ``n_swap`` > 0 in ``sweep_randomness``).  Returns (owner, MoveInfo (N_MOVES, C), summed)."""
    n, c = owner.shape
    tot = moves.zero_info(N_MOVES, (c,))
    if n_agents < 2:
        return owner, tot
    kw = dict(n_agents=n_agents, family=family)
    owner, tot = moves.scan_moves(
        partial(blocked_step, data, theta, stride=stride, check_gaps=check_gaps, **kw),
        owner,
        (rnd.offsets, rnd.u_x, rnd.log_u),
        tot,
    )
    if rnd.sites.shape[0]:
        owner, tot = moves.scan_moves(
            partial(blocked_step, data, theta, stride=n, **kw), owner, (rnd.sites, rnd.u_x1, rnd.log_u1), tot
        )
    if rnd.swap_offsets.shape[0]:
        owner, tot = moves.scan_moves(
            partial(swap_step, data, theta, stride=stride, **kw),
            owner,
            (rnd.swap_offsets, rnd.swap_u, rnd.swap_log_u),
            tot,
        )
    return owner, tot


def sweep_kernel(
    data, theta, *, n_agents: int, stride: int, n_single: int = 1, n_swap: int = 0, family: str = "truncnorm"
):
    """``(key, OwnershipState, params=None) -> (OwnershipState, MoveInfo)``: one sweep (``sweep_randomness`` from
    the key), then the log likelihood of the new ownership, a kernel of the core's contract (nothing to tune:
    ``params`` is ignored).  ``theta`` may be ``edge_tables(theta)``."""

    def kern(key, state, params=None):
        n, c = state.owner.shape
        rnd = sweep_randomness(key, n, c, stride=stride, n_single=n_single, n_swap=n_swap, dtype=data.times.dtype)
        own, info = sweep(data, theta, state.owner, rnd, n_agents=n_agents, stride=stride, family=family)
        return OwnershipState(own, loglik(data, theta, own, n_agents, family)), info

    return kern


class EStepResult(NamedTuple):
    samples: jax.Array  # (K, n, C) ownership samples after burn-in
    sample_loglik: jax.Array  # (K, C)
    burnin_loglik: jax.Array  # (max_burnin + 1, C): initial state and each burn-in sweep (NaN after n_burnin)
    n_burnin: jax.Array  # scalar: burn-in sweeps discarded
    proposed: jax.Array  # (C,) over burn-in + sampling
    accepted: jax.Array  # (C,)
    candidates: jax.Array  # (C,)
    swap_proposed: jax.Array  # (C,)
    swap_accepted: jax.Array  # (C,)


@partial(
    jax.jit, static_argnames=("n_agents", "K", "stride", "n_single", "n_swap", "family", "min_burnin", "max_burnin")
)
def estep(
    key,
    owner,
    data: OwnershipData,
    theta: OwnershipParams,
    *,
    n_agents: int,
    K: int = 20,
    stride: int | None = None,
    n_single: int = 1,
    n_swap: int = 0,
    family: str = "truncnorm",
    min_burnin: int = 1,
    max_burnin: int = 200,
) -> EStepResult:
    """Burn-in by the §2.1 heuristic, then K sweeps, each giving one sample per chain.

    owner: (n, C) int32 starting ownership (e.g. the previous E-step's last sample), C >= 1 chains.
    Runs ``sweep_kernel`` on ``mcmc.runner.burn_in_and_draw`` (one ``lax.while_loop`` over
    sweeps, burn-in then sampling; with the zero counts given, the sweep is traced once).  Pure and jit-compiled:
    vmap it over independent problems (restarts, the Level-Two grid).
    """
    if owner.ndim != 2:
        raise ValueError(f"owner must have shape (n, C), got {owner.shape}")
    stride = default_stride(n_agents) if stride is None else int(stride)
    tab = edge_tables(theta, family)
    kern = sweep_kernel(data, tab, n_agents=n_agents, stride=stride, n_single=n_single, n_swap=n_swap, family=family)
    state = OwnershipState(owner, loglik(data, tab, owner, n_agents, family))
    st, (samples, sll), tot, n_burnin, trace, _ = burn_in_and_draw(
        kern,
        key,
        state,
        None,
        Plateau(min_burnin, max_burnin),
        K,
        1,
        counts=lambda i: i,
        extract=tuple,
        trace_fn=lambda s: s.logdensity,
        zero=moves.zero_info(N_MOVES, owner.shape[1:]),
    )
    return EStepResult(
        samples,
        sll,
        trace,
        n_burnin,
        tot.proposed[EXCHANGE],
        tot.accepted[EXCHANGE],
        tot.candidates[EXCHANGE],
        tot.proposed[SWAP],
        tot.accepted[SWAP],
    )
