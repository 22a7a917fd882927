"""The Laplace approximation of a robot log's path density (Ch.7), in whitened increments ``w = (inc - u) / sd``.

At the MAP, ``H`` is the Hessian of ``-log p(path | z, u)`` (Rao-Blackwellized, Eq. 7.4).  Up to
:data:`MAX_DENSE_LAPLACE` path coordinates it is formed by ``jax.hessian`` and factorised by ``eigh``
(a flat or negative direction gets a wide sd); above, column blocks of Hessian-vector products
(memory ``O(P * batch)`` while forming it) and a Cholesky factor ``H = L L^T`` (``eigh`` of a 10k x 10k
matrix takes minutes; a Cholesky tens of seconds), with a diagonal shift if ``H`` is not positive
definite.  The sampler uses it for over-dispersed starts and for its whole-path block moves.

:func:`laplace_log_evidence` is exact for a Gaussian path density; for a non-Gaussian odometry noise (the slip
mixture of ``models.odometry_slip``) it is an approximation, which :func:`importance_log_evidence` (importance
sampling from a multivariate t around the same mode) checks on small logs.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from scipy.linalg import lapack

from ...models import robot as rm

__all__ = [
    "MAX_DENSE_LAPLACE",
    "path_hessian",
    "laplace_sqrt_cov",
    "laplace_draws",
    "hessian_columns",
    "laplace_cholesky",
    "laplace_pcn_factors",
    "laplace_log_evidence",
    "importance_log_evidence",
]


MAX_DENSE_LAPLACE = 3000  # path coordinates up to which H is formed by jax.hessian and factorised by eigh


def _neg_path_logdensity(x, model):
    """-log p(path | z, u) at flattened whitened increments x."""
    u, sd = model.odometry, model.odometry_sd
    return -rm.rb_logdensity(u + sd * x.reshape(u.shape), model)


def _whitened(model, increments):
    """Flattened whitened increments (P,) of ``increments`` (T, d), in the model's dtype."""
    u = model.odometry
    return ((jnp.asarray(increments, u.dtype) - u) / model.odometry_sd).reshape(-1)


_rb_logdensity = jax.jit(rm.rb_logdensity)  # importance_log_evidence's: one program per model shape


@jax.jit
def _hessian(x, model):
    return jax.hessian(_neg_path_logdensity)(x, model)


def path_hessian(model, increments) -> np.ndarray:
    """H (P, P) float64, symmetrised: by ``jax.hessian`` up to MAX_DENSE_LAPLACE coordinates, else
    :func:`hessian_columns`."""
    w = _whitened(model, increments)
    if w.size > MAX_DENSE_LAPLACE:
        return hessian_columns(model, increments)
    H = np.asarray(_hessian(w, model), float)
    return 0.5 * (H + H.T)


def laplace_sqrt_cov(model, increments) -> np.ndarray:
    """A square root S (P, P), S S^T = H^-1, of the Laplace covariance of the path density at ``increments`` in
    whitened units (H the Hessian of -log p(path | z, u); dense, float64; P = T * d)."""
    vals, vecs = np.linalg.eigh(path_hessian(model, increments))
    vals = np.maximum(vals, 1e-6 * max(vals.max(), 1.0))  # a flat or negative direction gets a wide sd
    return vecs / np.sqrt(vals)[None, :]


def laplace_draws(model, increments, n: int, rng, sqrt_cov=None) -> np.ndarray:
    """n draws (T, d, n) of whitened increments from the Laplace approximation N(w*, H^-1) at ``increments``."""
    u, sd = np.asarray(model.odometry), np.asarray(model.odometry_sd)
    w = (np.asarray(increments) - u) / sd
    S = laplace_sqrt_cov(model, increments) if sqrt_cov is None else sqrt_cov
    return (w.reshape(-1, 1) + S @ rng.standard_normal((w.size, n))).reshape(w.shape + (n,))


def hessian_columns(model, increments, batch: int = 128) -> np.ndarray:
    """H (P, P) float64 in whitened units from blocks of ``batch`` Hessian-vector products (forward over reverse),
    symmetrised; what :func:`laplace_cholesky` factorises."""
    u = model.odometry
    w = _whitened(model, increments)
    P = w.size
    H = np.empty((P, P), np.float64)
    for s in range(0, P, batch):
        idx = np.arange(s, s + batch) % P
        E = jnp.zeros((P, batch), u.dtype).at[idx, np.arange(batch)].set(1.0)
        H[:, s : s + batch] = np.asarray(_hvp_columns(w, E, model), np.float64)[:, : min(batch, P - s)]
    return 0.5 * (H + H.T)


@jax.jit
def _hvp_columns(w, E, model):
    g = jax.grad(_neg_path_logdensity)
    return jax.vmap(lambda e: jax.jvp(lambda x: g(x, model), (w,), (e,))[1], in_axes=1, out_axes=1)(E)


