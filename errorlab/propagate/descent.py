"""Projected Adam over temperature stages: the optimiser of the design kind.

Stage s draws its own common random numbers (``DesignProblem.stage_draws``) and smooths
the indicators at temperature t_s; within a stage every step sees the same draws, so the
objective is a deterministic smooth function of the design. Adam (optax) steps in the
scaled coordinates u in [0, 1]; its state carries over from stage to stage, and the
learning rate decays over all steps on a cosine from its set value to 5 % of it (Adam's
momentum otherwise leaves the iterate oscillating about the optimum). After each step u
is projected onto [0, 1] (the bounds).

Held variables. Adam divides each gradient component by its own running RMS, so a
variable whose gradient is only the sampling noise of the stage's draws would move as
fast as one the objective depends on. Each step therefore holds (does not move) every
variable whose gradient is within HOLD_SE = 2 standard errors of zero, the standard error
being the spread of the samples' shares of the gradient (``influence_gradients``): on
these draws the data cannot tell which way it should go. Near an optimum this also stops
a variable once its gradient is resolved no better than the noise.

A stage ends early at a fixed point (``stage_converged``). The path records every
iterate: the smoothed objective, the hard objective of the same
draws (smooth planner), the penalty, the constraints' rates and the held variables.
``sensitivity`` differentiates the smoothed objective at the optimum (the last stage's
draws and temperature): the gradient per physical unit with its standard error and, by
central differences of that gradient (one-sided at a bound), the Hessian.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..traced import cached, constants_digest
from .optimise import DesignProblem, StageDraws, influence_gradients

CURVATURE_STEP = 0.02  # of each variable's range
HOLD_SE = 2.0  # a variable whose gradient is within this many standard errors of 0 is held
FINAL_LEARNING_RATE = 0.05  # the cosine schedule's last rate, a fraction of the first


class Settings(NamedTuple):
    learning_rate: float  # Adam's step, in units of each variable's range
    iterations: int  # per stage
    temperatures: tuple  # per stage: tau as a fraction of the limit (0 where unused)


class Step(NamedTuple):
    stage: int
    iteration: int
    temperature: float
    values: list  # the design variables, physical units
    objective: float  # smoothed (probability; quantile or mean + k SD in the output's unit)
    hard: float  # the hard objective on the same draws (smooth planner)
    penalty: float
    rates: list  # smoothed rates of the constrained flags
    hard_rates: list
    held: list  # per variable: its gradient was within HOLD_SE standard errors of zero


class Descent(NamedTuple):
    path: list  # [Step], the last one at the final design
    u: np.ndarray  # final scaled coordinates
    jacobian: dict  # d/du of score, penalty, rates (and per_sample), at the final u
    aux: dict  # the final evaluation's aux (numpy)
    draws: StageDraws  # the last stage's
    temperature: float
    scale: float  # the quantile objective's temperature unit (its baseline value)
    gradient_se: np.ndarray  # of the ascent direction, at the final u (scaled units)


def _numpy(tree: dict) -> dict:
    return {k: np.asarray(v) for k, v in tree.items()}


def _step(problem: DesignProblem, stage: int, iteration: int, t: float, u, aux, held) -> Step:
    return Step(stage, iteration, float(t), problem.values(u).tolist(),
                float(aux["objective"]), float(aux["hard"]), float(aux["penalty"]),
                np.atleast_1d(aux["rates"]).tolist(), np.atleast_1d(aux["hard_rates"]).tolist(),
                [bool(h) for h in held])


def ascent_with_se(problem: DesignProblem, jac: dict, aux: dict) -> tuple:
    """(ascent direction, its standard error) in u: d(score - penalty)/du, and the spread
    of the samples' shares of it over sqrt(N)."""
    g = np.asarray(jac["score"]) - np.asarray(jac["penalty"])
    score, penalty = influence_gradients(problem.objective, jac, aux)
    shares = score - penalty
    return g, np.std(shares, axis=0, ddof=1) / np.sqrt(len(shares))


def stage_converged(u, new, g, held) -> bool:
    """A fixed point of the stage: the step moved no variable, and every variable that is
    not held sits at a bound its gradient pushes against (the same draws give the same
    gradient, and Adam's momentum then keeps pointing out of the box, so no later step of
    the stage can move the design)."""
    if np.any(new != u):
        return False
    against = ((u <= 0.0) & (g < 0)) | ((u >= 1.0) & (g > 0))
    return bool(np.all(held | against))


