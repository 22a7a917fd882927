"""Level One (Ch.3 §2.1): Monte Carlo EM over the ownership vector.

    WHILE change(theta_i, theta_{i-1}) > tol
        draw L until p(L, O | theta) stops increasing        (burn-in heuristic)
        draw K samples L^(1..K)                               (E-step, ``sampler.estep``)
        theta_i <- closed-form ML update from the K samples   (M-step, ``mstep.mstep``)

Choices the thesis leaves open (documented, all overridable):

* initial theta: no topology belief (``ownership.initial_params``): A uniform,
  every edge the same truncated normal with mean mu0 = N * (t_last - t_first) / n
  -- the mean time between two detections of one agent when N agents share
  the n detections -- and sd0 = mu0 (broad);
  or a warm start (``init_A``, ``init_mu``, ``init_sd``; thesis Ch.8 §2): ``init_A="ordering"``
  takes A from the Ch.4 ordering-only estimate of the same events (``ordering.infer.order_topology``,
  greedy, N = ``n_agents``; ``OrderingResult.initial_A``), or pass an ``OrderingResult`` or a matrix;
  ``init_mu="ordering"`` adds its edges' delays from the events' times (``ordering.delays.ordering_delays``:
  median and MAD of the windows the inferred graph explains one way; other edges keep mu0, sd0);
* initial ownership: uniform at random (seeded);
* each E-step starts from the previous E-step's last sample (warm start);
* two chains by default (``MCEMSettings.n_chains``), in the sampler's trailing
  axis; the M-step pools their samples, and every iteration records the R-hat
  across chains of the per-sample edge probabilities (``metrics.edge_rhat``);
* ``tol`` applies to ``mstep.theta_change``: the largest absolute change of an
  entry of A's sensor rows and the largest probability-weighted relative change
  of a mean delay; EM stops after ``patience`` (default 2) consecutive
  iterations below ``tol`` (a single one can be Monte Carlo luck);
* ``min_sd`` (default 0.01 mu0) floors every fitted delay sd;
* ``ss_pseudocount = 1`` on the source/sink row and column (see ``mstep``).
"""

from __future__ import annotations

import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..mcmc.sharding import shard_axis
from ..models.ownership import OwnershipParams, validate_params
from .em_setup import (
    MCEMSettings,
    _check_ln_ssl,
    _check_ln_ssl_values,
    _check_n_agents,
    _initial_theta,
    _Setup,
    _setup,
    as_events,
)
from .metrics import edge_rhat, max_edge_rhat
from .mstep import mstep, theta_change, transition_stats
from .ordering.delays import ordering_delays
from .ordering.infer import order_topology
from .result import TopologyResult
from .sampler import estep

__all__ = ["MCEMSettings", "as_events", "infer_topology", "infer_topology_batch"]


