"""Test configuration: float64 on, as at every errorlab entry point."""

import jax

jax.config.update("jax_enable_x64", True)
