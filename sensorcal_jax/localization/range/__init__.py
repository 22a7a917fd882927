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
- ``metrics`` (errors, coverage, Cramer-Rao bound), ``metrics_sparse`` (the CRLB of large sparse
  networks), ``plots`` (the chapter's figures).
"""

from .baselines import LeastSquaresResult, least_squares_localize
from .posterior import RangePosterior
from .pslp import PSLPSettings, localize, localize_batch

__all__ = [
    "PSLPSettings",
    "localize",
    "localize_batch",
    "RangePosterior",
    "LeastSquaresResult",
    "least_squares_localize",
]
