"""Level Two (thesis Ch.3 §3, §4.4, §5.2.3): search Level One's inputs (N, ln SSL) by the simplicity quotient.

    from sensorcal_jax.topology.level2 import level_two
    l2 = level_two(events, n_agents_grid=[2, 3, 4, 5], ln_ssl_grid=[-7, -5, -3])
    l2.best            # TopologyResult of the cell with the largest Q_simp
    l2.q_simp          # (len(n_agents_grid), len(ln_ssl_grid))
    l2.plot()          # heat map, cf. Fig. 3.26 / 3.30

The quotient (thesis.md lines 450-460, shaping values Table 3.2, lines 598-601):

    A_simp = sum_{a_i in A} a_i^beta                        (line 450)
    R_data = |Explained Obs| / |Obs|                        (line 454)
    R_adj  = exp(-(R_data - gamma)^2 / tau)                 (line 456)
    Q_simp = A_simp^kappa * R_adj^lambda                    (line 460)
    beta = 2, gamma = 0.9, tau = 0.2, kappa = 2, lambda = 1 (Table 3.2)

Readings of the thesis (ours, overridable):

* A is the M x M sensor block of Level One's transition matrix (the default,
  ``sensors_only=True``); ``sensors_only=False`` sums the whole (M+1) x (M+1)
  matrix, source/sink row and column included (the model's A, §2.3, the other
  literal reading).  The sensor block is the default because it selects
  better: on configs/topology/fig3_18.yaml (20 graphs, 12 nodes, 4 agents, 4000
  observations, N in 2..7 x ln SSL in -7..-2) it picked the true N = 4 on 20/20
  graphs, every selection with zero Hamming error, mean Err_A rank 0.036 in
  the grid; the full-A reading picked N = 4 on 17/20 (N = 6 or 7 on three, with
  Hamming/edge up to 0.52), mean rank 0.12.  A full-A sum rewards rows that put
  their mass on the source/sink (a large a_{i,SS} squares to a large term), so
  it favours too many agents with a too-high SSL.  Earlier, on 5 8-node graphs
  (3 agents, 3000 observations, N in {2, 3, 5}, ln SSL in {-8, -4}), full A
  picked the true N on 3, the sensor block on all 5.
* "Explained" observations are the ones Level One's last E-step samples reach
  by a *direct* sensor-to-sensor transition (the data "incorporated into the
  parameter updates", line 433), under the theta that drove that E-step:
  R_data = (number of direct transitions) / (number of observations), averaged
  over the K x n_chains samples (``per="observation"``, the thesis' |Obs|
  denominator).  ``per="transition"`` uses Level One's own ``r_data`` (direct
  over all sensor-to-sensor transitions, n - N per sample); the two differ by
  the factor (n - N) / n.
* Fig. 3.6's caption says tau = 0.1; Table 3.2 (the values "verified through
  simulations") says 0.2; we use Table 3.2.

``level_two`` runs Level One on every grid cell with the same ``seed`` (common
random numbers).  ``batch=True`` runs each N row as one vectorised run over its
ln SSL values (``em.infer_topology_batch``: same shapes for one N, the cells'
results equal the unbatched ones up to floating-point reassociation);
``batch=False`` (the default) runs the cells one by one in a Python loop.  Rows
of different N have different shapes (stride, agent masks) and stay a Python
loop.  On 2 CPU cores the batch was the slower one (12-node graph, 4 agents,
4000 observations, N in 2..7 x 6 ln SSL, K = 20, max_iter = 50, n_swap = 4:
368 s against 265 s, the same iteration counts and Q_simp): a batch iteration
costs about as much as one iteration of each cell in turn, its compilation
takes ~25-35 s per N against ~20-25 s, and every cell of a row is computed
until the row's slowest cell stops (2.4x the cell-iterations on that grid).
"""

from __future__ import annotations

import math
import numbers
import time
from dataclasses import asdict, dataclass, field

import numpy as np

from ..figstyle import legend_below, save_figure
from .em import MCEMSettings, as_events, infer_topology, infer_topology_batch
from .result import TopologyResult

__all__ = [
    "Q_SIMP_DEFAULTS",
    "a_simp",
    "r_adj",
    "explained_ratio",
    "q_simp_terms",
    "q_simp",
    "level_two",
    "Level2Result",
]

Q_SIMP_DEFAULTS = dict(beta=2.0, gamma=0.9, tau=0.2, kappa=2.0, lam=1.0)  # thesis Table 3.2


