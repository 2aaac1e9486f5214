"""Study kind ``map``: the expected tip error, P(reach within a tolerance) and the
landing-error ellipse over the retina, on a polar grid of targets.

Each grid point (theta, phi) is planned as its own case (target = centre of the target),
so the map shows what the planner achieves there: the eye tilt, trocar and robot set-up
chosen for that target. The error statistics use the same perturbation draws at every
point (common random numbers), so the difference between two points is estimated far
more precisely than either point: both errors are reported. The landing-error ellipse
is the 2x2 covariance of where the tip lands on the retina (``propagate.landing``), from
the samples and from the linearisation. The visible-accessible region and the tilt-limit
boundary are contours of continuous margins of the nominal plan on a fine grid
(``boundaries``); ``maphtml`` writes the interactive page ``map.html``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..anatomy import Landmarks, landmarks
from ..model.scene import perturbation_from_vector
from ..model.workflow import simulate
from ..propagate.landing import landing_components
from ..propagate.linear import source_covariance
from ..propagate.montecarlo import perturbation_samples
from ..schema import Number, check_table, reject
from ..study import BYTES_PER_ROW, Study
from ..traced import cached
from . import common, mapreport
from .interface import Analysis, Cost, no_lines, register

if TYPE_CHECKING:  # pandas is imported where it is used (0.4 s at start-up)
    import pandas as pd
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
FINE_STEP_DEG = 1.0  # the boundaries' grid, in map degrees (x and y)
FD_STEP = 1e-4  # central differences of the landing components: h = FD_STEP x the SD
FLAGS = ("outside_working_angle", "outside_visible", "depth_out_of_range", "tilt_limited",
         "theta_ini_limited")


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


class MonteCarloError(NamedTuple):
    """How precisely the map is known: the standard errors of one point's estimates and
    of the difference between a point and the posterior pole (common random numbers),
    the largest over the grid, against the variation across the map."""

    tip_error_sem_mm: float
    tip_error_difference_se_mm: float
    tip_error_range_mm: float
    p_within_se: float
    p_within_range: float
    within_point_error: bool  # the range is within +-1.96 SE of a point


class Boundaries(NamedTuple):
    """Contours of the nominal plan's margins, as polylines of [theta, phi] [deg]."""

    step_deg: float
    reachable: list  # where the visible-accessible region ends
    tilt_limit: list  # where the eye-tilt limit starts to bind


class MapSummary(NamedTuple):
    threshold_mm: float
    samples_per_point: int
    grid: Grid
    reachable_fraction: float
    tilt_limited_fraction: float
    best: MapPoint
    worst: MapPoint
    monte_carlo_error: MonteCarloError
    laterality: str
    landmarks: Landmarks
    boundaries: Boundaries
    points: list  # one dict per grid point: its plan, flags, errors and ellipses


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


def n_fine(cfg: Config) -> int:
    """Points of the boundaries' grid (a square of FINE_STEP_DEG over the map's disc)."""
    return (2 * math.ceil(cfg.theta_max_deg / FINE_STEP_DEG) + 1) ** 2


def estimate(study: Study) -> Cost:
    n = study.analysis["samples"]
    d = sum(s.distribution.random for s in study.sources.values())
    return Cost(n * n_points(study.config) + n_fine(study.config),
                POINTS_PER_CALL * n * BYTES_PER_ROW,
                f"{POINTS_PER_CALL} grid points x samples are evaluated at once",
                "analysis.samples",
                shapes=f"the model for {POINTS_PER_CALL} grid points x ({n:,} samples + "
                       f"{2 * d} central differences); the nominal plan for "
                       f"{n_fine(study.config):,} points of the boundaries' grid")


def grid(theta_max_deg: float, theta_step_deg: float, phi_step_deg: float):
    """Polar grid: posterior-pole angles 0..theta_max (theta = 180 - angle) x phi."""
    pole = np.arange(0.0, theta_max_deg + 1e-9, theta_step_deg)
    phi = np.arange(0.0, 360.0 - 1e-9, phi_step_deg)
    pts = [(180.0, 0.0)] + [(180.0 - a, p) for a in pole[1:] for p in phi]
    return np.array(pts), pole, phi


def _alone(scenario, target):
    return dataclasses.replace(scenario, targets_deg=target[None, :], centre_deg=target)


