"""An error-propagation problem: a scenario, the distribution of every error source,
their correlation, and the outputs that propagation reports.

The model for ONE perturbation is ``errorlab.model.workflow.simulate``; this module vmaps
it and maps standard-normal or uniform draws to perturbations through the sources'
marginals and a Gaussian copula (``Draws``). Sources not named are fixed at zero. The
outputs and flags are those of ``errorlab.outputs``, in its order.

Compilation: the model is one module-level jit (``evaluate_jit``), shared by every
problem whose scenario has the same structure, and a program of some of its outputs
alone (``evaluate_columns_jit``, the tolerance search's). The random draws are compiled
per ``DrawLayout`` (the sources drawn and their kinds; the parameters are arguments:
``layout_from_normal``), so a study's variants share one program
(``Problem.draw_columns``); the unit-cube draws per ``Draws`` (a hashable value: equal
distributions share one compiled function).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtri

from ..model.fastmath import ndtr
from ..model.scene import PERTURBATION_FIELDS, perturbation_from_vector
from ..model.workflow import Scenario, nominal_plan, simulate
from ..sources import Correlation, Distribution, check_correlation, get_source
from ..traced import cached


class Evaluation(NamedTuple):
    outputs: jnp.ndarray  # (n, T, K) in OUTPUT_NAMES order
    flags: jnp.ndarray  # (n, T, F) bool in FLAG_NAMES order


def trial_arrays(trial, nominal_index):
    """(outputs (T, K), flags (T, F)) of one trial, in the vocabulary's order; a flag or
    output of the whole trial (the tilt, the visible centre) is repeated per target."""
    p, o = trial.plan, trial.outcome
    t = p.theta2_deg.shape[-1]

    def per_target(x):
        return jnp.broadcast_to(jnp.asarray(x)[..., None], x.shape + (t,))

    outs = jnp.stack([o.theta2_error_deg, o.theta4_error_deg, o.depth_error_mm,
                      o.tip_error_mm, o.tip_gap_mm, per_target(o.visible_centre_error_mm)],
                     axis=-1)
    flags = jnp.stack([
        per_target(p.trocar_index != nominal_index), p.outside_working_angle,
        o.outside_visible, per_target(p.tilt_limited), per_target(p.theta_ini_limited),
        per_target(p.initial_position_at_limit), o.misses_retina, p.depth_out_of_range,
    ], axis=-1)
    return outs, flags


def evaluate_scenario(scenario: Scenario, nominal_index, x) -> Evaluation:
    """Outputs and flags of the workflow for perturbation vectors x (n, F)."""
    def one(v):
        return trial_arrays(simulate(scenario, perturbation_from_vector(v)), nominal_index)

    outs, flags = jax.vmap(one)(x)
    return Evaluation(outs, flags)


class DrawLayout(NamedTuple):
    """The columns of compiled draws, ((source, kind, constant), ...) in registry order
    (``layout_column``), and the copula's Cholesky rows (None: independent). Hashable:
    a static argument."""

    columns: tuple
    cholesky: tuple | None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _, _ in self.columns)


def layout_column(name: str, dist: Distribution) -> tuple:
    """(name, kind, constant) of a random source's column: a truncated normal is kept
    whole as a constant of the program, since XLA folds its bounds' normal CDFs at
    compile time, which an argument's would not be (its draws would differ from the
    constant program's by about 1e-13 relative); the other kinds' parameters are
    arguments (``DrawParams``)."""
    return (name, dist.kind, dist if dist.kind == "truncnormal" else None)


class DrawParams(NamedTuple):
    """Arrays a compiled draws program takes: per column of its ``DrawLayout`` the
    marginal's mean, sd, low, high and whether the source is random in this problem;
    per perturbation field the value it has where it is not random."""

    mean: np.ndarray
    sd: np.ndarray
    low: np.ndarray
    high: np.ndarray
    random: np.ndarray  # bool
    fixed: np.ndarray  # (F,)


# the parameters of a column whose source is not random in a problem: any valid ones
_PLACEHOLDER = {"normal": Distribution("normal", sd=1.0),
                "uniform": Distribution("uniform", low=0.0, high=1.0),
                "truncnormal": Distribution("uniform", low=0.0, high=1.0)}


def _marginal(column: tuple, p: DrawParams, j: int, z):
    """``Distribution.from_normal`` of column j, its parameters from p (the same
    operations in the same order, so the same numbers)."""
    _, kind, constant = column
    if constant is not None:
        return constant.from_normal(z)
    if kind == "normal":
        return p.mean[j] + p.sd[j] * z
    return p.low[j] + (p.high[j] - p.low[j]) * ndtr(z)  # uniform


def layout_from_normal(layout: DrawLayout, params: DrawParams, z):
    """(n, len(layout.columns)) standard normals -> (n, F) perturbation vectors: what
    ``Draws.from_normal`` computes, with the distributions' parameters as arrays, so
    that problems whose draws share a layout (a study's variants) share one compiled
    program. A column whose source is not random in the problem gives its field's fixed
    value."""
    z = jnp.asarray(z)
    if layout.cholesky is not None:
        z = z @ jnp.asarray(np.array(layout.cholesky)).T
    column = {name: j for j, name in enumerate(layout.names)}
    cols = []
    for i, n in enumerate(PERTURBATION_FIELDS):
        if n in column:
            j = column[n]
            drawn = _marginal(layout.columns[j], params, j, z[..., j])
            cols.append(jnp.where(params.random[j], drawn, params.fixed[i]))
        else:
            cols.append(jnp.broadcast_to(params.fixed[i], z.shape[:-1]))
    # Materialised, as in ``Draws.from_normal``.
    return jax.lax.optimization_barrier(jnp.stack(cols, axis=-1))


def shared_draw_columns(parts, correlation=None) -> tuple | None:
    """The ``Problem.draw_columns`` of problems with these distributions ({source:
    Distribution} each: a study's and its variants'): their random sources'
    ``layout_column``, in registry order. None where they share no draws program: one
    part, a correlation (its Cholesky factor is a constant of the program), or a source
    that is of two kinds, or a truncated normal of two shapes (a constant)."""
    if correlation is not None or len(parts) < 2:
        return None
    columns: dict = {}
    for dists in parts:
        for n, d in dists.items():
            if d.random and columns.setdefault(n, layout_column(n, d)) != layout_column(n, d):
                return None
    return tuple(columns[n] for n in PERTURBATION_FIELDS if n in columns)


# Module-level, so every problem with a scenario of the same structure (static fields,
# shapes) shares one compiled model: the distributions only enter the draws.
evaluate_jit = cached(evaluate_scenario, "evaluate")


@dataclasses.dataclass(frozen=True)
class Draws:
    """How standard normals (or unit-cube points) become perturbation vectors: the
    marginals of the random sources (in registry order, the columns of z and u), the
    values of the fixed ones, and the Cholesky factor of the copula's correlation.
    Hashable, so it is a static argument of the compiled draws."""

    random: tuple  # ((name, Distribution), ...) in registry order
    fixed: tuple  # (value per registry source; 0 where not named)
    cholesky: tuple | None  # rows of the lower Cholesky factor over the random sources
    # The columns of the compiled draws (``layout``, ``DrawLayout.columns``): the random
    # sources of every part of a study (its variants'), so that the parts share one
    # compiled program. None: this problem's random sources.
    columns: tuple | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.random)

    @property
    def layout(self) -> DrawLayout:
        """The static half of the compiled draws (``layout_from_normal``)."""
        columns = self.columns if self.columns is not None else tuple(
            layout_column(n, d) for n, d in self.random)
        return DrawLayout(columns, self.cholesky)

    def params(self) -> DrawParams:
        """The dynamic half: each column's parameters (placeholders where the column's
        source is not random in this problem: its field's fixed value replaces it)."""
        dist = dict(self.random)
        columns = self.layout.columns
        cols = [dist.get(n, _PLACEHOLDER[kind]) for n, kind, _ in columns]
        return DrawParams(*(np.array([getattr(d, a) for d in cols], dtype=float)
                            for a in ("mean", "sd", "low", "high")),
                          np.array([n in dist for n, _, _ in columns], dtype=bool),
                          np.array(self.fixed, dtype=float))

    def from_normal(self, z):
        """(n, d) independent standard normals -> (n, F) perturbation vectors."""
        z = jnp.asarray(z)
        if self.cholesky is not None:
            z = z @ jnp.asarray(np.array(self.cholesky)).T
        column = {name: (j, dist) for j, (name, dist) in enumerate(self.random)}
        cols = [column[n][1].from_normal(z[..., column[n][0]]) if n in column
                else jnp.full(z.shape[:-1], self.fixed[i])
                for i, n in enumerate(PERTURBATION_FIELDS)]
        # Materialised: fused into the model, XLA recomputes the draws in every consumer
        # of a source (25 % of a Monte Carlo step in ``errorlab bench``).
        return jax.lax.optimization_barrier(jnp.stack(cols, axis=-1))

    def from_unit(self, u):
        """(n, d) points of the unit cube (QMC) -> (n, F) perturbation vectors."""
        return self.from_normal(ndtri(jnp.asarray(u)))


@dataclasses.dataclass(frozen=True)
class Problem:
    """Scenario + source distributions (+ correlation) to propagate.

    distributions : {source name: Distribution}; unnamed sources are fixed at 0.
    correlation : optional Correlation between named random sources.
    """

    scenario: Scenario
    distributions: dict
    correlation: Correlation | None = None
    # The columns of the compiled draws (``Draws.columns``): ``draw_columns`` of every
    # part of a study, so that its variants share one draws program. None: its own.
    draw_columns: tuple | None = None
    nominal_trocar: int = dataclasses.field(init=False, repr=False, compare=False)

    def __post_init__(self):
        for name, dist in self.distributions.items():
            get_source(name)
            if not isinstance(dist, Distribution):
                raise TypeError(f"distribution of {name!r} must be a Distribution")
        if self.correlation is not None:
            check_correlation(self.correlation)
            for n in self.correlation.names:
                if n not in self.random_names:
                    raise ValueError(f"correlated source {n!r} has no random distribution "
                                     "(allowed: sources with sd > 0 or a range)")
        if self.draw_columns is not None:
            own = [layout_column(n, self.distributions[n]) for n in self.random_names]
            if not all(c in self.draw_columns for c in own) or self.correlation is not None:
                raise ValueError("draw_columns must hold every random source with its kind, "
                                 "and the sources must be uncorrelated")
        # The nominal trocar, once, outside any trace (the compiled nominal plan is shared
        # with nominal_plan()).
        object.__setattr__(self, "nominal_trocar",
                           int(nominal_plan(self.scenario).trocar_index))

    @property
    def random_names(self) -> tuple[str, ...]:
        """Random sources in registry order (the columns of z and u)."""
        return tuple(n for n in PERTURBATION_FIELDS
                     if n in self.distributions and self.distributions[n].random)

    @property
    def dimension(self) -> int:
        return len(self.random_names)

    def nominal_vector(self) -> np.ndarray:
        """The perturbation at every source's expectation (the linearisation point)."""
        x = np.zeros(len(PERTURBATION_FIELDS))
        for i, n in enumerate(PERTURBATION_FIELDS):
            if n in self.distributions:
                x[i] = self.distributions[n].expectation
        return x

    @property
    def draws(self) -> Draws:
        fixed = np.zeros(len(PERTURBATION_FIELDS))
        for i, n in enumerate(PERTURBATION_FIELDS):
            d = self.distributions.get(n)
            if d is not None and not d.random:
                fixed[i] = d.value if d.kind == "fixed" else d.mean
        names = self.random_names
        chol = None
        if self.correlation is not None:
            c = np.eye(len(names))
            idx = [names.index(n) for n in self.correlation.names]
            c[np.ix_(idx, idx)] = np.asarray(self.correlation.matrix, dtype=float)
            chol = tuple(map(tuple, np.linalg.cholesky(c)))
        return Draws(tuple((n, self.distributions[n]) for n in names),
                     tuple(float(v) for v in fixed), chol, self.draw_columns)

    def perturbations_from_normal(self, z):
        """(n, d) independent standard normals -> (n, F) perturbation vectors."""
        return self.draws.from_normal(z)

    def perturbations_from_unit(self, u):
        """(n, d) points of the unit cube (QMC) -> (n, F) perturbation vectors."""
        return self.draws.from_unit(u)

    def evaluate(self, x) -> Evaluation:
        """Outputs and flags for perturbation vectors x (n, F) (vmapped simulate)."""
        return evaluate_scenario(self.scenario, self.nominal_trocar, jnp.asarray(x))

    def evaluate_jit(self, x) -> Evaluation:
        """``evaluate`` compiled once per scenario structure (and input shape)."""
        x = x if isinstance(x, jax.Array) else jax.device_put(np.asarray(x))
        return evaluate_jit(self.scenario, _index(self.nominal_trocar), x)

    def evaluate_rows(self, x, chunk_size: int) -> Evaluation:
        """``evaluate`` of many rows in padded chunks of the shape the Monte Carlo runner
        compiles for ``chunk_size`` (``chunks.model_rows``, split over the devices the
        same way), returned as NumPy arrays; on the current cluster when there is one
        (``executor.map_rows``)."""
        from .chunks import model_rows
        from .executor import map_rows

        return Evaluation(*map_rows(evaluate_rows_task, (self.scenario, self.nominal_trocar),
                                    np.asarray(x), model_rows(chunk_size)))

    def evaluate_own_targets(self, x, targets, chunk_size: int) -> np.ndarray:
        """(n, K) outputs of perturbation rows x (n, F), row i's at target ``targets[i]``
        alone: ``evaluate_rows(x, chunk_size).outputs[arange(n), targets]``, from the same
        compiled program, each chunk's other targets dropped where it is computed (on the
        host here, on the worker on a cluster), so that the gathered outputs are a T-th
        of the whole (a simulated experiment keeps each trial's own target)."""
        from .chunks import model_rows
        from .executor import map_rows

        x = np.asarray(x, dtype=np.float64)
        targets = np.asarray(targets)
        if targets.shape != x.shape[:1]:
            raise ValueError(f"targets has shape {targets.shape}; allowed: one target "
                             f"index per row, shape ({len(x)},)")
        # The target index travels as the rows' last column (exact in float64), so
        # that a chunk carries its own (the chunks and a cluster's tasks slice rows).
        rows = np.concatenate([x, targets[:, None].astype(np.float64)], axis=1)
        return map_rows(evaluate_own_targets_task, (self.scenario, self.nominal_trocar),
                        rows, model_rows(chunk_size))

    def evaluate_columns(self, x, chunk_size: int, columns: tuple) -> np.ndarray:
        """(n, T, len(columns)) outputs at ``columns`` (indices into OUTPUT_NAMES) of
        many rows: ``evaluate_rows(x, chunk_size).outputs[..., columns]``, from a program
        that computes those outputs alone (``evaluate_columns_jit``)."""
        from .chunks import model_rows
        from .executor import map_rows

        return map_rows(evaluate_columns_task, (self.scenario, self.nominal_trocar,
                                                tuple(int(c) for c in columns)),
                        np.asarray(x), model_rows(chunk_size))

    def evaluate_columns_ahead(self, chunk_size: int, columns: tuple) -> None:
        """Make ``evaluate_columns``' program ready in the background (``traced``)."""
        from .chunks import model_rows

        x = _put_rows(np.zeros((model_rows(chunk_size), len(PERTURBATION_FIELDS))))
        evaluate_columns_jit.ahead(self.scenario, _index(self.nominal_trocar), x,
                                   tuple(int(c) for c in columns))


def _evaluate_columns(scenario: Scenario, nominal_index, x, columns: tuple):
    return evaluate_scenario(scenario, nominal_index, x).outputs[..., list(columns)]


# The outputs at ``columns`` alone (indices into OUTPUT_NAMES, static): XLA leaves out
# what none of them needs (the tip error alone: no solve of the command that truly
# reaches the target, no flags), 35 % of a call of the whole model; the same numbers.
evaluate_columns_jit = cached(_evaluate_columns, "evaluate_columns", static_argnums=(3,))


def _index(i: int):
    """An int32 index argument, put on the device (``jnp.int32`` would first lower and
    look up a conversion program: 14 ms in a fresh process)."""
    return jax.device_put(np.int32(i))


def _put_rows(x):
    """x committed to the devices as the Monte Carlo chunks are (``evaluate_rows_task``)."""
    from ..devices import sharding_for

    sharding = sharding_for(np.shape(x)[0])
    return jax.device_put(x, sharding if sharding is not None else jax.devices()[0])


def evaluate_columns_task(scenario: Scenario, nominal_trocar: int, columns: tuple, x):
    """The outputs at ``columns`` of perturbation rows x (``Problem.evaluate_columns``'s
    unit of work)."""
    return evaluate_columns_jit(scenario, _index(nominal_trocar), _put_rows(x), columns)


def evaluate_own_targets_task(scenario: Scenario, nominal_trocar: int, rows) -> np.ndarray:
    """(n, K) outputs of perturbation rows at their own targets
    (``Problem.evaluate_own_targets``' unit of work; ``rows``: (n, F + 1), the target
    index last)."""
    rows = np.asarray(rows)
    outputs, _ = evaluate_rows_task(scenario, nominal_trocar, rows[:, :-1])
    own = rows[:, -1].astype(np.intp)
    return np.asarray(outputs)[np.arange(len(rows)), own]


def evaluate_rows_task(scenario: Scenario, nominal_trocar: int, x) -> tuple:
    """(outputs, flags) of perturbation rows x: the unit of work ``evaluate_rows`` maps.
    The rows are split over the devices as the Monte Carlo chunks are, so both use one
    compiled program."""
    # Committed to a device, as the Monte Carlo chunks (a compiled program's output) are:
    # with one device an uncommitted array is another call signature, and the model's
    # program (0.4-0.9 s to load) would be loaded a second time for the experiments.
    ev = evaluate_jit(scenario, _index(nominal_trocar), _put_rows(x))
    return ev.outputs, ev.flags
