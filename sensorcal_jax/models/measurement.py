"""Range measurement models (thesis Ch.6): one definition per kind, in one registry.

A *kind* says everything the library needs about a reading r of a pair at true
distance d (all for r >= 0):

=============== ============================== =====================================
kind            reading                        Fisher information I(d)
=============== ============================== =====================================
gaussian_sqrt   r ~ N(d, c d)   (c = 1)        1/(c d) + 1/(2 d^2)
gaussian_const  r ~ N(d, sigma^2)  (sigma = 1) 1/sigma^2
gaussian_prop   r ~ N(d, (k d)^2)  (k = 0.1)   1/(k^2 d^2) + 2/d^2
lognormal       log r ~ N(log d, sigma_log^2)  1/(sigma_log^2 d^2)
                (sigma_log = 0.1)
rss             r ~ N(p0 - 10 n log10 d,       (10 n / (sigma_db ln 10 d))^2
                sigma_db^2), r in dB
                (p0 = -40, n = 2, sigma_db = 6)
=============== ============================== =====================================

``rss`` is the one kind whose reading is not a distance: received power in dB (any sign), with the channel
*known*.  The channel sampled with the positions, shadowing shared by a link's two directions, gains and heavy
tails are :mod:`sensorcal_jax.models.rss`, whose iid Gaussian group term is this kind's ``pair_loglik`` (tested).

``gaussian_sqrt`` is the thesis' simulator (sd = sqrt(d)); ``lognormal`` is
log-normal shadowing of RSSI path loss (``MeasurementModel.from_rssi``).  For the
Gaussian kinds a reading of exactly 0 is a *censored* reading (the simulator
truncates negative draws to 0, thesis Ch.6 footnote 1): it scores
log P(r_raw <= 0 | d) = log Phi(-d / sd(d)).

Each kind is one object of :data:`REGISTRY` with the pieces below (``m`` is the
:class:`MeasurementModel`, which carries the kind's parameters; ``xp`` is
``numpy`` or ``jax.numpy``):

* ``mean(m, d, xp)``, ``variance(m, d, xp)``: moments of an untruncated reading;
  ``scale(m, d, xp)``: the noise scale (sd of r; of log r for ``log_readings``);
* ``logpdf(m, r, d, xp)``: log p(r | d) of one reading (censored at 0 where it applies);
* ``pair_loglik(m, d, w, rbar, q, lsum, xp)``: the sum of log p over a pair's w
  uncensored readings from their statistics (mean rbar, squared deviations q, and
  for ``log_readings`` kinds statistics of log r with lsum = sum log r);
* ``censored_loglik(m, d, count, xp)``: count * log P(reading = 0 | d);
* ``sample(m, rng, d)``: readings for true distances d (NumPy);
* ``range_estimate(m, rbar, w, xp)``: (rho, var) the pair's range estimate from its
  statistics and its variance, for the trilateration proposal;
* ``fisher(m, d)``: I(d) (NumPy, d > 0).

Adding a kind is one class here, one entry in ``REGISTRY``, and its tests.  This
module imports no JAX (``metrics`` uses it); JAX is imported only when ``xp`` is
not NumPy.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
import scipy.special

__all__ = ["MeasurementModel", "KINDS", "RANGE_KINDS", "REGISTRY", "D_FLOOR"]

HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
#: a Gaussian draw at distance d uses sd(max(d, D_FLOOR)) (sd(0) = 0 for two kinds)
D_FLOOR = 1e-3


def _log_ndtr(xp):
    if xp is np:
        return scipy.special.log_ndtr
    import jax.scipy.special  # deferred: the NumPy path (metrics) stays JAX-free

    return jax.scipy.special.log_ndtr


class _Gaussian:
    """r ~ N(d, variance(d)), negative draws truncated to 0 (a reading of 0 is censored)."""

    params: tuple = ()
    log_readings = False

    def mean(self, m, d, xp):
        return d + 0.0 * d

    def logpdf(self, m, r, d, xp):
        sd = self.scale(m, d, xp)
        z = (r - d) / sd
        dens = -xp.log(sd) - HALF_LOG_2PI - 0.5 * z * z
        return xp.where(r <= 0.0, _log_ndtr(xp)(-d / sd), dens)

    def pair_loglik(self, m, d, w, rbar, q, lsum, xp):
        var = self.variance(m, d, xp)
        return -w * (self.log_scale(m, d, var, xp) + HALF_LOG_2PI) - 0.5 * (w * (rbar - d) ** 2 + q) / var

    def censored_loglik(self, m, d, count, xp):
        return xp.where(count > 0, count * _log_ndtr(xp)(-d / xp.sqrt(self.variance(m, d, xp))), 0.0)

    def sample(self, m, rng, d):
        r = d + self.scale(m, np.maximum(d, D_FLOOR), np) * rng.standard_normal(d.shape)
        return np.maximum(r, 0.0)

    def range_estimate(self, m, rbar, w, xp):
        rho = xp.maximum(rbar, 0.0)
        sd = self.scale(m, xp.maximum(rho, 1e-6), xp)
        return rho, sd * sd / xp.maximum(w, 1.0)


class GaussianSqrt(_Gaussian):
    """r ~ N(d, c d): the thesis' simulator (c = 1, sd = sqrt(d))."""

    name, params = "gaussian_sqrt", (("c", 1.0),)

    def scale(self, m, d, xp):
        return xp.sqrt(m.c * d)

    def log_scale(self, m, d, var, xp):
        """log sd from the variance node itself, so autodiff sees one node (the gradient is then exact to before)."""
        return 0.5 * xp.log(var)

    def variance(self, m, d, xp):
        return m.c * d

    def fisher(self, m, d):
        return 1.0 / (m.c * d) + 0.5 / d**2