def _at_point(scenario, target, x, steps, threshold_mm):
    """Statistics of the errors, the landing components' samples and their Jacobian,
    and the nominal plan with ``target`` planned alone. ``steps`` (2d, F): the rows
    x0 +- h_i e_i of the central differences, evaluated with the samples in one batch."""
    s = _alone(scenario, target)
    nominal = simulate(s).plan

    def one(v):
        p = perturbation_from_vector(v)
        trial = simulate(s, p)
        o = trial.outcome
        return o.tip_error_mm[0], o.theta2_error_deg[0], o.theta4_error_deg[0], \
            landing_components(s, trial, p)[0]

    tip, e2, e4, land = jax.vmap(one)(jnp.concatenate([x, steps]))
    n, d = x.shape[0], steps.shape[0] // 2
    plus, minus = land[n:n + d], land[n + d:]
    h = jnp.sum(steps[:d] - steps[d:], axis=1)  # 2 h_i
    jac = ((plus - minus) / h[:, None]).T  # (2, d): d components / d random source
    tip, e2, e4, land = tip[:n], e2[:n], e4[:n], land[:n]
    centred = land - jnp.mean(land, axis=0)
    cov = centred.T @ centred / (x.shape[0] - 1)
    plan = {k: getattr(nominal, k) for k in ("alpha_deg", "beta_deg", "theta_ini_deg",
                                             "tilt_limited", "theta_ini_limited",
                                             "trocar_index")}
    plan.update({k: getattr(nominal, k)[0] for k in ("theta2_deg", "theta4_deg", "depth_mm",
                                                     "outside_working_angle",
                                                     "outside_visible",
                                                     "depth_out_of_range")})
    return {"tip": tip, "tip_mean": jnp.mean(tip), "tip_sd": jnp.std(tip, ddof=1),
            "p_within": jnp.mean(tip <= threshold_mm), "theta2_sd": jnp.std(e2, ddof=1),
            "theta4_sd": jnp.std(e4, ddof=1), "landing_mean": jnp.mean(land, axis=0),
            "landing_cov": cov, "jacobian": jac, "plan": plan}


# One program for every map of the same scenario structure, sample count and block of
# points, kept traced on disk (``errorlab.traced``): tracing the vmapped workflow with its
# central differences took about 5 s of every run of fundus_map, warm cache or not.
_at_points = cached(jax.vmap(_at_point, in_axes=(None, 0, None, None, None)), "map_points")


def _sd_corr(cov) -> tuple:
    sd = np.sqrt(np.clip(np.stack([cov[:, 0, 0], cov[:, 1, 1]], -1), 0.0, None))
    den = sd[:, 0] * sd[:, 1]
    corr = np.where(den > 0, cov[:, 0, 1] / np.where(den > 0, den, 1.0), 0.0)
    return sd[:, 0], sd[:, 1], corr


def difference_rows(problem, step: float = FD_STEP) -> tuple[np.ndarray, np.ndarray]:
    """(rows (2d, F), columns (d,)): x0 + h_i e_i then x0 - h_i e_i for the d random
    sources, h_i = step x SD_i (the linearisation point x0: every source at its
    expectation)."""
    from ..model.scene import PERTURBATION_FIELDS

    x0 = problem.nominal_vector()
    cols = np.array([PERTURBATION_FIELDS.index(nm) for nm in problem.random_names])
    sd = np.array([problem.distributions[nm].sd_equivalent for nm in problem.random_names])
    e = np.zeros((len(cols), len(x0)))
    e[np.arange(len(cols)), cols] = step * sd
    return np.concatenate([x0 + e, x0 - e]), cols


