"""errorlab: Monte Carlo and autodiff error analysis of a pre-surgical planner for
robot-assisted vitreoretinal surgery.

errorlab computes in float64. The command line and the study runner switch JAX's
float64 mode on; API users call ``errorlab.enable_x64()`` (or set
``JAX_ENABLE_X64=1``) before creating arrays. Importing errorlab changes nothing.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("errorlab")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"


def enable_x64() -> None:
    """Switch JAX to float64 (errorlab's numerics assume it)."""
    import jax

    jax.config.update("jax_enable_x64", True)


__all__ = ["__version__", "enable_x64"]