def _warm_start(su: _Setup, n_agents, init_A, init_mu, init_sd):
    """Validated (A (M+1, M+1) or None, mu, sd) of a warm start and its name for the settings.

    ``init_A``: None (uniform), ``"ordering"`` (the Ch.4 greedy estimate of these events at N = ``n_agents``),
    an object with ``initial_A()`` (an ``OrderingResult``), or a matrix: (M+1, M+1) with the source/sink
    last, or the (M, M) sensor block, whose rows' missing mass goes to the source/sink (the source/sink row
    is then uniform over the sensors)."""
    m = su.m
    name = "uniform"
    A = None
    if isinstance(init_mu, str):
        if init_mu != "ordering" or init_sd is not None:
            raise ValueError(f"init_mu must be None, 'ordering' (then without init_sd) or an array, got {init_mu!r}")
        if not (isinstance(init_A, str) and init_A == "ordering") and not hasattr(init_A, "initial_A"):
            raise ValueError("init_mu='ordering' needs init_A='ordering' or an OrderingResult")
    if isinstance(init_A, str):
        if init_A != "ordering":
            raise ValueError(f"init_A must be None, 'ordering', an OrderingResult or a matrix, got {init_A!r}")
        init_A = order_topology(np.asarray(su.ev.sensor, np.int64), n_agents, labels=list(su.ev.labels))
        name = "ordering"
    if isinstance(init_mu, str):  # delays of the ordering estimate's edges from the events' times
        mu_o, sd_o, _ = ordering_delays(su.ev.times, su.ev.sensor, init_A.adjacency, init_A.n_agents)
        have = np.isfinite(mu_o) & (mu_o > 0)
        init_mu = np.where(have, mu_o, su.settings["mu0"])
        init_sd = np.where(have, np.maximum(np.nan_to_num(sd_o), su.settings["min_sd"]), su.settings["sd0"])
    if init_A is not None and hasattr(init_A, "initial_A"):
        if tuple(init_A.labels) != tuple(su.ev.labels):
            raise ValueError(
                f"init_A: the ordering result's sensors {list(init_A.labels)[:5]} are not the "
                f"events' {list(su.ev.labels)[:5]}"
            )
        init_A, name = init_A.initial_A(), "ordering" if name == "ordering" else "ordering_result"
    if init_A is not None:
        A = np.asarray(init_A, np.float64)
        if A.shape == (m, m):
            full = np.zeros((m + 1, m + 1))
            full[:m, :m] = A
            full[:m, m] = 1.0 - A.sum(1)
            full[m, :m] = 1.0 / m
            A = full
        if A.shape != (m + 1, m + 1):
            raise ValueError(f"init_A must have shape ({m}, {m}) or ({m + 1}, {m + 1}), got {A.shape}")
        if not np.all(np.isfinite(A)) or np.any(A < -1e-12) or np.any(np.abs(A.sum(1) - 1.0) > 1e-6):
            raise ValueError("init_A must be finite, >= 0, with rows summing to 1 (an (M, M) block: row sums <= 1)")
        A = np.clip(A, 0.0, None)
        name = "matrix" if name == "uniform" else name
    out = [A]
    for label, x in (("init_mu", init_mu), ("init_sd", init_sd)):
        if x is not None:
            x = np.asarray(x, np.float64)
            if x.shape != (m, m) or not np.all(np.isfinite(x)) or np.any(x <= 0):
                raise ValueError(f"{label} must be a ({m}, {m}) array of finite values > 0")
        out.append(x)
    return tuple(out), name


def _history_entry(it, change, res, stats, A_new, n_swap, seconds, rhat) -> dict:
    """One EM iteration's record, from one problem's E-step result and statistics (JAX or NumPy arrays)."""
    nb = int(res.n_burnin)
    burn = np.asarray(res.burnin_loglik)[: nb + 1].mean(1)
    sll = np.asarray(res.sample_loglik).mean(1)
    prop, acc, cand = (np.asarray(x).sum() for x in (res.proposed, res.accepted, res.candidates))
    n_inner = float(stats.n_inner)
    return {
        "iteration": it + 1,
        "change": change,
        "n_burnin": nb,
        "burnin_loglik": burn.tolist(),
        "sample_loglik": sll.tolist(),
        "mean_sample_loglik": float(sll.mean()),
        "r_data": float(1.0 - float(stats.n_outlier) / n_inner) if n_inner else float("nan"),
        "acceptance_rate": float(acc / prop) if prop else float("nan"),
        "skipped_fraction": float(1.0 - prop / cand) if cand else float("nan"),
        "proposals": int(prop),
        "swap_acceptance_rate": (
            float(np.asarray(res.swap_accepted).sum() / np.asarray(res.swap_proposed).sum()) if n_swap else float("nan")
        ),
        "max_edge_rhat": max_edge_rhat(rhat, A_new),
        "A": np.asarray(A_new, np.float64),
        "seconds": seconds,
    }


def _print_entry(h, prefix=""):
    print(
        f"{prefix}iter {h['iteration']:3d}  change {h['change']:.4f}  burn-in {h['n_burnin']:3d}  "
        f"loglik {h['mean_sample_loglik']:.1f}  r_data {h['r_data']:.3f}  acc {h['acceptance_rate']:.3f}  "
        f"edge R-hat {h['max_edge_rhat']:.3f}  {h['seconds']:.2f}s",
        flush=True,
    )