def fundus_map(problem, points_deg: np.ndarray, n_samples: int, seed: int,
               threshold_mm: float, chunk: int = POINTS_PER_CALL) -> pd.DataFrame:
    """One row per grid point: the tip error's mean, SD, standard error and that of its
    difference from the first point, P(<= threshold), the joint errors' SDs, the landing
    ellipse (Monte Carlo and linear: SDs toward 3 and 12 o'clock and their correlation)
    and the nominal plan with its flags and trocar.

    The linear ellipse is J Sigma_x J^T with J by central differences (step 1e-4 SD,
    truncation error ~1e-8 relative) in the same compiled batch as the samples: jacfwd
    of the vmapped map would compile the model once more (about 20 s on 2 cores)."""
    import pandas as pd

    # put on the device, not converted: jnp.asarray lowers a program of its own
    x = jax.device_put(perturbation_samples(problem, n_samples, seed))
    steps, cols = difference_rows(problem)
    steps = jax.device_put(steps)
    _, cov_x = source_covariance(problem)
    cov_x = cov_x[np.ix_(cols, cols)]
    pts = np.asarray(points_deg, dtype=float)
    parts, ref = [], None
    for i in range(0, len(pts), chunk):
        block = pts[i:i + chunk]
        keep = len(block)
        block = np.concatenate([block, np.repeat(block[-1:], chunk - keep, axis=0)])
        out = jax.tree_util.tree_map(lambda a, k=keep: np.asarray(a)[:k],
                                     _at_points(problem.scenario, jax.device_put(block), x,
                                                steps, threshold_mm))
        tip = out.pop("tip")
        ref = tip[0] if ref is None else ref
        # common random numbers: the SE of a difference comes from the paired samples
        out["diff_se"] = np.std(tip - ref[None, :], axis=1, ddof=1) / np.sqrt(n_samples)
        parts.append(out)
    cols = jax.tree_util.tree_map(lambda *a: np.concatenate(a), *parts)
    plan = cols["plan"]
    jac = cols["jacobian"]
    lin_cov = np.einsum("pai,ij,pbj->pab", jac, cov_x, jac)
    mc_r, mc_u, mc_c = _sd_corr(cols["landing_cov"])
    lin_r, lin_u, lin_c = _sd_corr(lin_cov)
    df = pd.DataFrame({
        "theta_deg": pts[:, 0], "phi_deg": pts[:, 1],
        "tip_error_mean_mm": cols["tip_mean"], "tip_error_sd_mm": cols["tip_sd"],
        "tip_error_sem_mm": cols["tip_sd"] / np.sqrt(n_samples),
        "tip_error_difference_se_mm": cols["diff_se"], "p_within": cols["p_within"],
        "theta2_sd_deg": cols["theta2_sd"], "theta4_sd_deg": cols["theta4_sd"],
        "landing_mean_right_mm": cols["landing_mean"][:, 0],
        "landing_mean_up_mm": cols["landing_mean"][:, 1],
        "landing_sd_right_mm": mc_r, "landing_sd_up_mm": mc_u, "landing_corr": mc_c,
        "linear_sd_right_mm": lin_r, "linear_sd_up_mm": lin_u, "linear_corr": lin_c,
        "alpha_deg": plan["alpha_deg"], "beta_deg": plan["beta_deg"],
        "theta_ini_deg": plan["theta_ini_deg"], "theta2_deg": plan["theta2_deg"],
        "theta4_deg": plan["theta4_deg"], "depth_mm": plan["depth_mm"],
        "trocar_index": plan["trocar_index"].astype(int),
        **{f: plan[f].astype(bool) for f in FLAGS},
    })
    df["reachable"] = ~(df.outside_working_angle | df.outside_visible | df.depth_out_of_range)
    return df


def _margins_at(scenario, target):
    """Continuous margins of the nominal plan (<= 0 where the constraint holds): the
    eye tilt [deg] and the visible-accessible region (the largest of the visible-area
    angle [deg], the working angle [deg] and the depth [mm] margins; only its sign
    matters)."""
    s = _alone(scenario, target)
    p = simulate(s).plan
    tilt = jnp.maximum(jnp.abs(p.alpha_required_deg), jnp.abs(p.beta_required_deg)) \
        - scenario.planner.tilt_limit_deg
    t = jnp.radians(target)
    body = jnp.array([-jnp.sin(t[0]) * jnp.cos(t[1]), jnp.sin(t[0]) * jnp.sin(t[1]),
                      jnp.cos(t[0])])
    vis = p.visible_centre_body / jnp.linalg.norm(p.visible_centre_body)
    angle = jnp.degrees(jnp.arccos(jnp.clip(jnp.dot(body, vis), -1.0, 1.0)))
    visible = angle - scenario.planner.visible_half_angle_deg
    working = jnp.maximum(jnp.maximum(p.theta2_min_deg - p.theta2_deg[0],
                                      p.theta2_deg[0] - p.theta2_max_deg),
                          jnp.abs(p.theta4_deg[0]) - p.theta4_limit_deg)
    depth = jnp.maximum(p.depth_mm[0] - scenario.planner.max_depth_mm, -p.depth_mm[0])
    return tilt, jnp.maximum(jnp.maximum(visible, working), depth)


_margins = cached(jax.vmap(_margins_at, in_axes=(None, 0)), "map_margins")


