"""Many plans: the paper's comparison, parameter sweeps, the generated suites, Dask."""
