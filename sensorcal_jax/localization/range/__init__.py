"""Ch.6: probabilistic sensor localization from ranges (PSLP), its baseline, scores and figures.

    from sensorcal_jax.localization.range import PSLPSettings, localize
    post = localize(data, settings=PSLPSettings(n_particles=50), seed=0)

- ``pslp``: the iterative multi-particle MCMC (``localize``, ``localize_batch``, ``PSLPSettings``);
- ``prepare``: a range data set in the algorithm's terms, and the checks that the data fix a frame;
- ``proposals``: ring (rotate / reflect / trilaterate) and patch moves; ``laplace``: the whole-network
  HMC move on the Laplace geometry; ``initial_map``: MDS-MAP + MAP refinement, the global start;
- ``posterior``: ``RangePosterior``, the result that summarises, plots and saves itself;
- ``reference``: the plain NumPy single-site kernel (oracle and benchmark baseline);
- ``baselines``: multi-start weighted least squares;
- ``rss_peers``: the RSS baselines (channel fit, MDS-MAP, ML with the channel estimated jointly) and the
  RSS CRLB with correlated shadowing;
- ``metrics`` (errors, coverage, Cramer-Rao bound), ``metrics_sparse`` (the CRLB of large sparse
  networks), ``plots`` (the chapter's figures).
"""

from ..._lazy import lazy_exports

_EXPORTS = {
    # name -> submodule, imported on first use, so that ``import sensorcal_jax.localization.range.metrics``
    # stays JAX-free (NumPy, SciPy) as it was at the top level
    "PSLPSettings": "pslp",
    "localize": "pslp",
    "localize_batch": "pslp",
    "RangePosterior": "posterior",
    "LeastSquaresResult": "baselines",
    "least_squares_localize": "baselines",
}

__all__ = list(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, globals(), _EXPORTS)
