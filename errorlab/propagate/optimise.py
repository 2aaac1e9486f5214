"""Design by gradient through the Monte Carlo: the engine of the design kind.

A design is a point of a box of scenario parameters (``Variable``: the trocar ring
radius, each trocar's clock offset, the centre of the robot's initial tilt range, the eye
tilt limit, the visible half-angle, the actuator lever and stroke). ``DesignProblem``
evaluates the objective over a set of planning cases (``Cases``: the scenario's targets
planned together, or the points of a fundus region each planned as its own target, with
weights) on draws of the study's error sources.

* Smooth path (the optimisation): the planner's discrete choices are replaced by their
  smooth alternatives (``trocar_selection = "soft"``, ``initial_position = "exact"``),
  the indicators by sigmoids at a temperature (``propagate.smooth``), and the gradient is
  forward-mode autodiff (``jax.jacfwd``) of the smoothed sample objective on common random
  numbers: the same draws for every step of a stage, new draws and a lower temperature
  for the next stage.
* Discrete path (what is reported): the scenario's own planner (by default the seed's:
  the nearest trocar, the grid search of the initial position) and the hard indicators.

``descent.descend`` runs projected Adam (optax) in coordinates scaled to the box,
u = (value - low) / (high - low) in [0, 1], so one learning rate suits variables of every
unit; the bounds are enforced by projecting u onto [0, 1] after every step.
``influence_gradients`` splits the gradient into each sample's share, whose spread gives
the gradient's standard error over the draws.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import traced
from ..model.scene import perturbation_from_vector
from ..model.workflow import Scenario, simulate
from ..outputs import BY_NAME, FLAG_NAMES, index
from .chunks import map_chunks
from .margins import MARGIN_COUNT, flag_margins
from .montecarlo import BLOCK, draw_blocks
from .problem import Draws, trial_arrays
from .smooth import (
    BIAS_BINS,
    BOUND_WINDOW,
    smoothed_all,
    smoothed_quantile,
    spec_margin,
)

# Design variables: study key -> (Scenario attribute, field, unit). Trocar offsets are
# one variable per trocar, named "trocars.offsets_deg[i]".
VARIABLE_FIELDS = {
    "trocars.ring_radius_mm": ("layout", "ring_radius_mm", "mm"),
    "trocars.offsets_deg": ("layout", "offsets_deg", "deg"),
    "planner.theta_ini_deg": ("planner", "theta_ini_deg", "deg"),
    "planner.tilt_limit_deg": ("planner", "tilt_limit_deg", "deg"),
    "planner.visible_half_angle_deg": ("planner", "visible_half_angle_deg", "deg"),
    "robot.lever_mm": ("robot", "lever_mm", "mm"),
    "robot.stroke_mm": ("robot", "stroke_mm", "mm"),
}
MEASURES = ("probability", "quantile", "mean_sd")


class Variable(NamedTuple):
    name: str  # "trocars.ring_radius_mm", "trocars.offsets_deg[1]", ...
    unit: str
    low: float
    high: float
    start: float  # the scenario's value (the baseline)

    @property
    def field(self) -> str:
        return self.name.split("[")[0]

    @property
    def span(self) -> float:
        return self.high - self.low


def scenario_value(scenario: Scenario, name: str) -> float:
    """The scenario's value of design variable ``name``."""
    part, key, _ = VARIABLE_FIELDS[name.split("[")[0]]
    value = getattr(getattr(scenario, part), key)
    if "[" in name:
        value = value[int(name.split("[")[1].rstrip("]"))]
    return float(value)


def design_scenario(scenario: Scenario, variables, values) -> Scenario:
    """``scenario`` with the design variables set to ``values`` (traceable: the parts are
    frozen pytrees whose checks skip tracers)."""
    changes: dict[str, dict] = {"layout": {}, "planner": {}, "robot": {}}
    offsets = list(scenario.layout.offsets_deg)
    for i, v in enumerate(variables):
        part, key, _ = VARIABLE_FIELDS[v.field]
        if key == "offsets_deg":
            offsets[int(v.name.split("[")[1].rstrip("]"))] = values[i]
        else:
            changes[part][key] = values[i]
    changes["layout"]["offsets_deg"] = tuple(offsets)
    return dataclasses.replace(scenario, **{part: dataclasses.replace(getattr(scenario, part),
                                                                       **kw)
                                            for part, kw in changes.items() if kw})


