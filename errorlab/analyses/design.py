"""Study kind ``design``: which set-up makes the planner hit the target most often?

The design variables are scenario parameters with bounds (``design_config``); the
objective is P(spec) for one or several outputs, a quantile, or mean + k SD, pooled over
the scenario's targets or over a fundus region with a weighting, optionally with
constraints on the rates of reachability flags. The run:

1. optimises each evaluated side (the discrete variable) by projected Adam on the
   smoothed objective with the smooth planner, its gradient by forward-mode autodiff on
   common random numbers, the temperature lowered in stages
   (``propagate.optimise``, ``propagate.descent``, method and bias in
   ``propagate.smooth``);
2. keeps the side whose optimum is best with the scenario's own (discrete) planner on
   the last stage's draws (constraints met first);
3. differentiates the smoothed objective at the optimum (gradient with its standard
   error, Hessian by differences): the sensitivity of the optimum to each variable;
4. verifies baseline and optimum by plain Monte Carlo on fresh, common draws with the
   discrete planner (``design_verify``: Wilson intervals and the paired difference);
5. states the smoothing bias at the final temperature against its bound, and the
   difference between the smooth and the discrete planner on the same draws.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .. import heap
from ..outputs import FLAG_NAMES
from ..propagate.descent import HOLD_SE, Settings, descend, sensitivity
from ..propagate.montecarlo import BLOCK, draw_blocks
from ..propagate.optimise import DesignProblem
from ..propagate.smooth import bias_bound
from ..study import Study
from . import common
from . import design_verify as V
from .design_config import CONSTRAINTS, DESIGN, OBJECTIVE, REGION, VARIABLES, estimate, parse
from .interface import Analysis, register

if TYPE_CHECKING:  # pandas is imported where it is used (0.4 s at start-up)
    import pandas as pd
VERIFY_SEED_OFFSET = 1_000_003  # fresh draws, as the tolerance kind's verification


class VariableResult(NamedTuple):
    unit: str
    low: float
    high: float
    start: float
    optimum: float
    gradient: float  # d objective / d variable at the optimum, per unit (smoothed)
    gradient_se: float | None  # its standard error over the last stage's draws
    curvature: float  # d2 objective / d variable2, per unit^2
    at_bound: str | None  # "low" / "high"
    slope_resolved: bool | None  # |gradient| > 2 standard errors


class SideResult(NamedTuple):
    side: int
    hard_objective: float  # discrete planner, last stage's draws
    hard_rates: list
    optimum: dict  # {variable: value}


class Bias(NamedTuple):
    temperature: float  # the final stage's, a fraction of the limit
    tau: list  # in each output's unit
    measured: float  # smoothed - hard on the last stage's draws (smooth planner)
    se: float | None
    bound: float | None  # the first-order bound (propagate.smooth)
    f_max: list  # the density in the bound, per output (per unit of the output)
    within_bound: bool | None
    planner: float  # hard, smooth planner - hard, discrete planner (same draws)


class ConstraintResult(NamedTuple):
    max_rate: float
    baseline: V.Estimate
    optimum: V.Estimate
    smoothed_at_optimum: float  # the last stage's smoothed rate
    meets: bool  # the optimum's verified rate <= max_rate


class DesignSummary(NamedTuple):
    objective: dict  # measure, label, outputs, limits, level, k, targets, unit
    variables: dict  # {name: VariableResult}
    sides: list  # [SideResult]
    chosen_side: int
    baseline_side: int
    path: list  # [Step]
    baseline: V.Estimate
    optimum: V.Estimate
    difference: V.Difference
    constraints: dict  # {flag: ConstraintResult}
    flags: dict  # {flag: {"baseline": rate, "optimum": rate}}
    bias: Bias
    hessian: list  # per unit_i unit_j
    settings: dict
    headline: str


class Result(NamedTuple):
    summary: DesignSummary
    points: pd.DataFrame  # per case and target: weight, baseline, optimum


# --- run --------------------------------------------------------------------------------------

def _hard(problem: DesignProblem, y: np.ndarray, fl: np.ndarray) -> tuple[float, list]:
    """The discrete planner's objective and constraint rates of (N, C, T, .) samples."""
    obj, w = problem.objective, problem.cases.weights
    if obj.measure == "probability":
        value = float(np.mean(V.pooled(V.spec_pass(y, obj.limits), w)))
    else:
        value = V.objective_value(y[..., 0], w, obj.measure, obj.level, obj.k)
    rates = [float(np.mean(V.pooled(fl[..., FLAG_NAMES.index(f)], w))) for f in obj.flags]
    return value, rates


