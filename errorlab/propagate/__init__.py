"""Monte Carlo error propagation: samplers, streaming statistics and sensitivity indices."""