def _real(name, v, positive=False):
    if (
        isinstance(v, (bool, np.bool_))
        or not isinstance(v, numbers.Real)
        or not math.isfinite(v)
        or (positive and v <= 0)
    ):
        raise ValueError(f"{name} must be a finite number{' > 0' if positive else ''}, got {v!r}")
    return float(v)


def a_simp(A, beta: float = 2.0) -> float:
    """sum of a_i^beta over the entries of A (thesis line 450)."""
    beta = _real("beta", beta, positive=True)
    A = np.asarray(A, np.float64)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A must be a square matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)) or np.any(A < 0):
        raise ValueError("A must have finite entries >= 0")
    return float(np.sum(A**beta))


def r_adj(r_data: float, gamma: float = 0.9, tau: float = 0.2) -> float:
    """exp(-(R_data - gamma)^2 / tau) (thesis line 456); nan stays nan."""
    gamma, tau = _real("gamma", gamma), _real("tau", tau, positive=True)
    r = float(r_data)
    if not math.isnan(r) and not 0.0 <= r <= 1.0:
        raise ValueError(f"r_data must be in [0, 1], got {r_data!r}")
    return math.exp(-((r - gamma) ** 2) / tau)


def explained_ratio(result: TopologyResult, per: str = "observation") -> float:
    """R_data of a Level-One result (see the module docstring for the two denominators)."""
    if per not in ("observation", "transition"):
        raise ValueError(f"per must be 'observation' or 'transition', got {per!r}")
    r = float(result.r_data)
    if per == "transition" or math.isnan(r):
        return r
    S = np.asarray(result.samples)  # (K, n, C)
    if S.ndim != 3:
        raise ValueError(f"result.samples must have shape (K, n, C), got {S.shape}")
    K, n, C = S.shape
    flat = np.moveaxis(S, 1, -1).reshape(K * C, n)
    active = np.array([np.unique(row).size for row in flat])  # agents with >= 1 observation, per sample
    inner = float(np.sum(n - active))  # sensor-to-sensor transitions over all samples
    return r * inner / (n * K * C)


def q_simp_terms(
    result: TopologyResult,
    *,
    beta: float = 2.0,
    gamma: float = 0.9,
    tau: float = 0.2,
    kappa: float = 2.0,
    lam: float = 1.0,
    per: str = "observation",
    sensors_only: bool = True,
    r_data: float | None = None,
) -> dict:
    """{a_simp, r_data, r_adj, q_simp} of a Level-One result; ``r_data`` overrides the one from the result."""
    kappa, lam = _real("kappa", kappa), _real("lam", lam)
    A = result.transition_matrix(sensors_only=sensors_only)
    a = a_simp(A, beta)
    r = explained_ratio(result, per) if r_data is None else float(r_data)
    ra = r_adj(r, gamma, tau)
    return {"a_simp": a, "r_data": r, "r_adj": ra, "q_simp": (a**kappa) * (ra**lam)}


def q_simp(result: TopologyResult, **kwargs) -> float:
    """Q_simp = A_simp^kappa * R_adj^lambda (thesis line 460); keyword arguments as ``q_simp_terms``."""
    return q_simp_terms(result, **kwargs)["q_simp"]


