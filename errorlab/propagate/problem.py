"""An error-propagation problem: a scenario, the distribution of every error source,
their correlation, and the outputs that propagation reports.

The model for ONE perturbation is ``errorlab.model.workflow.simulate``; this module vmaps
it and maps standard-normal or uniform draws to perturbations through the sources'
marginals and a Gaussian copula. Sources not named are fixed at zero.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtri

from ..model.scene import PERTURBATION_FIELDS, perturbation_from_vector
from ..model.workflow import Scenario, simulate, simulate_jit
from ..sources import Correlation, Distribution, check_correlation, get_source

# Outputs per target, the names used in summary.json (errors, not planned values).
OUTPUTS = ("theta2_deg", "theta4_deg", "depth_mm", "tip_error_mm", "tip_gap_mm",
           "visible_centre_error_mm")
OUTPUT_UNITS = {"theta2_deg": "deg", "theta4_deg": "deg", "depth_mm": "mm",
                "tip_error_mm": "mm", "tip_gap_mm": "mm", "visible_centre_error_mm": "mm"}
OUTPUT_MEANING = {
    "theta2_deg": "theta2 error: planned minus the command that truly reaches the target",
    "theta4_deg": "theta4 error: planned minus the command that truly reaches the target",
    "depth_mm": "depth Z error: planned minus the depth that truly reaches the target",
    "tip_error_mm": "distance on the retina from the target to where the instrument lands",
    "tip_gap_mm": "commanded tip to retina along the instrument (+ short, - pierces)",
    "visible_centre_error_mm": "true centre of the visible area to the target centre",
}
# Flags per target (fractions over samples are reported).
FLAGS = ("trocar_switched", "outside_working_angle", "outside_visible", "tilt_limited",
         "theta_ini_limited", "initial_position_at_limit", "misses_retina",
         "depth_out_of_range")


class Evaluation(NamedTuple):
    outputs: jnp.ndarray  # (n, T, K) in OUTPUTS order
    flags: jnp.ndarray  # (n, T, F) bool in FLAGS order


def _trial_arrays(trial, nominal_index):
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
    """Outputs and flags of the workflow for perturbation vectors x (n, 21)."""
    def one(v):
        return _trial_arrays(simulate(scenario, perturbation_from_vector(v)), nominal_index)

    outs, flags = jax.vmap(one)(x)
    return Evaluation(outs, flags)


# Module-level, so every problem with a scenario of the same structure (static fields,
# shapes) shares one compiled model: the distributions only enter the draws.
_evaluate_jit = jax.jit(evaluate_scenario)


@dataclasses.dataclass(frozen=True)
class Problem:
    """Scenario + source distributions (+ correlation) to propagate.

    distributions : {source name: Distribution}; unnamed sources are fixed at 0.
    correlation : optional Correlation between named random sources.
    """

    scenario: Scenario
    distributions: dict
    correlation: Correlation | None = None

    def __post_init__(self):
        # The nominal trocar, once, outside any trace (evaluate() is traced often; the
        # compiled nominal plan is shared with nominal_plan()).
        self.__dict__.setdefault("_compiled", {})["nominal_trocar"] = int(
            simulate_jit(self.scenario).plan.trocar_index)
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

    def _fixed_vector(self) -> np.ndarray:
        x = np.zeros(len(PERTURBATION_FIELDS))
        for i, n in enumerate(PERTURBATION_FIELDS):
            d = self.distributions.get(n)
            if d is not None and not d.random:
                x[i] = d.value if d.kind == "fixed" else d.mean
        return x

    def _cholesky_full(self) -> np.ndarray:
        """Cholesky factor over the random sources (identity where uncorrelated)."""
        names = self.random_names
        c = np.eye(len(names))
        if self.correlation is not None:
            idx = [names.index(n) for n in self.correlation.names]
            c[np.ix_(idx, idx)] = np.asarray(self.correlation.matrix, dtype=float)
        return np.linalg.cholesky(c)

    def perturbations_from_normal(self, z):
        """(n, d) independent standard normals -> (n, 21) perturbation vectors."""
        z = jnp.asarray(z)
        if self.correlation is not None:
            z = z @ jnp.asarray(self._cholesky_full()).T
        fixed = self._fixed_vector()
        random = {name: j for j, name in enumerate(self.random_names)}
        cols = [self.distributions[n].from_normal(z[..., random[n]]) if n in random
                else jnp.full(z.shape[:-1], fixed[i]) for i, n in enumerate(PERTURBATION_FIELDS)]
        # Materialised: fused into the model, XLA recomputes the draws in every consumer
        # of a source (25 % of a Monte Carlo step in ``errorlab bench``).
        return jax.lax.optimization_barrier(jnp.stack(cols, axis=-1))

    def perturbations_from_unit(self, u):
        """(n, d) points of the unit cube (QMC) -> (n, 21) perturbation vectors."""
        return self.perturbations_from_normal(ndtri(jnp.asarray(u)))

    def nominal_trocar(self):
        """Trocar the nominal plan chooses (cached: evaluate() is traced often)."""
        return self.__dict__["_compiled"]["nominal_trocar"]

    def evaluate(self, x) -> Evaluation:
        """Outputs and flags for perturbation vectors x (n, 21) (vmapped simulate)."""
        return evaluate_scenario(self.scenario, self.nominal_trocar(), jnp.asarray(x))

    def evaluate_jit(self, x) -> Evaluation:
        """``evaluate`` compiled once per problem (and input shape)."""
        x = x if isinstance(x, jax.Array) else jnp.asarray(x)
        return _evaluate_jit(self.scenario, jnp.int32(self.nominal_trocar()), x)

    def evaluate_rows(self, x, chunk: int) -> Evaluation:
        """``evaluate`` of many rows in padded chunks of one compiled shape (the one
        the Monte Carlo runner uses), returned as NumPy arrays."""
        x = np.asarray(x)
        outs, flags = [], []
        for i in range(0, len(x), chunk):
            part = x[i:i + chunk]
            pad = chunk - len(part)
            if pad:
                part = np.concatenate([part, np.repeat(part[-1:], pad, axis=0)])
            ev = self.evaluate_jit(part)
            outs.append(np.asarray(ev.outputs)[:chunk - pad])
            flags.append(np.asarray(ev.flags)[:chunk - pad])
        return Evaluation(np.concatenate(outs), np.concatenate(flags))