class GaussianConst(_Gaussian):
    """r ~ N(d, sigma^2)."""

    name, params = "gaussian_const", (("sigma", 1.0),)

    def scale(self, m, d, xp):
        return m.sigma + 0.0 * d

    def log_scale(self, m, d, var, xp):
        return math.log(m.sigma)

    def variance(self, m, d, xp):
        return m.sigma**2 + 0.0 * d

    def fisher(self, m, d):
        return np.full_like(d, 1.0 / m.sigma**2)


class GaussianProp(_Gaussian):
    """r ~ N(d, (k d)^2)."""

    name, params = "gaussian_prop", (("k", 0.1),)

    def scale(self, m, d, xp):
        return m.k * d

    def log_scale(self, m, d, var, xp):
        return math.log(m.k) + xp.log(d)

    def variance(self, m, d, xp):
        return (m.k * d) ** 2

    def fisher(self, m, d):
        return 1.0 / (m.k**2 * d**2) + 2.0 / d**2


class LogNormal:
    """log r ~ N(log d, sigma_log^2); pair statistics are of log r, a reading of 0 is impossible."""

    name, params = "lognormal", (("sigma_log", 0.1),)
    log_readings = True

    def scale(self, m, d, xp):
        return m.sigma_log + 0.0 * d

    def mean(self, m, d, xp):
        return d * math.exp(0.5 * m.sigma_log**2)

    def variance(self, m, d, xp):
        s2 = m.sigma_log**2
        return d * d * math.exp(s2) * math.expm1(s2)

    def logpdf(self, m, r, d, xp):
        s = m.sigma_log
        lr = xp.log(xp.maximum(r, 1e-30))
        return -lr - math.log(s) - HALF_LOG_2PI - 0.5 * ((lr - xp.log(d)) / s) ** 2

    def pair_loglik(self, m, d, w, rbar, q, lsum, xp):
        s = m.sigma_log
        return -lsum - w * (math.log(s) + HALF_LOG_2PI) - 0.5 * (w * (rbar - xp.log(d)) ** 2 + q) / (s * s)

    def censored_loglik(self, m, d, count, xp):
        return 0.0 * d

    def sample(self, m, rng, d):
        return d * np.exp(m.sigma_log * rng.standard_normal(d.shape))

    def range_estimate(self, m, rbar, w, xp):
        rho = xp.exp(rbar)
        sd = rho * m.sigma_log
        return rho, sd * sd / xp.maximum(w, 1.0)

    def fisher(self, m, d):
        return 1.0 / (m.sigma_log**2 * d**2)