def laplace_cholesky(model, increments, batch: int = 128) -> tuple[np.ndarray, float]:
    """(L, shift): the lower Cholesky factor of ``H + shift I`` (float64), the smallest shift in 0, 1e-6, 1e-4, ...
    (relative to the largest diagonal entry) that makes it positive definite."""
    H = hessian_columns(model, increments, batch)
    top = max(float(np.max(np.diag(H))), 1.0)
    for rel in (0.0, 1e-6, 1e-4, 1e-2, 1.0):
        try:
            return np.linalg.cholesky(H + rel * top * np.eye(H.shape[0])), rel * top
        except np.linalg.LinAlgError:
            continue
    raise ValueError(
        "the path density's Hessian at the MAP is not positive definite even after a diagonal shift "
        "of its largest entry: the MAP did not converge (check map_steps) or the log is degenerate"
    )


def laplace_pcn_factors(model, increments, batch: int = 128) -> tuple[np.ndarray, np.ndarray, float]:
    """(S, W, shift) for :func:`mcmc.block.block_pcn_step`: ``S = L^-T`` (a square root of the Laplace covariance,
    upper triangular, by LAPACK ``trtri``) and ``W = L^T`` (its inverse), L from :func:`laplace_cholesky`; both
    stored so that the move multiplies without a transpose (a transposed 10k x 10k product copies the matrix)."""
    L, shift = laplace_cholesky(model, increments, batch)
    inv, info = lapack.dtrtri(L, lower=1)
    if info != 0:
        raise ValueError(f"the Laplace Cholesky factor is singular (LAPACK trtri info {info})")
    return np.ascontiguousarray(inv.T), np.ascontiguousarray(L.T), shift


def laplace_log_evidence(model, increments) -> float:
    """log p(z, u | noise model) by the Laplace approximation of the Rao-Blackwellized path density at
    ``increments`` (its mode): flat priors on the increments and the sensors, as the model's; dense Hessian.
    Comparable across noise models of one log (a data-only check of the noise model: no truth needed)."""
    w = _whitened(model, increments)
    f = float(rm.rb_logdensity(jnp.asarray(increments, model.odometry.dtype), model))
    sign, logdet = np.linalg.slogdet(path_hessian(model, increments))
    if sign <= 0:
        raise ValueError("the Hessian at the mode is not positive definite: not a mode (check the MAP)")
    return (
        f
        + 0.5 * w.size * np.log(2 * np.pi)
        - 0.5 * logdet
        + float(np.sum(np.log(np.asarray(model.odometry_sd, float))))
    )


def importance_log_evidence(
    model, increments, n: int = 100_000, seed: int = 0, df: float = 5.0, inflate: float = 1.5, batch: int = 10_000
) -> dict:
    """log p(z, u | noise model) by importance sampling of the Rao-Blackwellized path density: proposals from a
    multivariate t (``df`` degrees of freedom) centred at ``increments`` (the mode) with ``inflate^2`` times the
    Laplace covariance, in whitened units.  Returns {"log_evidence", "se" (delta-method sd of the estimate),
    "ess" (the weights' effective sample size), "n"}.  The check of :func:`laplace_log_evidence` where the
    density is not Gaussian; the estimate is only as good as the proposal covers the density (watch ``ess``)."""
    from scipy.special import gammaln  # deferred: only the importance-sampling evidence needs it

    u, sd = np.asarray(model.odometry, float), np.asarray(model.odometry_sd, float)
    w0 = ((np.asarray(increments, float) - u) / sd).reshape(-1)
    P = w0.size
    S = laplace_sqrt_cov(model, increments) * inflate
    logdet_S = float(np.linalg.slogdet(S)[1])
    rng = np.random.default_rng(seed)
    f = _rb_logdensity
    logw = []
    for start in range(0, n, batch):
        m = min(batch, n - start)
        g = rng.standard_normal((P, m))
        chi = rng.chisquare(df, m)
        x = w0[:, None] + (S @ g) * np.sqrt(df / chi)[None, :]
        maha = np.sum(g * g, axis=0) * df / chi  # (x - w0)' (S S')^-1 (x - w0)
        logq = (
            gammaln(0.5 * (df + P))
            - gammaln(0.5 * df)
            - 0.5 * P * np.log(df * np.pi)
            - logdet_S
            - 0.5 * (df + P) * np.log1p(maha / df)
        )
        inc = jnp.asarray(u[..., None] + sd[..., None] * x.reshape(u.shape + (m,)), model.odometry.dtype)
        logw.append(np.asarray(f(inc, model), float) - logq)
    lw = np.concatenate(logw)
    top = lw.max()
    wts = np.exp(lw - top)
    mean = wts.mean()
    return {
        "log_evidence": float(top + np.log(mean) + np.sum(np.log(sd))),
        "se": float(wts.std(ddof=1) / np.sqrt(n) / mean),
        "ess": float(wts.sum() ** 2 / np.sum(wts * wts)),
        "n": int(n),
    }