def _adam(learning_rate: float, steps: int):
    """Adam with a cosine-decayed learning rate, as two programs kept on disk
    (``traced``): ``init(u)`` and ``update(u, g, held, state) -> (u, state)``, a step
    along -g (held variables stay) projected onto the unit box. Run op by op, optax's
    update was 27 small programs to trace, lower and look up in every run."""
    import optax

    opt = optax.adam(optax.cosine_decay_schedule(learning_rate, steps,
                                                 alpha=FINAL_LEARNING_RATE))

    def update(u, g, held, state):
        updates, state = opt.update(jnp.where(held, 0.0, -g), state, u)
        updates = jnp.where(held, 0.0, updates)
        return optax.projections.projection_box(optax.apply_updates(u, updates), 0.0, 1.0), \
            state

    # the schedule is held as constants: its settings name the programs
    digest = constants_digest(repr((learning_rate, steps, FINAL_LEARNING_RATE)))
    return cached(opt.init, f"adam_init-{digest}"), cached(update, f"adam_update-{digest}")


def descend(problem: DesignProblem, settings: Settings,
            progress: Callable[[int], None] | None = None) -> Descent:
    """Maximise the smoothed objective from the baseline (see the module doc)."""

    u = jax.device_put(np.asarray(problem.start))
    draws = problem.stage_draws(0)
    scale = 1.0
    if problem.objective.measure == "quantile":  # tau is a fraction of the baseline's
        _, aux = problem.gradient(u, draws.x, 1.0, 1.0)
        scale = float(aux["hard"])
    steps = len(settings.temperatures) * settings.iterations
    init, update = _adam(settings.learning_rate, steps)
    state = init(u)
    path = []
    for stage, t in enumerate(settings.temperatures):
        draws = problem.stage_draws(stage)
        for iteration in range(1, settings.iterations + 1):
            jac, aux = problem.gradient(u, draws.x, t, scale)
            jac, aux = _numpy(jac), _numpy(aux)
            g, se = ascent_with_se(problem, jac, aux)
            held = np.abs(g) <= HOLD_SE * se
            path.append(_step(problem, stage, len(path), t, u, aux, held))
            new, state = update(u, jax.device_put(g), jax.device_put(held), state)
            done = stage_converged(np.asarray(u), np.asarray(new), g, held)
            u = new
            if progress is not None:
                progress(1 + settings.iterations - iteration if done else 1)
            if done:
                break
    t = settings.temperatures[-1]
    jac, aux = problem.gradient(u, draws.x, t, scale)
    jac, aux = _numpy(jac), _numpy(aux)
    g, se = ascent_with_se(problem, jac, aux)
    path.append(_step(problem, len(settings.temperatures) - 1, len(path), t, u, aux,
                      np.abs(g) <= HOLD_SE * se))
    return Descent(path, np.asarray(u), jac, aux, draws, float(t), scale, se)


class Sensitivity(NamedTuple):
    gradient: np.ndarray  # d objective / d variable, per unit (natural sign)
    gradient_se: np.ndarray  # its standard error over the draws (NaN: not estimated)
    hessian: np.ndarray  # d2 objective / d variable_i d variable_j, per unit^2
    penalty_gradient: np.ndarray  # d penalty / d variable, per unit


def sensitivity(problem: DesignProblem, d: Descent) -> Sensitivity:
    """Gradient and Hessian of the smoothed objective at the optimum, per physical unit."""
    sign = 1.0 if problem.objective.maximise else -1.0
    spans = problem.spans
    u = d.u
    h = CURVATURE_STEP
    cols = []
    for j in range(len(u)):
        up, down = u.copy(), u.copy()
        up[j] = min(1.0, u[j] + h)
        down[j] = max(0.0, u[j] - h)
        g_up = np.asarray(problem.gradient(jax.device_put(up), d.draws.x, d.temperature,
                                           d.scale)[0]["score"])
        g_down = np.asarray(problem.gradient(jax.device_put(down), d.draws.x, d.temperature,
                                             d.scale)[0]["score"])
        cols.append((g_up - g_down) / (up[j] - down[j]))
    hessian_u = np.stack(cols, axis=1)
    hessian_u = 0.5 * (hessian_u + hessian_u.T)
    score, _ = influence_gradients(problem.objective, d.jacobian, d.aux)
    se = np.std(score, axis=0, ddof=1) / np.sqrt(len(score)) / spans
    return Sensitivity(sign * d.jacobian["score"] / spans, se,
                       sign * hessian_u / np.outer(spans, spans),
                       d.jacobian["penalty"] / spans)
