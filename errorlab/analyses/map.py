"""Study kind ``map``: the expected tip error and P(reach within a tolerance) over the
retina, on a polar grid of targets.

Each grid point (theta, phi) is planned as its own case (target = centre of the target),
so the map shows what the planner achieves there: the eye tilt, trocar and robot set-up
chosen for that target. The error statistics use the same perturbation draws at every
point (common random numbers, so differences between points are not sampling noise).
Nominal flags give the visible-accessible region (no flag raised) and the tilt-limit
boundary.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from ..model.scene import perturbation_from_vector
from ..model.workflow import simulate
from ..propagate.chunks import map_chunks
from ..propagate.montecarlo import perturbation_samples
from ..report import figures as F
from ..report.html import fmt, fmt_pct, key_value_table
from ..schema import Number, check_table, reject
from ..study import BYTES_PER_ROW, Study
from . import common
from .interface import Analysis, Cost, no_lines, register

MAP = {
    "theta_max_deg": Number("largest angle from the posterior pole", 40.0, "deg", low=0.0,
                            high=90.0, low_open=True),
    "theta_step_deg": Number("grid step of that angle", 5.0, "deg", low=0.0, high=90.0,
                             low_open=True),
    "phi_step_deg": Number("grid step of the clock angle phi", 15.0, "deg", low=0.0,
                           high=360.0, low_open=True),
    "threshold_mm": Number("tip error tolerance for P(reach)", 1.0, "mm", low=0.0,
                           low_open=True),
}
MAX_POINTS = 5000
POINTS_PER_CALL = 64  # grid points evaluated at once (each with every sample)


class Config(NamedTuple):
    theta_max_deg: float
    theta_step_deg: float
    phi_step_deg: float
    threshold_mm: float


class Grid(NamedTuple):
    pole_angle_deg: list
    theta_deg: list
    phi_deg: list


class MapPoint(NamedTuple):
    theta_deg: float
    phi_deg: float
    tip_error_mean_mm: float


class MapSummary(NamedTuple):
    threshold_mm: float
    samples_per_point: int
    grid: Grid
    reachable_fraction: float
    tilt_limited_fraction: float
    best: MapPoint
    worst: MapPoint


class Result(NamedTuple):
    table: pd.DataFrame  # one row per grid point
    summary: MapSummary


def n_points(cfg: Config) -> int:
    """Number of grid points of a map (``grid``)."""
    rings = math.floor(cfg.theta_max_deg / cfg.theta_step_deg + 1e-9)
    spokes = math.ceil(360.0 / cfg.phi_step_deg - 1e-9)
    return 1 + rings * spokes


def parse(ctx) -> Config:
    cfg = Config(**check_table(ctx.path, "map", ctx.table("map"), MAP))
    if cfg.theta_step_deg > cfg.theta_max_deg:
        raise reject(ctx.path, "map.theta_step_deg", cfg.theta_step_deg,
                     f"<= map.theta_max_deg = {cfg.theta_max_deg:g} deg")
    n = n_points(cfg)
    if n > MAX_POINTS:
        raise reject(ctx.path, "map.theta_step_deg", cfg.theta_step_deg,
                     f"a grid of at most {MAX_POINTS} points; these steps give {n:,}")
    return cfg


def estimate(study: Study) -> Cost:
    n = study.analysis["samples"]
    return Cost(n * n_points(study.config), POINTS_PER_CALL * n * BYTES_PER_ROW,
                f"{POINTS_PER_CALL} grid points x samples are evaluated at once",
                "analysis.samples")


def grid(theta_max_deg: float, theta_step_deg: float, phi_step_deg: float):
    """Polar grid: posterior-pole angles 0..theta_max (theta = 180 - angle) x phi."""
    pole = np.arange(0.0, theta_max_deg + 1e-9, theta_step_deg)
    phi = np.arange(0.0, 360.0 - 1e-9, phi_step_deg)
    pts = [(180.0, 0.0)] + [(180.0 - a, p) for a in pole[1:] for p in phi]
    return np.array(pts), pole, phi


def _at_point(scenario, target, x, threshold_mm):
    """Statistics of the errors and the nominal flags with ``target`` planned alone."""
    s = dataclasses.replace(scenario, targets_deg=target[None, :], centre_deg=target)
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


# One compiled function for every map of the same scenario structure and sample count.
_at_points = jax.jit(jax.vmap(_at_point, in_axes=(None, 0, None, None)))


def fundus_map(problem, points_deg: np.ndarray, n_samples: int, seed: int,
               threshold_mm: float, chunk: int = POINTS_PER_CALL) -> pd.DataFrame:
    """One row per grid point: the tip error's mean, SD and P(<= threshold), the joint
    errors' SDs and the nominal plan's flags and trocar."""
    x = jnp.asarray(perturbation_samples(problem, n_samples, seed))
    cols = map_chunks(lambda block: _at_points(problem.scenario, jnp.asarray(block), x,
                                               threshold_mm),
                      np.asarray(points_deg, dtype=float), chunk)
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


def _point(df: pd.DataFrame, i) -> MapPoint:
    row = df.loc[i]
    return MapPoint(float(row.theta_deg), float(row.phi_deg), float(row.tip_error_mean_mm))


def run(study: Study, progress: bool = False) -> Result:
    cfg, analysis = study.config, study.analysis
    pts, pole, phi = grid(cfg.theta_max_deg, cfg.theta_step_deg, cfg.phi_step_deg)
    df = fundus_map(common.problem_of(study), pts, analysis["samples"], analysis["seed"],
                    cfg.threshold_mm)
    s = MapSummary(cfg.threshold_mm, analysis["samples"],
                   Grid(pole.tolist(), sorted(set(pts[:, 0].tolist())), phi.tolist()),
                   float(df.reachable.mean()), float(df.tilt_limited.mean()),
                   _point(df, df.tip_error_mean_mm.idxmin()),
                   _point(df, df.tip_error_mean_mm.idxmax()))
    return Result(df, s)


def summary(study: Study, r: Result) -> dict:
    return {"map": r.summary}


def tables(study: Study, r: Result) -> dict:
    return {"map": r.table}


def report(page, study: Study, r: Result) -> None:
    s, table = r.summary, r.table
    thr = s.threshold_mm
    page.section("Fundus maps", "map")
    geometry = ("Polar fundus map seen from the microscope: the angle is the clock angle "
                "φ (0° at 12 o'clock, top; 90° at 3 o'clock, right; clockwise), the radius "
                "is 180° − θ, the angle from the posterior pole.")
    bounds = (" Solid black contour: boundary of the visible-accessible (reachable) region; "
              "dashed red: where the eye-tilt limit starts to bind.")
    page.figure(
        "map_tip_error",
        lambda: F.plot_fundus_map(table, "tip_error_mean_mm",
                                  label="expected tip error (mm)", cmap="viridis").figure,
        "Expected tip error (mm) over the fundus. " + geometry + bounds,
        alt="fundus map of the expected tip error")
    page.figure(
        "map_p_within",
        lambda: F.plot_fundus_map(table, "p_within", label=f"P(tip error ≤ {fmt(thr)} mm)",
                                  cmap="cividis", vmin=0.0, vmax=1.0).figure,
        f"Probability that the tip lands within {fmt(thr)} mm of the target. " + geometry
        + bounds, alt="fundus map of the probability of reaching the target")
    rows = [("threshold", thr, "mm"),
            ("grid θ values", len(s.grid.theta_deg), ""),
            ("grid φ values", len(s.grid.phi_deg), ""),
            ("fraction of grid outside_visible", fmt_pct(table.outside_visible.mean()), ""),
            ("fraction of grid outside_working_angle",
             fmt_pct(table.outside_working_angle.mean()), ""),
            ("samples_per_point", s.samples_per_point, ""),
            ("reachable_fraction", fmt_pct(s.reachable_fraction), ""),
            ("tilt_limited_fraction", fmt_pct(s.tilt_limited_fraction), "")]
    for label, p in (("best", s.best), ("worst", s.worst)):
        rows.append((f"{label} target", f"θ = {fmt(p.theta_deg)}°, φ = {fmt(p.phi_deg)}°; "
                     f"tip_error_mean_mm = {fmt(p.tip_error_mean_mm)}", ""))
    page.table(key_value_table("Map", rows))


def run_rows(study: Study, r: Result) -> list:
    analysis = study.analysis
    return [("grid points (each planned as its own target)", len(r.table), ""),
            ("samples", analysis["samples"], "per grid point"), ("seed", analysis["seed"], "")]


ANALYSIS = register(Analysis(
    kind="map",
    summary_line="expected tip error and P(reach) over the retina",
    tables={"map": MAP}, shared=frozenset({"sources", "correlation"}),
    analysis_keys=frozenset({"samples", "seed"}),
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=run_rows, lines=no_lines))