class RSS:
    """Received power in dB with a known channel: r ~ N(p0 - 10 n log10 d, sigma_db^2) (log-normal shadowing)."""

    name, params = "rss", (("p0", -40.0), ("n", 2.0), ("sigma_db", 6.0))
    signed = ("p0",)  # received power at 1 m: any sign
    log_readings = False
    real_readings = True  # a reading is any real number (dB), not a distance >= 0

    def mean(self, m, d, xp):
        return m.p0 - 10.0 * m.n * xp.log10(d)

    def scale(self, m, d, xp):
        return m.sigma_db + 0.0 * d

    def variance(self, m, d, xp):
        return m.sigma_db**2 + 0.0 * d

    def logpdf(self, m, r, d, xp):
        z = (r - self.mean(m, d, xp)) / m.sigma_db
        return -math.log(m.sigma_db) - HALF_LOG_2PI - 0.5 * z * z

    def pair_loglik(self, m, d, w, rbar, q, lsum, xp):
        s2 = m.sigma_db**2
        return -w * (math.log(m.sigma_db) + HALF_LOG_2PI) - 0.5 * (w * (rbar - self.mean(m, d, xp)) ** 2 + q) / s2

    def censored_loglik(self, m, d, count, xp):
        return 0.0 * d

    def sample(self, m, rng, d):
        return self.mean(m, np.maximum(d, D_FLOOR), np) + m.sigma_db * rng.standard_normal(d.shape)

    def range_estimate(self, m, rbar, w, xp):
        """The distance at which the mean power is the pair's mean reading, and its delta-method variance."""
        rho = 10.0 ** ((m.p0 - rbar) / (10.0 * m.n))
        sd = rho * math.log(10.0) * m.sigma_db / (10.0 * m.n)
        return rho, sd * sd / xp.maximum(w, 1.0)

    def fisher(self, m, d):
        return (10.0 * m.n / (m.sigma_db * math.log(10.0) * d)) ** 2


#: every measurement kind, by name
REGISTRY = {k.name: k for k in (GaussianSqrt(), GaussianConst(), GaussianProp(), LogNormal(), RSS())}
KINDS = tuple(REGISTRY)
#: the kinds whose reading is a distance (every kind but rss): what range data and the range pipeline take
RANGE_KINDS = tuple(k for k, spec in REGISTRY.items() if not getattr(spec, "real_readings", False))


def _spec(kind):
    spec = REGISTRY.get(kind) if isinstance(kind, str) else None
    if spec is None:
        raise ValueError(f"measurement model kind must be one of {KINDS}, got {kind!r}")
    return spec


def _check_param(name, v, signed=()):
    """A parameter's value: a positive number (any finite number for the kind's ``signed`` ones, e.g. rss' p0)."""
    if isinstance(v, (bool, np.bool_)) or not (isinstance(v, numbers.Real) and math.isfinite(v)):
        raise ValueError(f"measurement model parameter {name} must be a finite number, got {v!r}")
    if name not in signed and not v > 0:
        raise ValueError(f"measurement model parameter {name} must be a positive number, got {v!r}")
    return float(v)


def _sigma_log_from_rssi(sigma_db, path_loss_exponent):
    return float(sigma_db) * math.log(10) / (10 * float(path_loss_exponent))