@dataclass
class Level2Result:
    """The grid of Level-One runs and their simplicity quotients; ``best`` is the argmax cell's result."""

    n_agents_grid: tuple
    ln_ssl_grid: tuple
    q_simp: np.ndarray  # (len(n_agents_grid), len(ln_ssl_grid))
    a_simp: np.ndarray
    r_data: np.ndarray
    r_adj: np.ndarray
    summaries: list  # [i][j] dict per cell
    best_index: tuple
    best: TopologyResult
    results: list | None = None  # [i][j] TopologyResult, when keep_results
    settings: dict = field(default_factory=dict)
    wall_time_s: float = 0.0

    def __repr__(self) -> str:
        return (
            f"Level2Result({len(self.n_agents_grid)} x {len(self.ln_ssl_grid)} grid, best N = {self.best_n_agents}, "
            f"ln SSL = {self.best_ln_ssl:g}, {self.wall_time_s:.1f} s)"
        )

    @property
    def best_n_agents(self) -> int:
        return int(self.n_agents_grid[self.best_index[0]])

    @property
    def best_ln_ssl(self) -> float:
        return float(self.ln_ssl_grid[self.best_index[1]])

    @property
    def shape(self) -> tuple:
        return self.q_simp.shape

    def summary(self) -> dict:
        return {
            "n_agents_grid": list(self.n_agents_grid),
            "ln_ssl_grid": list(self.ln_ssl_grid),
            "best_n_agents": self.best_n_agents,
            "best_ln_ssl": self.best_ln_ssl,
            "best_q_simp": float(self.q_simp[self.best_index]),
            "q_simp": self.q_simp.tolist(),
            "wall_time_s": float(self.wall_time_s),
        }

    def plot(self, path=None, ax=None):
        """Heat map of Q_simp over (N, ln SSL), the best cell marked (cf. thesis Fig. 3.26); the legend below."""
        import matplotlib.pyplot as plt  # deferred: pyplot is slow and picks a backend; only plots need it

        if ax is None:
            fig, ax = plt.subplots(figsize=(1.2 * len(self.ln_ssl_grid) + 3, 0.8 * len(self.n_agents_grid) + 2.2))
        else:
            fig = ax.figure
        q = np.asarray(self.q_simp, float)
        im = ax.imshow(q, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(self.ln_ssl_grid)), [f"{v:g}" for v in self.ln_ssl_grid])
        ax.set_yticks(range(len(self.n_agents_grid)), [str(v) for v in self.n_agents_grid])
        ax.set_xlabel("ln SSL, the source/sink log likelihood (nats)")
        ax.set_ylabel("assumed number of agents N (agents)")
        finite = q[np.isfinite(q)]
        mid = 0.5 * (finite.min() + finite.max()) if finite.size else 0.0
        for i in range(q.shape[0]):
            for j in range(q.shape[1]):
                ax.text(
                    j,
                    i,
                    f"{q[i, j]:.3g}",
                    ha="center",
                    va="center",
                    fontsize=8,
                    color="black" if np.isfinite(q[i, j]) and q[i, j] > mid else "white",
                )
        bi, bj = self.best_index
        ax.plot(bj, bi, marker="s", ms=22, mfc="none", mec="red", mew=2, ls="none", label="best cell")
        ax.set_title(
            f"simplicity score Q_simp of each run; best N = {self.best_n_agents}, ln SSL = {self.best_ln_ssl:g}"
        )
        fig.colorbar(im, ax=ax, label="Q_simp (higher: simpler model that explains the data)")
        fig.tight_layout()
        legend_below(fig, [ax])
        if path is not None:
            save_figure(fig, path, dpi=120)
        return fig


def _grid(name, values, kind):
    try:
        vals = list(values)
    except TypeError:
        raise ValueError(f"{name} must be a non-empty sequence, got {values!r}") from None
    if not vals:
        raise ValueError(f"{name} must be non-empty")
    for v in vals:
        if kind == "int":
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (numbers.Integral, np.integer)) or v < 1:
                raise ValueError(f"{name}: every value must be an integer >= 1, got {v!r}")
        else:
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real) or math.isnan(v) or v == math.inf:
                raise ValueError(f"{name}: every value must be a real number or -inf, got {v!r}")
    vals = [int(v) for v in vals] if kind == "int" else [float(v) for v in vals]
    if len(set(vals)) != len(vals):
        raise ValueError(f"{name} has duplicate values: {vals}")
    return tuple(vals)