class Cases(NamedTuple):
    """Planning cases: case c plans targets_deg[c] (T targets) around centres_deg[c];
    weights (C, T) sum to 1 (the target distribution)."""

    targets_deg: np.ndarray  # (C, T, 2)
    centres_deg: np.ndarray  # (C, 2)
    weights: np.ndarray  # (C, T)


class Objective(NamedTuple):
    measure: str  # probability / quantile / mean_sd
    outputs: tuple  # output names
    limits: tuple  # probability: |output| <= limit for every output
    level: float  # quantile: its level
    k: float  # mean_sd: mean + k SD
    constraints: tuple  # ((flag, largest rate), ...)
    penalty: float  # weight of the squared rate excess

    @property
    def maximise(self) -> bool:
        return self.measure == "probability"

    @property
    def unit(self) -> str:
        return "" if self.maximise else BY_NAME[self.outputs[0]].unit

    @property
    def flags(self) -> tuple:
        return tuple(f for f, _ in self.constraints)


def discrete_chunk(per_sample: int) -> int:
    """Draws per call of the discrete (verification) program for ``per_sample`` case x
    target evaluations a draw: about 2^21 evaluations a call, 64 to 4 096 draws."""
    return int(min(4096, max(64, (2**21 // per_sample) // 64 * 64)))


def _case_samples(scenario, targets, centre, x, columns, flags):
    """(outputs (N, T, K), flags (N, T, F), margins (N, T, M)) of one case."""
    s = dataclasses.replace(scenario, targets_deg=targets, centre_deg=centre)
    nominal = simulate(s).plan.trocar_index

    def one(v):
        perturbation = perturbation_from_vector(v)
        trial = simulate(s, perturbation)
        outs, fl = trial_arrays(trial, nominal)
        return outs[:, columns], fl, flag_margins(s, perturbation, trial, flags)

    return jax.vmap(one)(x)


def weighted_quantile_jnp(values: jax.Array, weights: jax.Array, level: float) -> jax.Array:
    """The hard weighted quantile (the smallest y with F(y) >= level), on the device."""
    order = jnp.argsort(values)
    cum = jnp.cumsum(weights[order]) / jnp.sum(weights)
    i = jnp.minimum(jnp.searchsorted(cum, level), values.shape[0] - 1)
    return values[order][i]


class StageDraws(NamedTuple):
    x: jax.Array  # (N, F)
    stage: int


@dataclasses.dataclass(frozen=True, eq=False)
class DesignProblem:
    """The objective of a design study on one side (the scenario's side is static)."""

    scenario: Scenario  # the baseline, as the study gives it (its planner is reported)
    cases: Cases
    variables: tuple  # (Variable, ...)
    objective: Objective
    draws: Draws
    samples: int
    seed: int

    @property
    def lows(self) -> np.ndarray:
        return np.array([v.low for v in self.variables])

    @property
    def spans(self) -> np.ndarray:
        return np.array([v.span for v in self.variables])

    def values(self, u) -> np.ndarray:
        """Physical values of scaled coordinates u."""
        return self.lows + np.asarray(u) * self.spans

    def scaled(self, values) -> np.ndarray:
        return (np.asarray(values, dtype=float) - self.lows) / self.spans

    @property
    def start(self) -> np.ndarray:
        return self.scaled([v.start for v in self.variables])

    def smooth_scenario(self) -> Scenario:
        sc = self.scenario
        return dataclasses.replace(
            sc, planner=dataclasses.replace(sc.planner, trocar_selection="soft"),
            robot=dataclasses.replace(sc.robot, initial_position="exact"))

    def _samples(self, scenario, u, x):
        sc = design_scenario(scenario, self.variables,
                             jnp.asarray(self.lows) + u * jnp.asarray(self.spans))
        columns = tuple(index(o) for o in self.objective.outputs)
        run = jax.vmap(_case_samples, in_axes=(None, 0, 0, None, None, None))
        return run(sc, jnp.asarray(self.cases.targets_deg), jnp.asarray(self.cases.centres_deg),
                   x, columns, self.objective.flags)

    # --- the smooth objective -----------------------------------------------------------

    def _value(self, u, x, temperature, scale):
        """(rows, aux): what is differentiated and what is only reported. Rows: the score
        (the objective, signed to be maximised), the penalty, the smoothed rates, and each
        sample's terms ("influence", "influence_rates") whose derivatives average to the
        score's and the rates' (their spread over the draws is the gradient's standard
        error; forward mode costs the same for any number of rows)."""
        y, fl, m = self._samples(self.smooth_scenario(), u, x)
        n = y.shape[1]
        w_case = jnp.asarray(self.cases.weights)[:, None, :]  # (C, 1, T), sum 1
        w = w_case / n
        obj = self.objective
        if obj.measure == "probability":
            rows, aux = self._probability(y, w_case, temperature)
        elif obj.measure == "quantile":
            rows, aux = self._quantile(y, w, w_case, temperature * scale)
        else:
            rows, aux = self._mean_sd(y, w_case)
        rates, per_sample_rates, hard_rates = self._rates(fl, m, w_case, temperature)
        excess = jnp.maximum(rates - jnp.asarray([r for _, r in obj.constraints]), 0.0)
        penalty = obj.penalty * jnp.sum(excess**2)
        aux.update(rates=rates, hard_rates=hard_rates, penalty=penalty,
                   penalty_slope=2.0 * obj.penalty * excess)
        rows.update(penalty=penalty, rates=rates, influence_rates=per_sample_rates)
        return rows, aux

    def _probability(self, y, w_case, temperature):
        limits = jnp.asarray(self.objective.limits)
        soft, hard = smoothed_all(spec_margin(y, limits), temperature)
        per_sample = jnp.sum(w_case * soft, axis=(0, 2))  # (N,): pooled over the cases
        hard_per_sample = jnp.sum(w_case * hard, axis=(0, 2))
        difference = per_sample - hard_per_sample
        score = jnp.mean(per_sample)
        aux = dict(objective=score, hard=jnp.mean(hard_per_sample), bias=jnp.mean(difference),
                   bias_sd=jnp.std(difference, ddof=1),
                   density=_window_histograms(y, w_case / y.shape[1], limits, temperature),
                   influence_scale=jnp.ones(()))
        return dict(score=score, influence=per_sample), aux

    def _quantile(self, y, w, w_case, tau):
        a = jnp.abs(y[..., 0])
        values, weights = a.ravel(), jnp.broadcast_to(w, a.shape).ravel()
        q = smoothed_quantile(values, weights, self.objective.level, tau)
        hard = weighted_quantile_jnp(values, weights, self.objective.level)
        q_star = jax.lax.stop_gradient(q)
        # d q = -d F(q*) / F'(q*): each sample's smoothed CDF at q*, and F'(q*)
        cdf = jnp.sum(w_case * jax.nn.sigmoid((q_star - a) / tau), axis=(0, 2))
        s = jax.nn.sigmoid((q_star - values) / tau)
        slope = jax.lax.stop_gradient(jnp.sum(weights * s * (1.0 - s)) / tau)
        aux = dict(objective=q, hard=hard, bias=q - hard, bias_sd=jnp.zeros(()),
                   density=_window_histograms(y, w, (hard,), tau / hard),
                   influence_scale=slope)
        return dict(score=-q, influence=cdf), aux

    def _mean_sd(self, y, w_case):
        a = jnp.abs(y[..., 0])
        first = jnp.sum(w_case * a, axis=(0, 2))  # (N,) per-sample pooled moments
        second = jnp.sum(w_case * a * a, axis=(0, 2))
        mean = jnp.mean(first)
        sd = jnp.sqrt(jnp.maximum(jnp.mean(second) - mean**2, 0.0))
        value = mean + self.objective.k * sd
        aux = dict(objective=value, hard=value, bias=jnp.zeros(()), bias_sd=jnp.zeros(()),
                   density=jnp.zeros((1, BIAS_BINS)),
                   influence_scale=jnp.stack([mean, sd]))
        return dict(score=-value, influence=jnp.stack([first, second], axis=-1)), aux

    def _rates(self, fl, m, w_case, temperature):
        """Smoothed rates of the constrained flags (pooled, weighted), per sample (N, R),
        and the hard rates."""
        per_sample, hard, col = [], [], 0
        for flag, _ in self.objective.constraints:
            width = MARGIN_COUNT[flag]
            soft_ok, _ = smoothed_all(m[..., col:col + width], temperature)
            col += width
            per_sample.append(jnp.sum(w_case * (1.0 - soft_ok), axis=(0, 2)))
            hard.append(jnp.mean(jnp.sum(w_case * fl[..., FLAG_NAMES.index(flag)],
                                         axis=(0, 2))))
        if not per_sample:
            return jnp.zeros(0), jnp.zeros((fl.shape[1], 0)), jnp.zeros(0)
        per_sample = jnp.stack(per_sample, axis=-1)
        return jnp.mean(per_sample, axis=0), per_sample, jnp.stack(hard)

    @functools.cached_property
    def gradient(self):
        """({score, penalty, rates[, per_sample]}: their derivatives in u, aux) at (u, x,
        temperature, scale), compiled once per problem and kept traced on disk
        (``errorlab.traced``). Ascent: score - penalty."""
        return traced.cached(jax.jacfwd(self._value, has_aux=True),
                             f"design_gradient-{self._constants_digest}")

    @functools.cached_property
    def _constants_digest(self) -> str:
        """A hash of what the programs hold as constants (the scenario's arrays and
        static fields, the cases, variables and objective): it names them on disk."""
        return traced.constants_digest(repr((self.variables, self.objective)),
                                       self.scenario, self.cases)

    # --- the discrete path -----------------------------------------------------------------

    def _discrete(self, u, x):
        y, fl, _ = self._samples(self.scenario, u, x)
        return jnp.moveaxis(y, 1, 0), jnp.moveaxis(fl, 1, 0)

    @property
    def chunk(self) -> int:
        return discrete_chunk(int(np.prod(self.cases.weights.shape)))

    def discrete(self, u, x) -> tuple[np.ndarray, np.ndarray]:
        """(outputs (N, C, T, K), flags (N, C, T, F)) with the scenario's own planner."""
        u = jax.device_put(np.asarray(u, dtype=float))
        return map_chunks(lambda part: self._discrete_jit(u, jax.device_put(part)),
                          np.asarray(x), self.chunk)

    @functools.cached_property
    def _discrete_jit(self):
        return traced.cached(self._discrete, f"design_discrete-{self._constants_digest}")

    def stage_draws(self, stage: int) -> StageDraws:
        """The common random numbers of a stage: its own blocks of the study's stream."""
        nb = math.ceil(self.samples / BLOCK)
        x = draw_blocks(self.draws, np.arange(stage * nb, (stage + 1) * nb), self.seed)
        return StageDraws(x[:self.samples], stage)



def _window_histograms(y, w, limits, temperature):
    """(K, BIAS_BINS) weighted histogram of |y_k| within BOUND_WINDOW tau of each limit."""
    rows = []
    for k, limit in enumerate(limits):
        tau = temperature * limit
        edges = jnp.linspace(limit - BOUND_WINDOW * tau, limit + BOUND_WINDOW * tau,
                             BIAS_BINS + 1)
        values = jnp.abs(y[..., k]).ravel()
        weights = jnp.broadcast_to(w, y.shape[:-1]).ravel()
        mass, _ = jnp.histogram(values, bins=edges, weights=weights)
        rows.append(mass / (edges[1] - edges[0]))
    return jnp.stack(rows)


def influence_gradients(objective: Objective, jac: dict, aux: dict) -> tuple:
    """(score (N, D), penalty (N, D)): each sample's share of the score's and the penalty's
    gradient in u, whose means are the gradients (delta method for the quantile and for
    mean + k SD; see ``DesignProblem._value``)."""
    g = np.asarray(jac["influence"])
    if objective.measure == "quantile":  # d(-q) = dF(q*) / F'(q*)
        score = g / float(aux["influence_scale"])
    elif objective.measure == "mean_sd":  # d(-(m + k sd)), sd = sqrt(E a^2 - m^2)
        mean, sd = (float(v) for v in aux["influence_scale"])
        dm, d2 = g[:, 0, :], g[:, 1, :]
        dsd = (d2 - 2.0 * mean * dm) / (2.0 * sd) if sd > 0 else np.zeros_like(dm)
        score = -(dm + objective.k * dsd)
    else:
        score = g
    slopes = np.asarray(aux["penalty_slope"])
    penalty = np.einsum("r,nrd->nd", slopes, np.asarray(jac["influence_rates"])) \
        if slopes.size else np.zeros_like(score)
    return score, penalty