def _result(su: _Setup, theta, n_agents, history, converged, wall, samples, rhat, settings):
    theta_np = OwnershipParams(*(np.asarray(x, np.float64) for x in theta))
    validate_params(theta_np, su.m)
    return TopologyResult(
        theta=theta_np,
        labels=tuple(su.ev.labels),
        n_agents=int(n_agents),
        family=su.mcem.family,
        K=su.mcem.K,
        n_chains=su.mcem.n_chains,
        history=history,
        converged=bool(converged),
        wall_time_s=wall,
        samples=np.asarray(samples),
        times=np.asarray(su.ev.times),
        sensor=np.asarray(su.ev.sensor),
        settings=settings,
        positions=su.positions,
        edge_rhat=rhat,
    )


def infer_topology(
    events, n_agents: int, ln_ssl: float, settings: MCEMSettings | None = None, seed: int = 0, **options
) -> TopologyResult:
    """Level-One topology inference with N = ``n_agents`` agents and source/sink likelihood exp(``ln_ssl``).

    ``settings``: an ``MCEMSettings`` (default ``MCEMSettings()``); keyword arguments
    named like its fields replace them (``infer_topology(ev, 4, -10.0, K=20, n_swap=4)``).
    ``options``, keyword-only as in ``infer_topology_batch``: ``init_owner``: the initial ownership
    ((n,) or (n, n_chains) agent labels; default uniform at random from ``seed``); ``labels``: sensor
    names for a (times, sensors) pair; ``positions``: (M, 2) sensor positions kept for plotting;
    ``verbose``; ``init_A``, ``init_mu``, ``init_sd``: a warm start (``_warm_start``; ``init_A="ordering"``:
    the Ch.4 ordering-only estimate), recorded as ``settings["init_A"]``; and the settings' fields.
    The batch of one of ``infer_topology_batch`` (same randomness, same results).
    Returns a ``TopologyResult`` (``.summary()``, ``.plot()``, ``.graph``, ``.save(dir)``).
    """
    _check_n_agents(n_agents)
    ln_ssl = _check_ln_ssl("ln_ssl", ln_ssl)
    return infer_topology_batch(events, n_agents, [ln_ssl], settings, seed, **options)[0]


def _cell(tree, b):
    """Cell ``b`` of a NamedTuple of batched (host) arrays; None fields stay None."""
    return type(tree)(*(None if x is None else x[b] for x in tree))


def _one_cell(
    key, own, th, data, min_sd, a_pc, ss_pc, *, n_agents, K, stride, n_single, n_swap, family, min_burnin, max_burnin
):
    """One MCEM iteration of one problem: (EStepResult, TransitionStats, new theta, per-sample edge
    probabilities (C, K, M+1, M+1) or None with one chain).  A sample's edge probabilities are the transition
    matrix the M-step fits from that one ownership sample."""
    res = estep(
        key,
        own,
        data,
        th,
        n_agents=n_agents,
        K=K,
        stride=stride,
        n_single=n_single,
        n_swap=n_swap,
        family=family,
        min_burnin=min_burnin,
        max_burnin=max_burnin,
    )
    k, n, c = res.samples.shape
    pooled = jnp.transpose(res.samples, (1, 0, 2)).reshape(n, k * c)  # column k * c + chain
    stats = transition_stats(data, th, pooled, n_agents=n_agents, family=family)
    new = mstep(stats, th, min_sd, a_pc, ss_pc)
    probs = None
    if c > 1:

        def sample_A(o):
            return mstep(transition_stats(data, th, o, n_agents=n_agents, family=family), th, min_sd, a_pc, ss_pc).A

        probs = jnp.swapaxes(jax.vmap(sample_A, in_axes=1)(pooled).reshape((k, c) + th.A.shape), 0, 1)
    return res, stats, new, probs


