"""Landing-error ellipses at a study's targets (``analysis.landing``): where the tip
lands on the retina around each target, as the 2x2 covariance of the miss toward 3 and
12 o'clock (``propagate.landing``), from a Monte Carlo pass over the run's first draws
and from the linearisation, drawn on the fundus."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..anatomy import Landmarks, landmarks
from ..model.scene import PERTURBATION_FIELDS
from ..model.workflow import nominal_plan
from ..propagate.landing import (
    CHI2_2_95,
    LANDING_SAMPLES,
    ellipse_polyline,
    landing_samples,
    linear_covariance,
    sample_covariance,
)
from ..propagate.montecarlo import perturbation_samples
from . import common


class Ellipse(NamedTuple):
    mean_right_mm: float
    mean_up_mm: float
    sd_right_mm: float
    sd_up_mm: float
    corr: float


class TargetLanding(NamedTuple):
    theta_deg: float
    phi_deg: float
    monte_carlo: Ellipse
    linear: Ellipse | None


class Landing(NamedTuple):
    samples: int
    targets: list  # [TargetLanding]
    landmarks: Landmarks


def _ellipse(mean, cov) -> Ellipse:
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    corr = float(cov[0, 1] / (sd[0] * sd[1])) if sd[0] * sd[1] > 0 else 0.0
    return Ellipse(float(mean[0]), float(mean[1]), float(sd[0]), float(sd[1]), corr)


def landing_at_targets(study, lin) -> Landing:
    """``Landing`` of a study: Monte Carlo on the run's first min(samples, 65536) draws
    (its sampler and seed), linear from ``lin`` when there is one."""
    analysis = study.analysis
    problem = common.problem_of(study)
    n = min(int(analysis["samples"]), LANDING_SAMPLES)
    chunk = analysis.get("chunk_size", 16384)  # the run's compiled draws
    x = perturbation_samples(problem, n, analysis["seed"], analysis.get("sampler", "random"),
                             chunk_size=chunk)
    mean, cov = sample_covariance(landing_samples(study.scenario, x, chunk))
    lin_cov = None
    if lin is not None:
        plan = nominal_plan(study.scenario)
        x0 = problem.nominal_vector()  # the linearisation point: its eye tilt errors
        lin_cov = linear_covariance(
            lin, study.scenario,
            float(plan.alpha_deg) + x0[PERTURBATION_FIELDS.index("eye_tilt_x_deg")],
            float(plan.beta_deg) + x0[PERTURBATION_FIELDS.index("eye_tilt_y_deg")])
    targets = [TargetLanding(float(t[0]), float(t[1]), _ellipse(mean[i], cov[i]),
                             _ellipse([0.0, 0.0], lin_cov[i]) if lin_cov is not None else None)
               for i, t in enumerate(np.asarray(study.scenario.targets_deg))]
    return Landing(n, targets, landmarks(study.scenario, study.laterality))


def polylines(landing: Landing, radius_mm: float) -> list:
    """The ellipses of ``plot_landing_ellipses`` (1 sigma and 95 %)."""
    def lines(target, e, centred):
        c = np.array([[e.sd_right_mm**2, e.corr * e.sd_right_mm * e.sd_up_mm],
                      [e.corr * e.sd_right_mm * e.sd_up_mm, e.sd_up_mm**2]])
        mean = [0.0, 0.0] if centred else [e.mean_right_mm, e.mean_up_mm]
        return [ellipse_polyline(target, radius_mm, mean, c, k) for k in (1.0, CHI2_2_95)]

    out = []
    for t in landing.targets:
        target = [t.theta_deg, t.phi_deg]
        out.append({"target": target, "mc": lines(target, t.monte_carlo, False),
                    "linear": lines(target, t.linear, True) if t.linear else []})
    return out


def reach_deg(ellipses: list) -> float:
    """The largest 180 - theta [deg] of the ellipses' polylines (``polylines``): a fundus
    figure reaching past it cuts none of them at its frame."""
    return max((float(np.max(180.0 - np.asarray(line)[:, 0]))
                for e in ellipses for line in e["mc"] + e["linear"]), default=0.0)


def section(page, study, landing: Landing) -> None:
    """The figure of the ellipses at the study's targets and their table."""
    from ..report import figures as F
    from ..report.html import TableBlock, fmt

    radius = float(study.scenario.eye.radius_mm)
    a = [180.0 - t.theta_deg for t in landing.targets]
    lines = polylines(landing, radius)
    r_max = max(10.0, float(np.ceil((max(max(a), reach_deg(lines)) + 2.0) / 5.0) * 5.0))

    def draw():
        fig, ax, side = F.fundus_figure()
        F.plot_landing_ellipses(lines, r_max=r_max,
                                deg_per_mm=float(np.degrees(1 / radius)),
                                landmarks=landing.landmarks, side=side, ax=ax)
        return fig

    page.section("Where the tip lands", "landing")
    page.figure(
        "landing_ellipses", draw,
        f"Landing-error ellipses at the study's {len(a)} targets, at true scale: the 2×2 "
        "covariance of the miss on the retina toward 3 and 12 o'clock (mm; docs/model.md "
        f"section 14). Blue: Monte Carlo ({landing.samples:,} samples, the run's first), "
        "filled 1σ (39 % of the landings) and solid 95 % (radius factor 2.45); dashed "
        "black: the linearisation J Σ Jᵀ. Star: the fovea; circle: the optic disc "
        f"(schematic); triangles: the trocars' clock angles. Projection: {F.PROJECTION}.",
        alt="landing-error ellipses at the targets")
    rows = [[f"({fmt(t.theta_deg)}°, {fmt(t.phi_deg)}°)", fmt(t.monte_carlo.sd_right_mm),
             fmt(t.monte_carlo.sd_up_mm), fmt(t.monte_carlo.corr),
             fmt(t.linear.sd_right_mm) if t.linear else "–",
             fmt(t.linear.sd_up_mm) if t.linear else "–",
             fmt(t.linear.corr) if t.linear else "–"] for t in landing.targets]
    page.table(TableBlock("Landing ellipses per target",
                          ["target (θ, φ)", "MC SD right", "MC SD up", "MC corr",
                           "linear SD right", "linear SD up", "linear corr"],
                          ["", "mm", "mm", "1", "mm", "mm", "1"], rows,
                          [False] + [True] * 6))