def _better(problem: DesignProblem, a: SideResult, b: SideResult) -> bool:
    """a before b: constraints met first, then the objective."""
    limits = [r for _, r in problem.objective.constraints]
    ok_a = all(x <= m for x, m in zip(a.hard_rates, limits, strict=True))
    ok_b = all(x <= m for x, m in zip(b.hard_rates, limits, strict=True))
    if ok_a != ok_b:
        return ok_a
    if problem.objective.maximise:
        return a.hard_objective > b.hard_objective
    return a.hard_objective < b.hard_objective


def design_problem(study: Study, side: int, draws) -> DesignProblem:
    """The study's design problem on one o'clock side (the discrete variable)."""
    cfg, sc = study.config, study.scenario
    if side != sc.layout.side:
        sc = dataclasses.replace(sc, layout=dataclasses.replace(sc.layout, side=side))
    return DesignProblem(sc, cfg.cases, cfg.variables, cfg.objective, draws, cfg.samples,
                         int(study.analysis["seed"]))


def _optimise_sides(study: Study, draws, progress: bool) -> tuple[dict, int]:
    cfg = study.config
    settings = Settings(cfg.learning_rate, cfg.iterations, cfg.temperatures)
    bar = _progress(len(cfg.sides) * len(cfg.temperatures) * cfg.iterations, progress)
    runs, best = {}, None
    for side in cfg.sides:
        problem = design_problem(study, side, draws)
        d = descend(problem, settings, bar.update)
        y, fl = problem.discrete(d.u, d.draws.x)
        value, rates = _hard(problem, y, fl)
        res = SideResult(side, value, rates,
                         dict(zip([v.name for v in cfg.variables], problem.values(d.u).tolist(),
                                  strict=True)))
        runs[side] = (problem, d, res)
        if best is None or _better(problem, res, runs[best][2]):
            best = side
    bar.close()
    return runs, best


def _bias(problem: DesignProblem, d, hard_discrete: float) -> Bias:
    """The smoothing bias at the final temperature on the last stage's draws, against the
    first-order bound of ``propagate.smooth`` (f_max from the draws' histogram)."""
    obj, aux, t = problem.objective, d.aux, d.temperature
    planner = float(aux["hard"]) - hard_discrete
    if obj.measure == "mean_sd":
        return Bias(t, [], 0.0, 0.0, 0.0, [], True, planner)
    density = np.atleast_2d(aux["density"])
    if obj.measure == "probability":
        taus = [t * lim for lim in obj.limits]
    else:
        taus = [t * d.scale]
    f_max = [float(row.max()) for row in density]
    bound = sum(bias_bound(f, tau) for f, tau in zip(f_max, taus, strict=True))
    measured = float(aux["bias"])
    se = None
    if obj.measure == "probability":
        se = float(aux["bias_sd"]) / math.sqrt(problem.samples)
    else:  # |Q_tau - Q| <= bound(F) / f_min over the window
        f_min = float(density[0].min())
        bound = bound / f_min if f_min > 0 else math.inf
    return Bias(t, taus, measured, se, bound, f_max, abs(measured) <= bound, planner)


def _verify(study: Study, base: DesignProblem, best: DesignProblem, u_best, draws):
    cfg = study.config
    obj, w = cfg.objective, cfg.cases.weights
    n = cfg.verify_samples
    x = np.asarray(draw_blocks(draws, np.arange(math.ceil(n / BLOCK)),
                               int(study.analysis["seed"]) + VERIFY_SEED_OFFSET))[:n]
    yb, fb = base.discrete(base.start, x)
    yo, fo = best.discrete(u_best, x)
    if obj.measure == "probability":
        pb, po = V.pooled(V.spec_pass(yb, obj.limits), w), V.pooled(V.spec_pass(yo, obj.limits), w)
        eb, eo, diff = V.proportion(pb), V.proportion(po), V.paired_difference(po, pb, True)
    else:
        eb, eo, diff = V.bootstrap_pair(yb[..., 0], yo[..., 0], w, obj.measure, obj.level, obj.k,
                                        int(study.analysis["seed"]))
    rates = {f: (V.proportion(V.pooled(fb[..., i], w)), V.proportion(V.pooled(fo[..., i], w)))
             for i, f in enumerate(FLAG_NAMES)}
    points = _points(cfg, V.per_point(yb, w, obj.measure, obj.limits, obj.level, obj.k),
                     V.per_point(yo, w, obj.measure, obj.limits, obj.level, obj.k))
    return eb, eo, diff, rates, points


