"""errorlab: Monte Carlo and autodiff error analysis of a pre-surgical planner for
robot-assisted vitreoretinal surgery.

errorlab computes in float64. The command line and the study runner switch JAX's
float64 mode on; API users call ``errorlab.enable_x64()`` (or set
``JAX_ENABLE_X64=1``) before creating arrays. Importing errorlab changes nothing and
imports nothing heavy: the public names below are loaded on first use (PEP 562), so the
command line can configure XLA's host devices before JAX starts.

The pipeline, in package order: ``model`` (the planner and the truth it runs in:
eye, scene, plan, robot, execute, workflow), ``sources`` (the error sources),
``propagate`` (samplers, statistics, linearisation, chunked execution), ``analyses``
(one module per study kind), ``report``, ``cli``; ``seed`` holds the seed paper's
numbers and findings, ``image`` the Function 1 front end on pictures.
"""

from importlib.metadata import PackageNotFoundError, version

from .lazy import lazy_getattr

try:
    __version__ = version("errorlab")
except PackageNotFoundError:  # running from a source tree
    __version__ = "0.0.0"


def enable_x64() -> None:
    """Switch JAX to float64 (errorlab's numerics assume it). The one switch: the command
    line, the study runner and the tests call it."""
    import jax

    jax.config.update("jax_enable_x64", True)


# name -> module that defines it
_PUBLIC = {
    "make_scenario": "errorlab.model.workflow", "simulate": "errorlab.model.workflow",
    "simulate_jit": "errorlab.model.workflow", "nominal_plan": "errorlab.model.workflow",
    "Scenario": "errorlab.model.workflow", "Trial": "errorlab.model.workflow",
    "Perturbation": "errorlab.model.scene", "TrocarLayout": "errorlab.model.scene",
    "EyeGeometry": "errorlab.model.eye", "FundusImage": "errorlab.model.eye",
    "PlannerConfig": "errorlab.model.plan", "RobotModel": "errorlab.model.robot",
    "Instrument": "errorlab.model.execute",
    "Distribution": "errorlab.sources", "Correlation": "errorlab.sources",
    "normal": "errorlab.sources", "uniform": "errorlab.sources",
    "SOURCES": "errorlab.sources",
    "Problem": "errorlab.propagate.problem", "run_montecarlo": "errorlab.propagate.montecarlo",
    "linearise": "errorlab.propagate.linear",
    "load_study": "errorlab.study", "parse_study": "errorlab.study",
    "run_study": "errorlab.runner", "load_result": "errorlab.tables",
    "InputError": "errorlab.errors", "GeometryError": "errorlab.errors",
}
_ALIASES = {"SOURCES": "REGISTRY"}


__getattr__ = lazy_getattr(globals(), _PUBLIC, _ALIASES)


def __dir__():
    return sorted(list(globals()) + list(_PUBLIC))


__all__ = ["__version__", "enable_x64", *_PUBLIC]
