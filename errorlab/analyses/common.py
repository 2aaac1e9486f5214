"""What several study kinds share: the problem of a study, the summary header (study,
sources, nominal plan), output statistics from Monte Carlo and the linearisation, the
comparison with the seed's measurements, and the tables built from them.

Everything here is typed (NamedTuples); ``results.jsonable`` turns it into summary.json
once, when the runner writes it. Field names are the summary.json keys.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .. import __version__
from ..model.scene import PERTURBATION_FIELDS
from ..model.workflow import nominal_plan
from ..outputs import BY_NAME, FLAG_NAMES, JOINTS, OUTPUTS, index
from ..propagate.experiment import (
    ExperimentDraws,
    PredictiveCheck,
    output_index,
    predictive_check,
)
from ..propagate.linear import LinearResult
from ..propagate.montecarlo import MonteCarloResult
from ..propagate.problem import Problem
from ..seed import MEASURED
from ..sources import REGISTRY
from ..study import Study

if TYPE_CHECKING:  # pandas is imported where it is used (0.4 s at start-up)
    import pandas as pd
SCHEMA_VERSION = 2


class StudyInfo(NamedTuple):
    name: str
    kind: str
    file: str
    description: str


class SourceInfo(NamedTuple):
    unit: str
    side: str
    meaning: str
    seed_error: int
    distribution: str
    sd_equivalent: float
    cost: float
    floor: float  # the smallest SD the source can be made (0: none stated)


class NominalTarget(NamedTuple):
    theta_deg: float
    phi_deg: float
    theta2_deg: float  # planned joint values (not errors)
    theta4_deg: float
    depth_mm: float
    outside_working_angle: bool
    outside_visible: bool


class NominalPlan(NamedTuple):
    alpha_deg: float
    beta_deg: float
    alpha_required_deg: float
    beta_required_deg: float
    tilt_limited: bool
    trocar_index: int
    theta_ini_deg: float
    theta_ini_limited: bool
    gamma_deg: float
    initial_position_mm: float
    initial_position_at_limit: bool
    theta2_range_deg: list
    theta4_limit_deg: float
    targets: list  # [NominalTarget]


class Header(NamedTuple):
    """The blocks every summary.json starts with."""

    schema_version: int
    errorlab_version: str
    study: StudyInfo
    analysis: dict
    sources: dict  # {name: SourceInfo}
    nominal_plan: NominalPlan


def problem_of(study: Study, sources: dict | None = None,
               draw_columns: tuple | None = None) -> Problem:
    """The study's propagation problem (``sources``: a variant's source specs;
    ``draw_columns``: ``Problem.draw_columns``)."""
    specs = study.sources if sources is None else sources
    return Problem(study.scenario, {n: s.distribution for n, s in specs.items()},
                   study.correlation, draw_columns)


def plan_summary(study: Study) -> NominalPlan:
    p = nominal_plan(study.scenario)
    f = float
    targets = [NominalTarget(f(t[0]), f(t[1]), f(a), f(b), f(z), bool(w), bool(v))
               for t, a, b, z, w, v in zip(np.asarray(study.scenario.targets_deg),
                                           np.asarray(p.theta2_deg), np.asarray(p.theta4_deg),
                                           np.asarray(p.depth_mm),
                                           np.asarray(p.outside_working_angle),
                                           np.asarray(p.outside_visible), strict=True)]
    return NominalPlan(
        f(p.alpha_deg), f(p.beta_deg), f(p.alpha_required_deg), f(p.beta_required_deg),
        bool(p.tilt_limited), int(p.trocar_index), f(p.theta_ini_deg),
        bool(p.theta_ini_limited), f(p.gamma_deg), f(p.initial_position_mm),
        bool(p.initial_position_at_limit), [f(p.theta2_min_deg), f(p.theta2_max_deg)],
        f(p.theta4_limit_deg), targets)


def sources_summary(study: Study) -> dict:
    out = {}
    for n, spec in study.sources.items():
        s = REGISTRY[n]
        out[n] = SourceInfo(s.unit, s.side, s.meaning, s.seed_error,
                            spec.distribution.describe(), spec.distribution.sd_equivalent,
                            spec.cost, spec.floor)
    return out


def header(study: Study) -> Header:
    return Header(SCHEMA_VERSION, __version__,
                  StudyInfo(study.name, study.kind, study.path, study.description),
                  dict(study.analysis), sources_summary(study), plan_summary(study))


# --- output statistics -----------------------------------------------------------------------

class TargetStats(NamedTuple):
    theta_deg: float
    phi_deg: float
    mean: float
    sd: float
    quantiles: dict  # {level: value}
    p_within: dict  # {threshold: probability}


class LinearStats(NamedTuple):
    mean: float  # first-order mean, averaged over the targets
    sd: float  # first-order SD, RMS over the targets
    sd_by_target: list


class Sensitivity(NamedTuple):
    per_unit: float  # d output / d source, mean over the targets
    per_unit_rms: float
    per_unit_by_target: list
    sd_contribution: float  # |J| sigma, RMS over the targets
    unit: str


class OutputStats(NamedTuple):
    """One output of a Monte Carlo run, pooled over the targets and per target."""

    unit: str
    meaning: str
    mean: float
    sd: float
    sem: float
    min: float
    max: float
    quantiles: dict
    p_within: dict
    per_target: list  # [TargetStats]
    linear: LinearStats | None
    sensitivities: dict | None  # {source: Sensitivity}


class LinearOutput(NamedTuple):
    """One output of the linearised propagation (the linear kind)."""

    unit: str
    meaning: str
    mean: float
    sd: float
    linear: LinearStats
    sensitivities: dict


def sensitivities(lin: LinearResult, k: int) -> dict:
    """Per source: d output / d source (mean over targets) and |J| sigma (RSS over
    targets / sqrt(T), i.e. the RMS contribution)."""
    out = {}
    # Rounding noise (|J| ~ 1e-17 where a source cannot act) is not a sensitivity.
    floor_j = 1e-12 * max(1.0, float(np.max(np.abs(lin.jacobian[:, k, :]))))
    floor_c = 1e-12 * max(1e-300, float(np.max(lin.contribution_sd[:, k, :])))
    for i, n in enumerate(PERTURBATION_FIELDS):
        j = np.where(np.abs(lin.jacobian[:, k, i]) > floor_j, lin.jacobian[:, k, i], 0.0)
        c = np.where(lin.contribution_sd[:, k, i] > floor_c, lin.contribution_sd[:, k, i], 0.0)
        if np.all(j == 0) and np.all(c == 0):
            continue
        out[n] = Sensitivity(float(np.mean(j)), float(np.sqrt(np.mean(j**2))), j.tolist(),
                             float(np.sqrt(np.mean(c**2))),
                             f"{OUTPUTS[k].unit}/{REGISTRY[n].unit}")
    return out


def linear_stats(lin: LinearResult, k: int) -> LinearStats:
    return LinearStats(float(np.mean(lin.first_order_mean[:, k])),
                       float(np.sqrt(np.mean(lin.sd[:, k] ** 2))), lin.sd[:, k].tolist())


def _levels(values: dict, levels, column) -> dict:
    return {f"{q:g}": float(column[i]) for i, q in enumerate(levels)}


def output_stats(study: Study, mc: MonteCarloResult, lin: LinearResult | None) -> dict:
    """{output: OutputStats} of a Monte Carlo run (and its linearisation)."""
    targets = np.asarray(study.scenario.targets_deg)
    pool, pt = mc.pooled, mc.per_target
    out = {}
    for k, o in enumerate(OUTPUTS):
        thr = mc.thresholds.get(o.name, [])
        per_target = [
            TargetStats(float(targets[t, 0]), float(targets[t, 1]), float(pt["mean"][t, k]),
                        float(pt["sd"][t, k]),
                        {f"{q:g}": float(pt["quantiles"][i, t, k])
                         for i, q in enumerate(pt["quantile_levels"])},
                        {f"{th:g}": float(pt["p_within"][t, k, i]) for i, th in enumerate(thr)})
            for t in range(len(targets))]
        out[o.name] = OutputStats(
            o.unit, o.meaning, float(pool["mean"][k]), float(pool["sd"][k]),
            float(pool["sem"][k]), float(pool["min"][k]), float(pool["max"][k]),
            {f"{q:g}": float(pool["quantiles"][i, k])
             for i, q in enumerate(pool["quantile_levels"])},
            {f"{t:g}": float(pool["p_within"][k, i]) for i, t in enumerate(thr)},
            per_target,
            linear_stats(lin, k) if lin is not None else None,
            sensitivities(lin, k) if lin is not None else None)
    return out


def linear_outputs(lin: LinearResult) -> dict:
    """{output: LinearOutput} of the linearised propagation."""
    out = {}
    for k, o in enumerate(OUTPUTS):
        ls = linear_stats(lin, k)
        out[o.name] = LinearOutput(o.unit, o.meaning, ls.mean, ls.sd, ls, sensitivities(lin, k))
    return out


def flag_fractions(mc: MonteCarloResult) -> dict:
    """{flag: fraction of samples x targets}."""
    return {f: float(v) for f, v in zip(FLAG_NAMES, mc.flag_fraction_pooled, strict=True)}


# --- comparison with the seed's measurements --------------------------------------------------

class ComparisonRow(NamedTuple):
    seed_mean: float
    seed_sd: float
    errorlab_mean: float  # per point (Monte Carlo or linear), pooled over the targets
    errorlab_sd: float
    mean_check: PredictiveCheck | None  # the measured mean in the experiment's predictive
    sd_check: PredictiveCheck | None  # ... and its SD (None without a design)
    variance_ratio: float | None  # E[predicted s^2] / measured s^2 (a variance share)


class Design(NamedTuple):
    """How the experiment is simulated: trials x targets points, replicated."""

    trials: int
    targets: int
    replications: int
    level: float  # of the predictive intervals


class Comparison(NamedTuple):
    experiment: str
    variant: str
    label: str
    section: str
    note: str
    verdict: str  # one sentence computed from the checks
    rows: dict  # {output: ComparisonRow}
    design: Design | None
    explanation: list  # [str]: which sources move each output's mean and SD (linear)
    predictive: dict | None = None  # {output: {"mean": draws, "sd": draws}} (not in JSON)


def comparison(experiment: str | None, outputs: dict, variant: str = "base",
               draws: ExperimentDraws | None = None, level: float = 0.9,
               explanation: list | None = None) -> Comparison | None:
    """The study's outputs ({name: stats with mean and sd}) beside a seed experiment; with
    ``draws`` (the experiment simulated as it was run) the measured mean and SD are placed
    in their predictive distributions."""
    if experiment is None:
        return None
    m = MEASURED[experiment]
    rows, predictive = {}, {}
    for name in JOINTS:
        seed_mean, seed_sd = getattr(m, name)
        o = outputs[name]
        checks = (None, None, None)
        if draws is not None:
            k = output_index(name)
            checks = (predictive_check(draws.mean[:, k], seed_mean, level),
                      predictive_check(draws.sd[:, k], seed_sd, level),
                      float(np.mean(draws.sd[:, k] ** 2) / seed_sd**2))
            predictive[name] = {"mean": draws.mean[:, k], "sd": draws.sd[:, k]}
        rows[name] = ComparisonRow(float(seed_mean), float(seed_sd), o.mean, o.sd, *checks)
    design = None if draws is None else Design(draws.trials, draws.targets,
                                               draws.replications, level)
    verdict = comparison_verdict(rows, design)
    return Comparison(experiment, variant, m.label, m.section, m.note + ". " + verdict,
                      verdict, rows, design, list(explanation or []),
                      predictive if draws is not None else None)


def _label(name: str) -> str:
    return BY_NAME[name].label.removesuffix(" error")


def comparison_verdict(rows: dict, design: Design | None) -> str:
    """One sentence from the predictive checks: which measured means and SDs fall inside
    the experiment's predictive intervals, and which do not (with their tail
    probabilities). Without a design, only the variance ratios (no test)."""
    if design is None:
        return ("Not simulated as an experiment (no design): predicted/measured variance "
                + ", ".join(f"{_label(k)} {(r.errorlab_sd / r.seed_sd) ** 2:.2f}"
                            for k, r in rows.items() if r.seed_sd > 0))
    inside, outside = [], []
    floor = 1.0 / design.replications
    for k, r in rows.items():
        for what, c in (("mean", r.mean_check), ("SD", r.sd_check)):
            item = f"{_label(k)} {what}"
            if c.verdict == "inside":
                inside.append(item)
            else:
                p = f"p < {floor:.1g}" if c.p_two_sided < floor else f"p = {c.p_two_sided:.2g}"
                outside.append(f"{item} ({c.verdict} the interval, two-sided {p})")
    n = len(inside) + len(outside)
    text = (f"Simulated as run ({design.trials} trials x {design.targets} targets, "
            f"{design.replications} replicates): {len(inside)} of the {n} measured "
            f"statistics fall inside their {design.level:.0%} predictive intervals")
    text += f" ({', '.join(inside)})" if inside else ""
    if outside:
        text += "; outside: " + "; ".join(outside)
    return text


def explain(lin: LinearResult, distributions: dict) -> list:
    """Per joint output, from the linearisation at the sources' expectations: which
    sources move its mean (first order, J E[x]) and which make up its SD (|J| sigma, RMS
    over the targets, as shares of the linear variance)."""
    out = []
    names = list(PERTURBATION_FIELDS)
    for name in JOINTS:
        k = index(name)
        unit = BY_NAME[name].unit
        shifts = []
        for i, n in enumerate(names):
            d = distributions.get(n)
            mu = d.expectation if d is not None else 0.0
            shift = float(np.mean(lin.jacobian[:, k, i])) * mu
            if abs(shift) > 1e-6:
                shifts.append((abs(shift), f"{n} ({shift:+.3g} {unit})"))
        var = np.mean(lin.contribution_sd[:, k, :] ** 2, axis=0)
        total = float(np.sum(var))
        parts = sorted(((float(v), n) for v, n in zip(var, names, strict=True) if v > 0),
                       reverse=True)
        text = f"{_label(name)}: "
        if shifts:
            text += "the mean is moved by " + ", ".join(t for _, t in sorted(shifts,
                                                                          reverse=True))
        else:
            text += "no source of this study moves the mean (none with a mean reaches it)"
        if total > 0:
            top = [f"{n} ({np.sqrt(v):.3g} {unit}, {v / total:.0%} of the variance)"
                   for v, n in parts[:3] if v / total >= 0.05]
            text += (f"; the SD ({np.sqrt(total):.3g} {unit}, linear) comes from "
                     + (", ".join(top) if top else "many small contributions"))
        else:
            text += "; no source of this study moves it"
        out.append(text + ".")
    return out


# --- tables ------------------------------------------------------------------------------------

ROUNDING = 1e-12  # relative to an output's largest sensitivity: rounding, not an effect


def sensitivity_table(lin: LinearResult) -> pd.DataFrame:
    """One row per (output, source, target) that the source moves (its sensitivity or
    SD contribution above ROUNDING of the output's largest)."""
    import pandas as pd

    rows = []
    for k, o in enumerate(OUTPUTS):
        # Rounding, not an effect: where a source moves an output not at all, the
        # linearisation leaves 1e-17 to 1e-33 (XLA's trigonometry, fastmath.native).
        j_noise = ROUNDING * np.abs(lin.jacobian[:, k, :]).max()
        c_noise = ROUNDING * lin.contribution_sd[:, k, :].max()
        for i, n in enumerate(PERTURBATION_FIELDS):
            for t in range(lin.jacobian.shape[0]):
                if (abs(lin.jacobian[t, k, i]) <= j_noise
                        and lin.contribution_sd[t, k, i] <= c_noise):
                    continue
                rows.append({"output": o.name, "source": n, "target": t,
                             "per_unit": lin.jacobian[t, k, i],
                             "sd_contribution": lin.contribution_sd[t, k, i]})
    return pd.DataFrame(rows)


def per_target_table(study: Study, mc: MonteCarloResult) -> pd.DataFrame:
    import pandas as pd

    rows = []
    t = np.asarray(study.scenario.targets_deg)
    pt = mc.per_target
    for j in range(len(t)):
        for k, o in enumerate(OUTPUTS):
            row = {"target": j, "theta_deg": t[j, 0], "phi_deg": t[j, 1], "output": o.name,
                   "mean": pt["mean"][j, k], "sd": pt["sd"][j, k], "sem": pt["sem"][j, k]}
            for i, q in enumerate(pt["quantile_levels"]):
                row[f"q{q:g}"] = pt["quantiles"][i, j, k]
            rows.append(row)
    return pd.DataFrame(rows)


# --- variance budget -------------------------------------------------------------------------

class VarianceBudget(NamedTuple):
    """Shares of an output's Monte Carlo variance that add up to 1 (averaged over the
    targets): the first-order term of each source, (J_i sigma_i)^2, the cross terms of
    correlated sources, 2 J_i J_j Sigma_ij, and the residue, Monte Carlo minus linear
    (nonlinearity and interactions). For a norm (the tip error) the mean square E[y^2]
    is decomposed instead, which the landing vector's first-order terms add up to (its
    variance does not decompose by source)."""

    output: str
    quantity: str  # "variance" or "mean square"
    total: float  # what is decomposed, Monte Carlo (linear where there is no Monte Carlo)
    sources: dict  # {source: share}
    correlation: float  # share of the cross terms
    nominal: float  # share of the nominal offset's square (norms; 0 at a perfect plan)
    residue: float  # Monte Carlo minus linear, share (None without Monte Carlo)
    monte_carlo: bool


def variance_budget(lin: LinearResult, name: str, mc: OutputStats | None = None
                    ) -> VarianceBudget:
    """The ``VarianceBudget`` of output ``name`` from the linearisation ``lin`` and, when
    given, the Monte Carlo statistics ``mc`` (per target)."""
    from ..propagate.linear import NORMS

    k = index(name)
    sd, cov_x = lin.source_sd, lin.source_covariance
    norm = name in NORMS
    if norm:
        jv = lin.vector_jacobian[NORMS.index(name)]  # (T, 3, F)
        per = np.sum(jv**2, axis=1) * sd**2  # (T, F)
        linear_total = np.einsum("tai,ij,taj->t", jv, cov_x, jv)
        nominal = np.sum(lin.vector_nominal[NORMS.index(name)] ** 2, axis=-1)
    else:
        j = lin.jacobian[:, k, :]
        per = (j * sd) ** 2
        linear_total = np.einsum("ti,ij,tj->t", j, cov_x, j)
        nominal = np.zeros(j.shape[0])
    if mc is not None:
        m = np.array([t.mean for t in mc.per_target])
        s = np.array([t.sd for t in mc.per_target])
        total = float(np.mean(m**2 + s**2) if norm else np.mean(s**2))
    else:
        total = float(np.mean(linear_total + nominal))
    scale = 1.0 / total if total > 0 else 0.0
    mean_per = per.mean(axis=0)
    big = mean_per.max() if mean_per.size else 0.0
    shares = {n: float(v * scale) for n, v in zip(PERTURBATION_FIELDS, mean_per, strict=True)
              if v > 1e-12 * big and v > 0}
    lin_mean = float(np.mean(linear_total))
    cross = (lin_mean - float(mean_per.sum())) * scale
    nom = float(np.mean(nominal)) * scale
    residue = (total - lin_mean - float(np.mean(nominal))) * scale if mc is not None else None
    return VarianceBudget(name, "mean square" if norm else "variance", total, shares,
                          float(cross), nom, residue, mc is not None)