def _points(cfg, base: np.ndarray, opt: np.ndarray) -> pd.DataFrame:
    import pandas as pd

    t = cfg.cases.targets_deg
    rows = [{"case": c, "target": j, "theta_deg": t[c, j, 0], "phi_deg": t[c, j, 1],
             "weight": cfg.cases.weights[c, j], "baseline": base[c, j], "optimum": opt[c, j],
             "difference": opt[c, j] - base[c, j]}
            for c in range(t.shape[0]) for j in range(t.shape[1])]
    return pd.DataFrame(rows)


def _variables(cfg, problem: DesignProblem, d, sens) -> dict:
    out = {}
    values = problem.values(d.u)
    for j, v in enumerate(cfg.variables):
        se = float(sens.gradient_se[j])
        at = "low" if d.u[j] <= 1e-9 else "high" if d.u[j] >= 1 - 1e-9 else None
        out[v.name] = VariableResult(
            v.unit, v.low, v.high, v.start, float(values[j]), float(sens.gradient[j]),
            se if math.isfinite(se) else None, float(sens.hessian[j, j]), at,
            bool(abs(sens.gradient[j]) > 2 * se) if math.isfinite(se) else None)
    return out


def run(study: Study, progress: bool = False) -> Result:
    cfg = study.config
    draws = common.problem_of(study).draws
    runs, chosen = _optimise_sides(study, draws, progress)
    problem, d, res = runs[chosen]
    sens = sensitivity(problem, d)
    heap.between_parts()  # the smoothed objective's programs are done (errorlab.heap)
    baseline_side = int(study.scenario.layout.side)
    base = (runs[baseline_side][0] if baseline_side in runs
            else design_problem(study, baseline_side, draws))
    eb, eo, diff, rates, points = _verify(study, base, problem, d.u, draws)
    constraints = {f: ConstraintResult(m, rates[f][0], rates[f][1],
                                       float(np.atleast_1d(d.aux["rates"])[i]),
                                       rates[f][1].value <= m)
                   for i, (f, m) in enumerate(cfg.objective.constraints)}
    summary = DesignSummary(
        objective=_objective_info(cfg), variables=_variables(cfg, problem, d, sens),
        sides=[r[2] for r in runs.values()], chosen_side=chosen, baseline_side=baseline_side,
        path=d.path, baseline=eb, optimum=eo, difference=diff, constraints=constraints,
        flags={f: {"baseline": b.value, "optimum": o.value} for f, (b, o) in rates.items()},
        bias=_bias(problem, d, res.hard_objective), hessian=sens.hessian.tolist(),
        settings=_settings(cfg, d), headline="")
    return Result(summary._replace(headline=headline(summary)), points)


def _objective_info(cfg) -> dict:
    from .design_config import objective_label

    o = cfg.objective
    return {"measure": o.measure, "label": objective_label(o), "outputs": list(o.outputs),
            "limits": list(o.limits) or None, "level": o.level if o.measure == "quantile"
            else None, "k": o.k if o.measure == "mean_sd" else None, "unit": o.unit,
            "maximised": o.maximise,
            "targets": "region" if cfg.region is not None else "scenario",
            "region": cfg.region, "cases": int(cfg.cases.weights.shape[0]),
            "targets_per_case": int(cfg.cases.weights.shape[1])}


def _settings(cfg, d) -> dict:
    return {"optimizer": "adam (optax), projected onto the bounds; cosine decay of the "
                         "learning rate to 5 %; a variable is held while its gradient is "
                         f"within {HOLD_SE:g} standard errors of zero",
            "learning_rate": cfg.learning_rate, "iterations_per_stage": cfg.iterations,
            "temperatures": list(cfg.temperatures), "samples_per_stage": cfg.samples,
            "verify_samples": cfg.verify_samples, "penalty": cfg.penalty,
            "gradient": "forward-mode autodiff (jax.jacfwd) of the smoothed objective on "
                        "common random numbers, smooth planner (soft trocar choice, exact "
                        "initial position)",
            "evaluation": "the scenario's planner (trocar_selection, initial_position as "
                          "given; the seed's by default), hard indicators"}


def _pct(p: float) -> str:
    return f"{100 * p:.1f} %"


def _value_text(s: DesignSummary, e: V.Estimate) -> str:
    if s.objective["measure"] == "probability":
        return f"{_pct(e.value)} (95 % CI {_pct(e.ci_low)} to {_pct(e.ci_high)})"
    u = s.objective["unit"]
    return f"{e.value:.4g} {u} (95 % CI {e.ci_low:.4g} to {e.ci_high:.4g} {u})"


