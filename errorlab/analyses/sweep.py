"""Study kind ``sweep``: the seed's one-at-a-time protocol (Discussion, Fig. errorsourse).

Each source in ``[sweep]`` alone is set to each of its values (all others zero); a
least-squares line per source, target and joint gives the slopes, and, when the study
sweeps every source the seed's findings are about, a verdict on each finding
(``seed.findings``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .. import heap
from ..model.pytree import replace
from ..model.scene import BeliefModel, BeliefSwitches
from ..propagate.sweep import fit_lines, run_sweep
from ..report import figures as F
from ..report.html import TableBlock
from ..report.sections import targets_text
from ..schema import Flag, Numbers, as_table, check_table, reject
from ..seed.findings import (
    SEED_SWEEPS,
    OptionFindings,
    has_seed_sweep,
    option_alternatives,
    seed_findings,
)
from ..sources import REGISTRY, value_range
from ..study import FUNCTION1_SOURCES, Study, unknown_source, unused_without_image
from .interface import Analysis, Cost, register

if TYPE_CHECKING:  # pandas is imported where it is used (0.4 s at start-up)
    import pandas as pd
FINDINGS = {"belief_options": Flag("also state the seed's findings under every other value "
                                   "of each belief option (scenario.belief, docs/model.md "
                                   "9a), one option changed at a time", False)}


class Config(NamedTuple):
    sweeps: dict  # {source: [values in the source's unit]}
    belief_options: bool = False


class Result(NamedTuple):
    table: pd.DataFrame  # source, value, target, theta_deg, phi_deg, every output
    fits: pd.DataFrame  # source, target, output, slope, intercept, r2, max_deviation
    findings: list  # [Finding] (empty unless the seed's sources are all swept)
    by_option: list = []  # [OptionFindings]: the study's belief first, then each change


def parse(ctx) -> Config:
    path, scenario = ctx.path, ctx.scenario
    table = as_table(path, "sweep", ctx.table("sweep"), "a table of source = [values, ...]")
    if not table:
        raise reject(path, "sweep", table, "a [sweep] table of source = [values, ...] for "
                     "kind = sweep")
    out = {}
    for n, vals in table.items():
        key = f"sweep.{n}"
        if n not in REGISTRY:
            raise unknown_source(path, key, n)
        if n in FUNCTION1_SOURCES and not scenario.through_image:
            raise unused_without_image(path, key)
        low, high, why = value_range(n, scenario)
        values = Numbers("", unit=REGISTRY[n].unit, min_length=2,
                         max_length=1000).check(path, key, vals)
        if len(set(values)) < 2:
            raise reject(path, key, vals, "at least two different values (a line is fitted "
                         "through them)")
        for i, x in enumerate(values):
            if not low - 1e-12 <= x <= high + 1e-12:
                raise reject(path, f"{key}[{i}]", x, why)
        out[n] = values
    options = check_table(path, "findings", ctx.table("findings"), FINDINGS)["belief_options"]
    if options and not has_seed_sweep(out):
        raise reject(path, "findings.belief_options", True, "false unless [sweep] sweeps "
                     "every source of the seed's findings (" + ", ".join(SEED_SWEEPS) + ")")
    return Config(out, options)


def estimate(study: Study) -> Cost:
    n = sum(len(v) for v in study.config.sweeps.values())
    runs = 1 + (len(option_alternatives(study.scenario.belief))
                if study.config.belief_options else 0)
    return Cost(runs * n * study.n_targets, 0,
                shapes=f"the model for {runs} batch(es) of {n} runs x {study.n_targets} "
                "targets")


def run(study: Study, progress: bool = False) -> Result:
    table = run_sweep(study.scenario, study.config.sweeps)
    fits = fit_lines(table)
    findings = seed_findings(fits, study.scenario.belief) \
        if has_seed_sweep(study.config.sweeps) else []
    by_option = []
    if study.config.belief_options:
        belief = study.scenario.belief
        by_option.append(OptionFindings("(the study's)", "", True, findings))
        # The other beliefs share one model program: their choices as traced switches
        # (BeliefSwitches), where each static BeliefModel would compile a program of its
        # own. The study's own run above keeps its static program.
        heap.between_parts()  # the study's own belief's programs (errorlab.heap)
        for option, value in option_alternatives(belief):
            changed = BeliefModel(**{**belief.__dict__, option: value})
            alt = fit_lines(run_sweep(replace(study.scenario,
                                              belief=BeliefSwitches.of(changed)),
                                      study.config.sweeps))
            by_option.append(OptionFindings(option, value, False,
                                            seed_findings(alt, changed)))
    return Result(table, fits, findings, by_option)


def summary(study: Study, r: Result) -> dict:
    out = {"fits": r.fits.to_dict(orient="records"), "findings": r.findings,
           "belief": dict(study.scenario.belief.__dict__)}
    if r.by_option:
        out["findings_by_option"] = r.by_option
    return {"sweep": out}


def tables(study: Study, r: Result) -> dict:
    return {"sweep": r.table, "fits": r.fits}


def effect_groups(table, tol: float = 1e-9) -> dict:
    """{"joints": [...], "depth": [...], "visible_only": [...], "none": [...]}: the swept
    sources that move a joint angle, the depth, only the visible-area centre, nothing."""
    out = {"joints": [], "depth": [], "visible_only": [], "none": []}
    for s, g in table.groupby("source", sort=False):
        moves = {o: float(np.nanmax(np.abs(g[o].to_numpy(dtype=float))))
                 for o in ("theta2_error_deg", "theta4_error_deg", "depth_error_mm")
                 if o in g}
        vis = float(np.nanmax(np.abs(g["visible_centre_error_mm"].to_numpy(dtype=float)))) \
            if "visible_centre_error_mm" in g else 0.0
        if max(moves.get("theta2_error_deg", 0), moves.get("theta4_error_deg", 0)) > tol:
            out["joints"].append(s)
        if moves.get("depth_error_mm", 0) > tol:
            out["depth"].append(s)
        if max(moves.values(), default=0.0) <= tol:
            out["visible_only" if vis > tol else "none"].append(s)
    return out



def report(page, study: Study, r: Result) -> None:
    groups = effect_groups(r.table)
    runs = len(r.table) // max(study.n_targets, 1)
    where = (f"at {study.n_targets} targets ({targets_text(study.scenario.targets_deg)}; "
             f"{runs} model runs, each at every target)")
    page.section("Error-source sweeps (the seed's Fig. errorsourse)", "sweep")
    page.figure(
        "sweep_joints", lambda: F.sweep_figure(r.table, r.fits, groups["joints"]),
        "Each error source alone, swept over its values (all others zero), against the "
        f"resulting θ2 (t2) and θ4 (t4) errors {where}, as in the seed's Fig. errorsourse: "
        "points are computed, lines are the least-squares fits, one line style per target. "
        "Panels of one input unit share their y axis, so their slopes compare by eye.",
        alt="input error vs joint error per source")
    page.figure(
        "sweep_slopes",
        lambda: F.slopes_figure(r.fits, list(dict.fromkeys(groups["joints"] + groups["depth"]))),
        "|slope| of the least-squares lines, mean over the targets (bars; the black line "
        f"spans the targets' range), per source and joint {where}; one row of panels per "
        "input unit (deg, mm, %), θ2 and θ4 (left, deg per input unit) and Z (right, mm per "
        "input unit).", alt="slopes per source and joint")
    depth = np.abs(r.table["depth_error_mm"].to_numpy(dtype=float))
    if depth.max() > 1e-9:
        page.figure(
            "sweep_depth",
            lambda: F.sweep_figure(r.table, r.fits, groups["depth"],
                                   outputs=("depth_error_mm",)),
            f"The same sweeps against the depth (Z) error {where}, with the least-squares "
            "lines, for the sources that change it.", alt="input error vs depth error")
    if groups["visible_only"]:
        page.figure(
            "sweep_visible_centre",
            lambda: F.visible_sweep_figure(r.table, groups["visible_only"]),
            "The sources that move neither joint nor the depth, against the error of the "
            f"visible-area centre (a distance, so V-shaped) {where}: they act only on the "
            "view (a correct detector reports the achieved eye pose, docs/model.md section "
            "9).", alt="input error vs visible-centre error")
    if groups["none"]:
        page.para("No effect on any output (|error| < 1e-9 everywhere): "
                  + ", ".join(f"`{s}`" for s in groups["none"]) + ". A source that moves "
                  "the world and the planner's belief together (a trocar planted off its "
                  "layout position is detected where it is), or the believed trocar and "
                  "targets together (an eye-centre translation with the trocar from the eye "
                  "pose and the RCM on the true trocar, docs/model.md section 9a), has no "
                  "effect on its own under the study's belief.")
    if depth.max() <= 1e-9:
        page.para(f"The Z (depth) error stays below 1e-9 mm ({depth.max():.1e} mm at most) "
                  "for every swept source, so it has no figure: none of them changes the "
                  "distance from the RCM to the target, which sets Z.")
    if r.findings:
        page.para(f"Under the study's belief ({belief_text(study.scenario.belief)}): "
                  + verdict_counts(r.findings) + " (verdicts from the fitted slopes, mean "
                  "|slope| over the targets: agrees, tie when the slopes the finding "
                  "compares are within a factor 1.1, differs).")
        rows = [[f.finding, f.seed, f.errorlab, (f.verdict, verdict_class(f.verdict)), f.note]
                for f in r.findings]
        page.table(TableBlock("The seed's findings vs errorlab",
                              ["finding", "seed's statement", "errorlab", "verdict", "note"],
                              ["", "", "slopes", "", ""], rows, [False] * 5))
    if r.by_option:
        findings_by_option(page, r.by_option)
    page.data_table("fits", "Fitted lines per source, target and joint",
                    note="r2 is meaningless where the joint barely moves (|slope| ~ 1e-16): "
                         "there it fits rounding noise.")


def belief_text(belief) -> str:
    return ", ".join(f"{k} = {v}" for k, v in belief.__dict__.items())


def verdict_counts(findings: list) -> str:
    """'errorlab agrees with N of the seed's M findings, ties on K, differs on L' with the
    findings' numbers, from the verdicts."""
    def which(v):
        return [f.finding for f in findings if f.verdict == v]

    parts = [f"errorlab agrees with {len(which('agrees'))} of the seed's {len(findings)} "
             f"findings ({', '.join(which('agrees')) or 'none'})"]
    for v, word in (("tie", "is tied on"), ("differs", "differs on")):
        if which(v):
            parts.append(f"{word} {', '.join(which(v))}")
    return "; ".join(parts)