def boundaries(scenario, theta_max_deg: float, step_deg: float = FINE_STEP_DEG) -> Boundaries:
    """The tilt-limit and visible-accessible boundaries: zero contours of the margins on a
    square grid of ``step_deg`` in map coordinates (x = a sin phi, y = a cos phi, a the
    angle from the posterior pole), as [theta, phi] polylines."""
    import contourpy

    k = math.ceil(theta_max_deg / step_deg)
    ax = np.arange(-k, k + 1) * step_deg
    gx, gy = np.meshgrid(ax, ax)
    a = np.hypot(gx, gy)
    inside = a <= theta_max_deg + 1.5 * step_deg
    targets = np.stack([180.0 - a[inside], np.degrees(np.arctan2(gx, gy))[inside] % 360.0], -1)
    tilt, reach = (np.asarray(v) for v in _margins(scenario, jax.device_put(targets)))
    out = []
    for values in (reach, tilt):
        z = np.full(a.shape, np.nan)
        z[inside] = values
        lines = contourpy.contour_generator(gx, gy, np.ma.masked_invalid(z)).lines(0.0)
        polylines = []
        for line in lines:
            la = np.hypot(line[:, 0], line[:, 1])
            ok = la <= theta_max_deg + 1e-9
            if ok.sum() >= 2:
                polylines.append([[round(180.0 - float(r), 4), round(float(p), 4)]
                                  for r, p in zip(la[ok], np.degrees(np.arctan2(
                                      line[ok, 0], line[ok, 1])) % 360.0, strict=True)])
        out.append(polylines)
    return Boundaries(step_deg, out[0], out[1])


def _point(df: pd.DataFrame, i) -> MapPoint:
    row = df.loc[i]
    return MapPoint(float(row.theta_deg), float(row.phi_deg), float(row.tip_error_mean_mm))


def _mc_error(df: pd.DataFrame, n: int) -> MonteCarloError:
    sem = float(df.tip_error_sem_mm.max())
    rng = float(df.tip_error_mean_mm.max() - df.tip_error_mean_mm.min())
    p = df.p_within.to_numpy()
    p_se = float(np.max(np.sqrt(p * (1 - p) / n)))
    return MonteCarloError(sem, float(df.tip_error_difference_se_mm.max()), rng, p_se,
                           float(p.max() - p.min()), bool(rng < 2 * 1.96 * sem))


def point_records(df: pd.DataFrame) -> list:
    """Per grid point, what map.html shows: the plan, its flags, the errors, ellipses."""
    keep = [c for c in df.columns if c not in FLAGS + ("reachable",)]
    out = []
    for row in df.to_dict(orient="records"):
        rec = {c: (int(row[c]) if c == "trocar_index" else float(row[c])) for c in keep}
        rec["reachable"] = bool(row["reachable"])
        rec["flags"] = [f for f in FLAGS if row[f]]
        out.append(rec)
    return out


def run(study: Study, progress: bool = False) -> Result:
    cfg, analysis = study.config, study.analysis
    pts, pole, phi = grid(cfg.theta_max_deg, cfg.theta_step_deg, cfg.phi_step_deg)
    problem = common.problem_of(study)
    n = analysis["samples"]
    df = fundus_map(problem, pts, n, analysis["seed"], cfg.threshold_mm)
    s = MapSummary(cfg.threshold_mm, n,
                   Grid(pole.tolist(), sorted(set(pts[:, 0].tolist())), phi.tolist()),
                   float(df.reachable.mean()), float(df.tilt_limited.mean()),
                   _point(df, df.tip_error_mean_mm.idxmin()),
                   _point(df, df.tip_error_mean_mm.idxmax()), _mc_error(df, n),
                   study.laterality, landmarks(study.scenario, study.laterality),
                   boundaries(study.scenario, cfg.theta_max_deg), point_records(df))
    return Result(df, s)


def summary(study: Study, r: Result) -> dict:
    return {"map": r.summary}


def tables(study: Study, r: Result) -> dict:
    return {"map": r.table}


def run_rows(study: Study, r: Result) -> list:
    analysis = study.analysis
    return [("grid points (each planned as its own target)", len(r.table), ""),
            ("samples", analysis["samples"], "per grid point"), ("seed", analysis["seed"], ""),
            ("eye", study.laterality, "")]


ANALYSIS = register(Analysis(
    kind="map",
    summary_line="expected tip error, P(reach) and landing ellipses over the retina",
    tables={"map": MAP}, shared=frozenset({"sources", "correlation"}),
    analysis_keys=frozenset({"samples", "seed"}),
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=mapreport.report, run_rows=run_rows, lines=no_lines))
