"""sensorcal_jax: probabilistic inference for sensor network self-calibration (JAX).

    import sensorcal_jax as sc
    data = sc.sim.simulate_range_network(seed=0)
    post = sc.localization.localize(data, seed=0)
    post.summary(); post.plot(); post.to_netcdf("posterior.nc")
"""
__version__ = "0.1.0"
