"""Fundus maps: expected tip error and probability of reaching the target within a
tolerance, over a grid of targets on the retina.

Each grid point (theta, phi) is planned as its own case (target = centre of the
target), so the map shows what the planner achieves there: the eye tilt, trocar and
robot set-up chosen for that target. The error statistics use the same perturbation
draws at every point (common random numbers, so differences between points are not
sampling noise). Nominal flags give the visible-accessible region (no flag raised)
and the tilt-limit boundary.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from .model.scene import perturbation_from_vector
from .model.workflow import simulate
from .propagate.montecarlo import perturbation_samples
from .propagate.problem import Problem


def grid(theta_max_deg: float, theta_step_deg: float, phi_step_deg: float):
    """Polar grid: posterior-pole angles 0..theta_max (theta = 180 - angle) x phi."""
    pole = np.arange(0.0, theta_max_deg + 1e-9, theta_step_deg)
    phi = np.arange(0.0, 360.0 - 1e-9, phi_step_deg)
    pts = [(180.0, 0.0)] + [(180.0 - a, p) for a in pole[1:] for p in phi]
    return np.array(pts), pole, phi


def fundus_map(problem: Problem, points_deg: np.ndarray, n_samples: int, seed: int,
               threshold_mm: float, chunk: int = 64) -> pd.DataFrame:
    sc = problem.scenario
    x = jnp.asarray(perturbation_samples(problem, n_samples, seed))

    def at(t):
        s = dataclasses.replace(sc, targets_deg=t[None, :], centre_deg=t)
        nominal = simulate(s).plan

        def one(v):
            o = simulate(s, perturbation_from_vector(v)).outcome
            return o.tip_error_mm[0], o.theta2_error_deg[0], o.theta4_error_deg[0]

        tip, e2, e4 = jax.vmap(one)(x)
        return (jnp.mean(tip), jnp.std(tip, ddof=1), jnp.mean(tip <= threshold_mm),
                jnp.std(e2, ddof=1), jnp.std(e4, ddof=1),
                nominal.outside_working_angle[0], nominal.outside_visible[0],
                nominal.depth_out_of_range[0], nominal.tilt_limited,
                nominal.theta_ini_limited, nominal.trocar_index)

    run = jax.jit(jax.vmap(at))
    pts = jnp.asarray(points_deg, dtype=float)
    parts = []
    for i in range(0, len(pts), chunk):
        block = pts[i:i + chunk]
        pad = chunk - len(block)
        if pad:  # keep one compiled shape
            block = jnp.concatenate([block, jnp.repeat(block[-1:], pad, axis=0)])
        res = [np.asarray(r)[:chunk - pad] for r in run(block)]
        parts.append(res)
    cols = [np.concatenate([p[j] for p in parts]) for j in range(len(parts[0]))]
    df = pd.DataFrame({
        "theta_deg": points_deg[:, 0], "phi_deg": points_deg[:, 1],
        "tip_error_mean_mm": cols[0], "tip_error_sd_mm": cols[1], "p_within": cols[2],
        "theta2_sd_deg": cols[3], "theta4_sd_deg": cols[4],
        "outside_working_angle": cols[5].astype(bool), "outside_visible": cols[6].astype(bool),
        "depth_out_of_range": cols[7].astype(bool), "tilt_limited": cols[8].astype(bool),
        "theta_ini_limited": cols[9].astype(bool), "trocar_index": cols[10].astype(int),
    })
    df["reachable"] = ~(df.outside_working_angle | df.outside_visible | df.depth_out_of_range)
    return df