@partial(
    jax.jit, static_argnames=("n_agents", "K", "stride", "n_single", "n_swap", "family", "min_burnin", "max_burnin")
)
def _batch_iteration(key, owner, data, theta, live, min_sd, a_pseudocount, ss_pseudocount, **kw):
    """One MCEM iteration of every cell of a batch: ``_one_cell`` vmapped over the leading cell axis of
    ``owner`` (B, n, C) and ``theta`` (a batch of one runs ``_one_cell`` itself); ``key`` is shared (every cell
    uses the key sequence of its own unbatched run, and those are all the same: one seed).  ``live`` (B,)
    marks the cells whose update is kept: the others keep their theta and owner (they are computed, and their
    results discarded).  Returns (EStepResult, TransitionStats, new theta, edge probabilities or None, next
    theta, next owner), all with the leading cell axis."""

    def one(own, th):
        return _one_cell(key, own, th, data, min_sd, a_pseudocount, ss_pseudocount, **kw)

    if owner.shape[0] == 1:
        out = one(owner[0], jax.tree_util.tree_map(lambda x: x[0], theta))
        res, stats, new, probs = jax.tree_util.tree_map(lambda x: x[None], out)
    else:
        res, stats, new, probs = jax.vmap(one)(owner, theta)

    def keep(a, b):
        return jnp.where(live.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)

    theta_next = jax.tree_util.tree_map(keep, new, theta)
    owner_next = keep(res.samples[:, -1], owner)
    return res, stats, new, probs, theta_next, owner_next


def infer_topology_batch(
    events,
    n_agents: int,
    ln_ssl_values,
    settings: MCEMSettings | None = None,
    seed: int = 0,
    *,
    init_owner=None,
    labels=None,
    positions=None,
    verbose: bool = False,
    init_A=None,
    init_mu=None,
    init_sd=None,
    **overrides,
) -> list:
    """``infer_topology`` for every value of ``ln_ssl_values`` at one N, as one vectorised run.

    For one N every ln SSL shares every array shape, so the cells run together:
    each EM iteration is one jitted call vmapping the E-step and the M-step over a
    leading cell axis of theta and the ownership (``_batch_iteration``).  Returns a
    list of ``TopologyResult``, one per value, in the given order.

    * Randomness: every cell uses the same initial ownership (``np.random.default_rng(seed)``,
      or ``init_owner``) and the same key sequence (``jax.random.key(seed)``, split once
      per iteration), so cell v reproduces ``infer_topology(..., ln_ssl=v, seed=seed)`` up
      to floating-point reassociation in the vectorised kernels (bit for bit on CPU in the
      tests).  Reassociation can flip a comparison that sits on a tie -- a Metropolis test,
      or the burn-in rule's comparison of chain log likelihoods -- and let the chain part
      from the unbatched one.  Seen: an ln SSL above the delay densities everywhere,
      where every transition goes through the source/sink and the likelihood is flat
      to float32 rounding; there the burn-in lengths and samples differ, theta (which
      then does not depend on the ownership) does not.
    * Convergence per cell: the stopping rule (``theta_change`` < ``tol`` for
      ``patience`` consecutive iterations, or ``max_iter``) is applied to each cell
      alone.  A stopped cell's theta, ownership and history are frozen; it is still
      computed in the batch (dropping it would change the batch shape and
      recompile), its results discarded.  The run ends when every cell has stopped.
      The E-step's burn-in loop of the batch runs until the slowest cell is done
      (the others' states are held, not advanced).
    * Timing: ``wall_time_s`` of each result, and the ``seconds`` of each history
      entry, are the batch's wall time (whole run; that iteration) divided by the
      number of cells, so that they add up over the cells to the batch's total.
      ``settings["batch_size"]`` is the number of cells.

    Everything else (arguments, validation, history entries, the result) is as in
    ``infer_topology``.
    """
    _check_n_agents(n_agents)
    values = _check_ln_ssl_values(ln_ssl_values)
    s = MCEMSettings.resolve(settings, **overrides)
    su = _setup(events, n_agents, s, seed, init_owner, labels, positions)
    theta, owner = _batch_start(su, n_agents, values, init_A, init_mu, init_sd)
    run = _BatchRun(len(values), s, values if verbose else None)
    kw = dict(
        n_agents=n_agents,
        K=s.K,
        stride=su.settings["stride"],
        n_single=s.n_single,
        n_swap=s.n_swap,
        family=s.family,
        min_burnin=s.min_burnin,
        max_burnin=s.max_burnin,
    )
    key = jax.random.key(seed)
    t_start = time.perf_counter()
    for it in range(s.max_iter):
        t0 = time.perf_counter()
        key, sub = jax.random.split(key)
        out = _batch_iteration(
            sub,
            owner,
            su.data,
            theta,
            jnp.asarray(run.live),
            su.settings["min_sd"],
            s.a_pseudocount,
            s.ss_pseudocount,
            **kw,
        )
        run.record(it, theta, out[:4], (time.perf_counter() - t0) / run.B)
        theta, owner = out[4], out[5]
        if not run.live.any():
            break
    wall = (time.perf_counter() - t_start) / run.B
    settings_b = dict(su.settings, batch_size=run.B)
    return [
        _result(su, th, n_agents, run.histories[b], run.converged[b], wall, samples, rhat, settings_b)
        for b, (th, samples, rhat) in enumerate(run.final)
    ]