def verdict_class(verdict: str) -> str:
    """CSS class of a verdict cell (a tie is not a difference)."""
    return {"agrees": "agrees", "tie": "tie", "differs": "differs"}[verdict]


def findings_by_option(page, by_option: list) -> None:
    """The seed's findings under each belief option, one option changed at a time."""
    page.section("The seed's findings under each belief option", "findings-by-option")
    names = [f.finding for f in by_option[0].findings]
    rows = []
    for o in by_option:
        label = "the study's belief" if o.is_study_choice else f"{o.option} = {o.value}"
        slopes = {f.finding: f.errorlab for f in o.findings}
        rows.append([label] + [(f.verdict, verdict_class(f.verdict)) for f in o.findings]
                    + [slopes["5"]])
    changed = [o for o in by_option[1:]
               if [f.verdict for f in o.findings] != [f.verdict for f in by_option[0].findings]]
    page.para("Each row changes one belief option of the study (docs/model.md section 9a) "
              "and repeats the sweep. " + (
                  "The verdicts change under " + "; ".join(
                      f"{o.option} = {o.value} (" + ", ".join(
                          f"finding {a.finding}: {b.verdict} -> {a.verdict}"
                          for a, b in zip(o.findings, by_option[0].findings, strict=True)
                          if a.verdict != b.verdict) + ")" for o in changed) + "."
                  if changed else "No verdict changes under any option."))
    page.table(TableBlock("Verdicts by belief option",
                          ["belief"] + [f"finding {n}" for n in names] + ["finding 5 slopes"],
                          [""] * (len(names) + 2), rows, [False] * (len(names) + 2)))


def run_rows(study: Study, r: Result) -> list:
    return [("error sources swept", len(study.config.sweeps), "one at a time, the others 0"),
            ("sweep model runs", len(r.table) // max(study.n_targets, 1), "")]


def lines(study: Study, r: Result) -> list:
    out = [f"  finding {f.finding}: {f.verdict.upper() if f.verdict != 'agrees' else 'agrees'}"
           f" - {f.seed}" for f in r.findings]
    for o in r.by_option[1:]:
        out.append(f"  with {o.option} = {o.value}: "
                   + ", ".join(f"{f.finding} {f.verdict}" for f in o.findings))
    return out


ANALYSIS = register(Analysis(
    kind="sweep",
    summary_line="each source alone over a range: slopes and the seed's findings",
    tables={"sweep": None, "findings": FINDINGS}, shared=frozenset(),
    analysis_keys=frozenset(),
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=run_rows, lines=lines))
