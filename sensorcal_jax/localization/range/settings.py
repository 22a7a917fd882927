"""The settings of the Ch.6 sampler (:class:`PSLPSettings`), validated when made, frozen and hashable.

Their own module because the data preparation (:mod:`.prepare`: ``frame``, ``allow_unconnected``, the
negative-information options) and the global start (:mod:`.initial_map`) read them as well as the sampler
(:mod:`.pslp`, which re-exports the class); the sampler imports those two, so they cannot import it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["PSLPSettings", "ALGORITHMS", "FINAL_MOVES", "SWEEPS", "CHAIN_METHODS"]

ALGORITHMS = ("iterative", "standard", "random_order")
FINAL_MOVES = ("ring", "random_walk", "nuts")
SWEEPS = ("sequential", "coloured")
CHAIN_METHODS = ("vmap", "sequential")
#: the settings that must be positive integers, and those that may also be 0 (read by the config tables too)
POSITIVE_INTS = (
    "n_particles",
    "sensors_per_iteration",
    "n_draws",
    "thin",
    "tune_window_sweeps",
    "nuts_thin",
    "patch_radius",
    "laplace_steps",
    "final_max_chunks",
)
COUNTS = ("sweeps_per_stage", "final_sweeps", "tune_windows", "nuts_warmup", "laplace_moves")


@dataclass(frozen=True)
class PSLPSettings:
    """Every setting of the Ch.6 sampler, validated; frozen (``dataclasses.replace`` makes a changed copy) and
    hashable, so the stage programs are compiled per settings object (see ``pslp_stage.stage_key``)."""

    algorithm: str = "iterative"
    n_particles: int = 50
    sensors_per_iteration: int = 4  # k
    sweeps_per_stage: int = 100  # one sweep = one proposal per free sensor
    final_sweeps: int = 200  # burn-in of the all-data stage before the draws
    n_draws: int = 20  # draws kept per particle from the final stage
    final_rhat: float | None = None  # None: n_draws draws; a number: chunks of n_draws more draws (each after the
    # stage's tuning windows) until the largest split R-hat across the particles is at most this (1.05 a
    # common target), at most final_max_chunks chunks in all; the summary reports the R-hat either way
    final_max_chunks: int = 10
    thin: int = 5  # sweeps between kept draws
    tune_windows: int = 6  # adaptation windows at the start of every stage
    tune_window_sweeps: int = 10
    target_accept: float = 0.44
    adapt_rate: float = 0.7
    order: str = "random"  # "random" (thesis) or "systematic" site order
    p_rotate: float = 0.1  # share of ring-rotation moves (0 = plain random walk, as the thesis)
    p_reflect: float = 0.1  # share of flip (reflection) moves
    p_trilat: float = 0.1  # share of trilateration (two-circle intersection) moves: jumps between ring modes
    final_moves: str = "ring"  # final all-data stage: "ring" (same mixture), "random_walk", or "nuts"
    # ("nuts": final_sweeps of the ring sampler as burn-in, then blackjax NUTS, chain by chain)
    nuts_warmup: int = 300  # final_moves="nuts": blackjax window-adaptation steps (on particle 0 of each trial)
    nuts_thin: int = 1  # final_moves="nuts": NUTS steps between kept draws
    nuts_chain_method: str = "sequential"  # final_moves="nuts": particle chains one after another (lax.map: no
    # chain waits for another's longest trajectory) or "vmap" (side by side), as numpyro's MCMC(chain_method=)
    init_scale: float | None = None  # default: 1/10 of the prior box width
    negative_information: bool = False
    neg_width: float = 1.0
    frame: tuple | None = None  # beacon-free mode: (a, b, c)
    allow_unconnected: bool = False  # True: nodes that reach no anchor are sampled from their prior box (warned)
    start: str = "uniform"  # particles start uniform in the prior box, or "map": at initial_map's
    # MDS-MAP + MAP point (large networks), and then only the final all-data stage runs (nothing to grow);
    # "truth": at the simulated truth, likewise (an oracle: separates mixing from the model and the CRLB)
    sweep: str = "sequential"  # "sequential": one site after another; "coloured": the reading graph's colour
    # classes one vectorised step each (mcmc.coloured; the same exact MwG chain, class order random / systematic
    # as ``order``, the move type drawn once per class)
    patch_moves: float = 0.0  # patch rotate/reflect moves per sweep, as a fraction of the free sensors (0 = off)
    patch_radius: int = 1  # a patch: the free sensors within this many reading hops of its centre
    laplace_moves: int = 0  # whole-network HMC moves per sweep, the Laplace covariance at the MAP point as mass
    # matrix (localization.range.laplace; start map or truth; up to laplace.MAX_FREE free sensors): they move
    # the network's smooth large-scale distortions at once; the step size is tuned with the sweeps' scales
    laplace_steps: int = 8  # leapfrog steps per trajectory of a Laplace move

    def __post_init__(self):
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {self.algorithm!r}")
        if self.final_moves not in FINAL_MOVES:
            raise ValueError(f"final_moves must be one of {FINAL_MOVES}, got {self.final_moves!r}")
        if self.start not in ("uniform", "map", "truth"):
            raise ValueError(f"start must be 'uniform', 'map' or 'truth' (an oracle), got {self.start!r}")
        if self.nuts_chain_method not in CHAIN_METHODS:
            raise ValueError(f"nuts_chain_method must be one of {CHAIN_METHODS}, got {self.nuts_chain_method!r}")
        if self.sweep not in SWEEPS:
            raise ValueError(f"sweep must be one of {SWEEPS}, got {self.sweep!r}")
        if (
            isinstance(self.patch_moves, (bool, np.bool_))
            or not isinstance(self.patch_moves, (int, float, np.integer, np.floating))
            or not (math.isfinite(self.patch_moves) and self.patch_moves >= 0)
        ):
            raise ValueError(f"patch_moves must be a number >= 0, got {self.patch_moves!r}")
        if self.start == "map" and self.frame is not None:
            raise ValueError("start 'map' needs anchors (the MDS map is placed on them), not the beacon-free frame")
        if self.order not in ("random", "systematic"):
            raise ValueError(f"order must be 'random' or 'systematic', got {self.order!r}")
        for name in POSITIVE_INTS:
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        for name in COUNTS:
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {v!r}")
        if self.laplace_moves and self.start not in ("map", "truth"):
            raise ValueError(
                f"laplace_moves needs start 'map' or 'truth' (its Gaussian sits at the MAP point), "
                f"got start {self.start!r}"
            )
        if self.final_rhat is not None and (
            isinstance(self.final_rhat, (bool, np.bool_))
            or not isinstance(self.final_rhat, (int, float, np.floating))
            or not (math.isfinite(self.final_rhat) and self.final_rhat > 1.0)
        ):
            raise ValueError(f"final_rhat must be null or a number > 1, got {self.final_rhat!r}")
        if self.final_rhat is not None and self.final_moves == "nuts":
            raise ValueError("final_rhat extends the ring / random-walk final stage, not final_moves 'nuts'")
        if self.laplace_moves and self.final_moves == "nuts":
            raise ValueError("laplace_moves is a move of the ring / random-walk final stage, not of final_moves 'nuts'")
        for name in ("target_accept", "adapt_rate", "neg_width"):
            v = getattr(self, name)
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.floating)) or not v > 0:
                raise ValueError(f"{name} must be a number > 0, got {v!r}")
        if self.init_scale is not None and (
            isinstance(self.init_scale, (bool, np.bool_))
            or not isinstance(self.init_scale, (int, float, np.floating))
            or not (math.isfinite(self.init_scale) and self.init_scale > 0)
        ):
            raise ValueError(f"init_scale must be null or a finite number > 0, got {self.init_scale!r}")
        for name in ("negative_information", "allow_unconnected"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        for name in ("p_rotate", "p_reflect", "p_trilat"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.floating)) or not 0.0 <= v < 1.0:
                raise ValueError(f"{name} must be a number in [0, 1), got {v!r}")
        if self.p_rotate + self.p_reflect + self.p_trilat >= 1.0:
            raise ValueError(
                f"p_rotate + p_reflect + p_trilat must be < 1 (the rest is the random walk), got "
                f"{self.p_rotate + self.p_reflect + self.p_trilat}"
            )
        if self.n_particles < 2:
            raise ValueError("n_particles must be >= 2 (the variance metric needs several particles)")
        if self.tune_windows * self.tune_window_sweeps > self.sweeps_per_stage and self.sweeps_per_stage > 0:
            raise ValueError(
                f"tune_windows * tune_window_sweeps = {self.tune_windows * self.tune_window_sweeps} "
                f"exceeds sweeps_per_stage = {self.sweeps_per_stage}"
            )
        if self.frame is not None:
            if (
                isinstance(self.frame, (str, bytes))
                or not hasattr(self.frame, "__len__")
                or any(isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, np.integer)) for x in self.frame)
            ):
                raise ValueError(f"frame must be three distinct node indices, got {self.frame!r}")
            f = tuple(int(x) for x in self.frame)
            if len(f) != 3 or len(set(f)) != 3:
                raise ValueError(f"frame must be three distinct node indices, got {self.frame!r}")
            object.__setattr__(self, "frame", f)  # frozen: the normalised tuple