def _sign_text(dif: V.Difference) -> str:
    if dif.sign_test_p is None:
        return ""
    return (f"; {dif.discordant_better} draws better, {dif.discordant_worse} worse, "
            f"test p = {dif.sign_test_p:.2g}")


def headline(s: DesignSummary) -> str:
    """One sentence from the verified numbers."""
    dif = s.difference
    prob = s.objective["measure"] == "probability"
    scale, unit = (100.0, " pp") if prob else (1.0, f" {s.objective['unit']}")
    text = (f"{s.objective['label']}: baseline {_value_text(s, s.baseline)}, optimum "
            f"{_value_text(s, s.optimum)}; difference {scale * dif.estimate:+.3g}{unit} "
            f"(95 % CI {scale * dif.ci_low:+.3g} to {scale * dif.ci_high:+.3g}{unit}, "
            f"{dif.method}{_sign_text(dif)}): ")
    if dif.improves:
        return text + "the optimum is significantly better than the baseline."
    if dif.verdict == "worse":
        return text + "the optimum is significantly WORSE than the baseline."
    return text + "the optimum does NOT beat the baseline significantly."


# --- summary, tables, report --------------------------------------------------------------

def summary(study: Study, r: Result) -> dict:
    return {"design": r.summary}


def tables(study: Study, r: Result) -> dict:
    import pandas as pd

    s = r.summary
    names = list(s.variables)
    path = pd.DataFrame([{"stage": p.stage, "iteration": p.iteration,
                          "temperature": p.temperature, "objective_smoothed": p.objective,
                          "objective_hard": p.hard, "penalty": p.penalty,
                          **dict(zip(names, p.values, strict=True)),
                          **{f"held[{n}]": h for n, h in zip(names, p.held, strict=True)}}
                         for p in s.path])
    variables = pd.DataFrame([{"variable": n, **v._asdict()} for n, v in s.variables.items()])
    return {"design_path": path, "design_variables": variables, "design_targets": r.points}


def report(page, study: Study, r: Result) -> None:
    from .design_report import design_report

    design_report(page, study, r)


def run_rows(study: Study, r: Result) -> list:
    cfg = study.config
    region = []
    if cfg.region is not None:  # the region's grid replaces the scenario's targets
        g = cfg.region
        region = [("targets", int(np.prod(cfg.cases.weights.shape)),
                   "grid points of the region, each planned as its own target"),
                  ("target directions (θ, φ)",
                   f"every {g['pole_angle_step_deg']:g}° from the posterior pole (θ = 180°) "
                   f"to {g['pole_angle_max_deg']:g}° from it, every {g['phi_step_deg']:g}° "
                   f"in φ", "deg")]
    return region + [("design variables", len(cfg.variables), ""),
            ("o'clock sides evaluated", ", ".join(map(str, cfg.sides)), ""),
            ("planning cases x targets", int(np.prod(cfg.cases.weights.shape)), ""),
            ("draws per stage", cfg.samples, ""), ("stages", len(cfg.temperatures), ""),
            ("Adam steps per stage", cfg.iterations, ""),
            ("verification samples", cfg.verify_samples, "fresh, common to both designs"),
            ("seed", study.analysis["seed"], "")]


def lines(study: Study, r: Result) -> list:
    s = r.summary
    out = [f"  {s.headline}"]
    for n, v in s.variables.items():
        out.append(f"  {n:<32} {v.start:10.4g} -> {v.optimum:10.4g} {v.unit}"
                   + (f"  (at the {v.at_bound} bound)" if v.at_bound else ""))
    return out


class _NoBar:
    def update(self, n: int) -> None:
        pass

    def close(self) -> None:
        pass


def _progress(total: int, enabled: bool):
    """A progress bar over the Adam steps (on a terminal), or nothing."""
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, unit="step", leave=False)


ANALYSIS = register(Analysis(
    kind="design",
    summary_line="the set-up (scenario parameters in bounds) that maximises P(spec), or "
                 "minimises a quantile or mean + k SD, by gradient through the Monte Carlo",
    tables={"design": DESIGN, "design.variables": VARIABLES, "design.objective": OBJECTIVE,
            "design.region": REGION, "design.constraints": CONSTRAINTS},
    shared=frozenset({"sources", "correlation"}),
    analysis_keys=frozenset({"seed"}),
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=run_rows, lines=lines))
