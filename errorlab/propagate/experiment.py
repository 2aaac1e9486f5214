"""An experiment simulated as it was run: the predictive distribution of the mean and SD
that an experiment of ``trials`` repeats at every target of a scenario would report.

A source's scope (docs/model.md section 11) says how often it is drawn anew: once per
**session** (the whole experiment), once per **trial** (a repeat of the whole process)
or once per **target**. One replicate of the experiment draws each source's standard
normal at its scope, maps the draws through the sources' marginals and copula
(``Problem.draws``), runs the workflow for every (trial, target) and keeps the output
at that target: ``trials x targets`` points, whose mean and SD (ddof 1, pooled over the
targets, as the seed reports them) are one draw of the experiment's statistics. Many
replicates give their predictive distribution; a measured mean and SD are then placed in
it (predictive interval, tail probabilities).

Seeded with ``numpy.random.default_rng(seed)``: the same seed gives the same numbers.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np

from ..outputs import OUTPUT_NAMES
from ..traced import cached
from .problem import Draws, Problem, layout_from_normal

# One compiled program per draws layout and shape (``problem.layout_from_normal``: a
# study's variants share one), kept traced on disk: op by op, the marginals and the
# copula cost 0.1 s per variant of a study in every run.
_from_normal = cached(layout_from_normal, "experiment_draws", static_argnums=(0,))


def _in_layout(draws: Draws, z: np.ndarray) -> np.ndarray:
    """(n, d) normals of the random sources -> (n, layout columns): zeros in the columns
    of sources that are not random here (their fixed values replace them)."""
    names = draws.layout.names
    out = np.zeros(z.shape[:-1] + (len(names),))
    out[..., [names.index(n) for n in draws.names]] = z
    return out


def perturbations_from_normal(problem: Problem, z: np.ndarray) -> np.ndarray:
    """(n, d) standard normals of the problem's random sources -> (n, F) perturbation
    vectors, by the draws program of its layout (the same numbers as
    ``problem.perturbations_from_normal``, one program instead of its operations one by
    one)."""
    draws = problem.draws
    return np.asarray(_from_normal(draws.layout, draws.params(),
                                   jax.device_put(_in_layout(draws, z))))


class ExperimentDraws(NamedTuple):
    """Predictive draws of an experiment's statistics, per output (``OUTPUT_NAMES``)."""

    trials: int
    targets: int
    replications: int
    mean: np.ndarray  # (R, K) the experiment's mean per replicate
    sd: np.ndarray  # (R, K) its SD (ddof 1)


def scoped_normals(names, scopes: dict, replications: int, trials: int, targets: int,
                   rng: np.random.Generator) -> np.ndarray:
    """(R, trials, targets, d) standard normals, column j constant over the axes its
    source's scope does not vary over."""
    shape = {"session": (replications, 1, 1), "trial": (replications, trials, 1),
             "target": (replications, trials, targets)}
    cols = [np.broadcast_to(rng.standard_normal(shape[scopes[n]]),
                            (replications, trials, targets)) for n in names]
    return np.stack(cols, axis=-1) if cols else np.zeros((replications, trials, targets, 0))


def simulate_experiment(problem: Problem, scopes: dict, trials: int, replications: int,
                        seed: int, chunk_size: int = 16384) -> ExperimentDraws:
    """``replications`` runs of an experiment of ``trials`` x (the scenario's targets)."""
    t = int(np.asarray(problem.scenario.targets_deg).shape[0])
    rng = np.random.default_rng(seed)
    z = scoped_normals(problem.random_names, scopes, replications, trials, t, rng)
    x = perturbations_from_normal(problem, z.reshape(-1, z.shape[-1]))
    return experiment_statistics(problem, x, replications, trials, chunk_size)


def simulate_experiment_ahead(problem: Problem, trials: int, replications: int) -> None:
    """Make ``simulate_experiment``'s draws program ready in the background (``traced``)."""
    t = int(np.asarray(problem.scenario.targets_deg).shape[0])
    draws = problem.draws
    _from_normal.ahead(draws.layout, draws.params(),
                       jax.device_put(np.zeros((replications * trials * t,
                                                len(draws.layout.columns)))))


def experiment_statistics(problem: Problem, x: np.ndarray, replications: int, trials: int,
                          chunk_size: int = 16384) -> ExperimentDraws:
    """The experiment's mean and SD per replicate from its perturbation rows x
    (R * trials * targets, F), ordered replicate, trial, target."""
    t = int(np.asarray(problem.scenario.targets_deg).shape[0])
    own = np.tile(np.arange(t), replications * trials)  # each row's own target
    points = problem.evaluate_own_targets(x, own, chunk_size)  # (R * trials * t, K)
    points = points.reshape(replications, trials * t, -1)
    return ExperimentDraws(trials, t, replications, points.mean(axis=1),
                           points.std(axis=1, ddof=1))


class PredictiveCheck(NamedTuple):
    """Where a measured statistic falls in its predictive distribution."""

    measured: float
    predicted_median: float
    interval: list  # [low, high]: the central predictive interval
    level: float  # of the interval
    p_below: float  # P(predicted <= measured)
    p_two_sided: float  # 2 min(p_below, 1 - p_below)
    verdict: str  # "inside", "below" or "above" the interval


def predictive_check(draws: np.ndarray, measured: float, level: float) -> PredictiveCheck:
    lo, med, hi = np.quantile(draws, [(1 - level) / 2, 0.5, (1 + level) / 2])
    p = float(np.mean(draws <= measured))
    verdict = "inside" if lo <= measured <= hi else ("below" if measured < lo else "above")
    return PredictiveCheck(float(measured), float(med), [float(lo), float(hi)], level, p,
                           float(min(1.0, 2 * min(p, 1 - p))), verdict)


def output_index(name: str) -> int:
    return OUTPUT_NAMES.index(name)