@dataclass(frozen=True, init=False, repr=False)
class MeasurementModel:
    """A range measurement model: a kind of :data:`REGISTRY` and its parameters.

    ``MeasurementModel("gaussian_const", sigma=2.0)``; a parameter left out takes
    the kind's default, one the kind does not have is a ValueError.  Parameters
    read as attributes (``model.sigma``).  Hashable and equal by value, so it can
    be a static jit argument.
    """

    kind: str
    params: tuple  # ((name, value), ...) in the kind's order

    def __init__(self, kind: str = "gaussian_sqrt", **params):
        spec = _spec(kind)
        names = [n for n, _ in spec.params]
        extra = sorted(set(params) - set(names))
        if extra:
            raise ValueError(f"measurement model {kind!r} takes the parameters {names}, got {extra}")
        object.__setattr__(self, "kind", kind)
        signed = getattr(spec, "signed", ())
        checked = tuple((n, _check_param(n, params.get(n, v), signed)) for n, v in spec.params)
        object.__setattr__(self, "params", checked)

    def __getattr__(self, name):
        for n, v in self.__dict__.get("params", ()):
            if n == name:
                return v
        raise AttributeError(f"{self.__dict__.get('kind')!r} measurement model has no attribute {name!r}")

    def __repr__(self):
        return f"MeasurementModel({self.kind!r}" + "".join(f", {n}={v!r}" for n, v in self.params) + ")"

    @property
    def spec(self):
        """The kind's definition (an object of :data:`REGISTRY`)."""
        return REGISTRY[self.kind]

    @property
    def log_readings(self) -> bool:
        """Whether pair statistics are of log r (and a reading of 0 is impossible)."""
        return self.spec.log_readings

    @classmethod
    def from_config(cls, cfg) -> MeasurementModel:
        """From a kind name, None (the default), or a dict {kind, <its parameters>} (or sigma_db and
        path_loss_exponent for a lognormal model from RSSI)."""
        if isinstance(cfg, str):
            return cls(kind=cfg)
        cfg = dict(cfg or {})
        if "sigma_db" in cfg or "path_loss_exponent" in cfg:
            sdb = cfg.pop("sigma_db", None)
            n = cfg.pop("path_loss_exponent", None)
            if sdb is None or n is None:
                raise ValueError("measurement: lognormal from RSSI needs both sigma_db and path_loss_exponent")
            cfg.setdefault("kind", "lognormal")
            cfg["sigma_log"] = _sigma_log_from_rssi(sdb, n)
        kind = cfg.pop("kind", "gaussian_sqrt")
        unknown = set(cfg) - {n for n, _ in _spec(kind).params}
        if unknown:
            raise ValueError(f"measurement: unknown keys {sorted(unknown)} for kind {kind!r}")
        return cls(kind, **{k: float(v) for k, v in cfg.items()})

    @classmethod
    def from_rssi(cls, sigma_db: float, path_loss_exponent: float) -> MeasurementModel:
        """Log-normal shadowing: sigma_log = sigma_db ln(10) / (10 n) for path-loss exponent n."""
        return cls(kind="lognormal", sigma_log=_sigma_log_from_rssi(sigma_db, path_loss_exponent))

    # -- the kind's pieces, for this model's parameters ------------------------------------
    def sd(self, d, xp=None):
        """Noise scale at distance d: sd of r (of log r for the lognormal kind)."""
        return self.spec.scale(self, d, _xp(xp))

    def mean(self, d, xp=None):
        """E[r | d] of an untruncated reading."""
        return self.spec.mean(self, d, _xp(xp))

    def variance(self, d, xp=None):
        """Var[r | d] of an untruncated reading."""
        return self.spec.variance(self, d, _xp(xp))

    def logpdf(self, r, d, xp=None):
        """log p(r | d), elementwise; xp is jax.numpy (default) or numpy."""
        return self.spec.logpdf(self, r, d, _xp(xp))

    def pair_loglik(self, d, w, rbar, q, lsum, xp=None):
        """Sum of log p(r | d) over a pair's uncensored readings, from their statistics."""
        return self.spec.pair_loglik(self, d, w, rbar, q, lsum, _xp(xp))

    def censored_loglik(self, d, count, xp=None):
        """count * log P(reading = 0 | d) (0 for kinds without censoring)."""
        return self.spec.censored_loglik(self, d, count, _xp(xp))

    def sample(self, rng: np.random.Generator, d) -> np.ndarray:
        """Draw readings for true distances d (Gaussian draws truncated at 0)."""
        return self.spec.sample(self, rng, np.asarray(d, float))

    def range_estimate(self, rbar, w, xp=None):
        """(rho, var): a pair's range estimate from its statistics, and its variance sd(rho)^2 / w."""
        return self.spec.range_estimate(self, rbar, w, _xp(xp))

    def fisher_information(self, d):
        """I(d): Fisher information about d in one reading (NumPy; d > 0)."""
        return self.spec.fisher(self, np.asarray(d, float))


def _xp(xp):
    if xp is not None:
        return xp
    import jax.numpy as jnp  # deferred: the NumPy path (metrics) stays JAX-free

    return jnp