def _batch_start(su: _Setup, n_agents, values, init_A, init_mu, init_sd):
    """The batch's theta_0 (stacked over the ln SSL values) and initial ownership (B, n, C), and the warm
    start's names recorded in ``su.settings``."""
    init, init_name = _warm_start(su, n_agents, init_A, init_mu, init_sd)
    su.settings["init_A"] = init_name
    su.settings["init_delays"] = (
        "ordering" if isinstance(init_mu, str) else bool(init_mu is not None or init_sd is not None)
    )
    thetas = [_initial_theta(su, n_agents, v, su.mcem.family, init) for v in values]
    theta = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *thetas)
    owner = jnp.broadcast_to(su.owner, (len(values),) + su.owner.shape)
    owner = shard_axis(owner, -1, what="the MCEM chains (n_chains)")  # several devices: chains split over them
    return theta, owner


class _BatchRun:
    """The per-cell bookkeeping of ``infer_topology_batch``: histories, the stopping rule, and each cell's
    (theta, samples, edge R-hat) once it stops.  ``values``: the ln SSL values to print with (None: quiet)."""

    def __init__(self, B, s: MCEMSettings, values=None):
        self.B, self.s, self.values = B, s, values
        self.histories = [[] for _ in range(B)]
        self.live = np.ones(B, bool)
        self.calm = np.zeros(B, int)
        self.converged = np.zeros(B, bool)
        self.final = [None] * B

    def record(self, it, theta, out, seconds):
        """Iteration ``it`` of the live cells, from ``theta`` (before) and ``_batch_iteration``'s
        (EStepResult, TransitionStats, new theta, edge probabilities)."""
        s = self.s
        res, stats, new, probs = out
        res_h, stats_h, old_h, new_h, probs_h = jax.device_get((res._replace(samples=None), stats, theta, new, probs))
        for b in np.flatnonzero(self.live):
            new_b = _cell(new_h, b)
            change = theta_change(_cell(old_h, b), new_b)
            rhat = None if probs_h is None else edge_rhat(probs_h[b])
            h = _history_entry(it, change, _cell(res_h, b), _cell(stats_h, b), new_b.A, s.n_swap, seconds, rhat)
            self.histories[b].append(h)
            if self.values is not None:
                _print_entry(h, f"ln SSL {self.values[b]:g}  " if self.B > 1 else "")
            self.calm[b] = self.calm[b] + 1 if change < s.tol else 0
            self.converged[b] = self.calm[b] >= s.patience
            if self.converged[b] or it == s.max_iter - 1:
                self.final[b] = (new_b, np.asarray(res.samples[b]), rhat)
                self.live[b] = False