def level_two(
    events,
    n_agents_grid,
    ln_ssl_grid,
    settings: MCEMSettings | None = None,
    seed: int = 0,
    *,
    keep_results: bool = True,
    batch: bool = False,
    labels=None,
    positions=None,
    init_owner=None,
    verbose: bool = False,
    init_A=None,
    init_mu=None,
    init_sd=None,
    **options,
) -> Level2Result:
    """Run ``infer_topology`` on every (N, ln SSL) cell, score each with Q_simp, return the grid and the best cell.

    ``options``: the Q_simp shaping of ``q_simp_terms`` (``beta``, ``gamma``, ``tau``, ``kappa``, ``lam``,
    ``per``, ``sensors_only``, same defaults) and fields of ``settings`` (an ``MCEMSettings``; keyword
    arguments named like its fields replace them, as in ``infer_topology``).  ``settings``, ``seed``,
    ``labels``, ``positions`` and ``init_owner`` go to every cell's Level-One
    run.  Ties in Q_simp go to the first cell in row-major order (smaller N, then the earlier ln SSL); nan
    cells never win.  ``batch=True`` runs each N row as one ``infer_topology_batch`` call (its cells'
    ``wall_time_s`` are the row's wall time / the number of ln SSL values); see the module docstring.
    ``init_A``, ``init_mu``, ``init_sd``: every cell's warm start (``em.infer_topology``); ``init_A="ordering"``
    takes each row's A from the Ch.4 ordering-only estimate at that row's N (``init_mu="ordering"``: its delays too).
    """
    if not isinstance(batch, (bool, np.bool_)):
        raise ValueError(f"batch must be True or False, got {batch!r}")
    ng = _grid("n_agents_grid", n_agents_grid, "int")
    lg = _grid("ln_ssl_grid", ln_ssl_grid, "real")
    shaping = {k: options.pop(k, v) for k, v in _SHAPING_DEFAULTS.items()}
    settings = MCEMSettings.resolve(settings, **options)
    _check_shaping(shaping)  # before the (long) grid runs
    ev = as_events(events, labels)
    level_one = dict(
        settings=settings,
        seed=seed,
        positions=positions,
        init_owner=init_owner,
        init_A=init_A,
        init_mu=init_mu,
        init_sd=init_sd,
    )
    grid = _GridScores(len(ng), len(lg))
    t0 = time.perf_counter()
    for i, N in enumerate(ng):
        if batch:
            row = infer_topology_batch(ev, N, lg, **level_one)
        else:
            row = (infer_topology(ev, N, l, **level_one) for l in lg)
        for j, (l, res) in enumerate(zip(lg, row)):
            grid.add(i, j, N, l, res, q_simp_terms(res, **shaping), verbose)
    Q = grid.Q
    if not np.any(np.isfinite(Q)):
        raise ValueError("no grid cell has a finite Q_simp (R_data undefined everywhere)")
    flat = int(np.argmax(np.where(np.isfinite(Q), Q, -np.inf)))
    bi, bj = divmod(flat, len(lg))
    return Level2Result(
        n_agents_grid=ng,
        ln_ssl_grid=lg,
        q_simp=Q,
        a_simp=grid.AS,
        r_data=grid.RD,
        r_adj=grid.RA,
        summaries=grid.summaries,
        best_index=(bi, bj),
        best=grid.results[bi][bj],
        results=grid.results if keep_results else None,
        settings=dict(K=settings.K, seed=int(seed), **shaping, batch=bool(batch), level_one=asdict(settings)),
        wall_time_s=time.perf_counter() - t0,
    )


# the Q_simp shaping parameters of q_simp_terms and their defaults (level_two takes them as keywords)
_SHAPING_DEFAULTS = dict(Q_SIMP_DEFAULTS, per="observation", sensors_only=True)


def _check_shaping(shaping: dict) -> None:
    for name, pos in (("beta", True), ("gamma", False), ("tau", True), ("kappa", False), ("lam", False)):
        _real(name, shaping[name], pos)
    if shaping["per"] not in ("observation", "transition"):
        raise ValueError(f"per must be 'observation' or 'transition', got {shaping['per']!r}")


class _GridScores:
    """The Q_simp terms, summaries and results of ``level_two``'s cells as they come in."""

    def __init__(self, n_rows: int, n_cols: int):
        self.Q, self.AS, self.RD, self.RA = (np.full((n_rows, n_cols), np.nan) for _ in range(4))
        self.summaries = [[None] * n_cols for _ in range(n_rows)]
        self.results = [[None] * n_cols for _ in range(n_rows)]

    def add(self, i, j, N, l, res: TopologyResult, terms: dict, verbose: bool) -> None:
        self.Q[i, j], self.AS[i, j], self.RD[i, j], self.RA[i, j] = (
            terms["q_simp"],
            terms["a_simp"],
            terms["r_data"],
            terms["r_adj"],
        )
        s = res.summary()
        self.summaries[i][j] = {
            "n_agents": N,
            "ln_ssl": l,
            **terms,
            "n_iterations": s["n_iterations"],
            "converged": s["converged"],
            "n_edges_inferred": s["n_edges_inferred"],
            "level_one_r_data": s["r_data"],
            "wall_time_s": s["wall_time_s"],
        }
        self.results[i][j] = res
        if verbose:
            print(
                f"N = {N}  ln SSL = {l:g}  Q_simp {terms['q_simp']:.4g}  A_simp {terms['a_simp']:.4g}  "
                f"R_data {terms['r_data']:.3f}  ({s['n_iterations']} it, {s['wall_time_s']:.1f}s)",
                flush=True,
            )
