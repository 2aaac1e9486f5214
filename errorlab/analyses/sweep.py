"""Study kind ``sweep``: the seed's one-at-a-time protocol (Discussion, Fig. errorsourse).

Each source in ``[sweep]`` alone is set to each of its values (all others zero); a
least-squares line per source, target and joint gives the slopes, and, when the study
sweeps every source the seed's findings are about, a verdict on each finding
(``seed.findings``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pandas as pd

from ..propagate.sweep import fit_lines, run_sweep
from ..report import figures as F
from ..report.html import TableBlock
from ..report.sections import targets_text
from ..schema import Numbers, as_table, reject
from ..seed.findings import has_seed_sweep, seed_findings
from ..sources import REGISTRY, value_range
from ..study import FUNCTION1_SOURCES, Study, unknown_source, unused_without_image
from .interface import Analysis, Cost, register


class Config(NamedTuple):
    sweeps: dict  # {source: [values in the source's unit]}


class Result(NamedTuple):
    table: pd.DataFrame  # source, value, target, theta_deg, phi_deg, every output
    fits: pd.DataFrame  # source, target, output, slope, intercept, r2, max_deviation
    findings: list  # [Finding] (empty unless the seed's sources are all swept)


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
    return Config(out)


def estimate(study: Study) -> Cost:
    n = sum(len(v) for v in study.config.sweeps.values())
    return Cost(n * study.n_targets, 0,
                shapes=f"the model for one batch of {n} runs x {study.n_targets} targets")


def run(study: Study, progress: bool = False) -> Result:
    table = run_sweep(study.scenario, study.config.sweeps)
    fits = fit_lines(table)
    findings = seed_findings(fits) if has_seed_sweep(study.config.sweeps) else []
    return Result(table, fits, findings)


def summary(study: Study, r: Result) -> dict:
    return {"sweep": {"fits": r.fits.to_dict(orient="records"), "findings": r.findings}}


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
                  "layout position is detected where it is) has no effect on its own.")
    if depth.max() <= 1e-9:
        page.para(f"The Z (depth) error stays below 1e-9 mm ({depth.max():.1e} mm at most) "
                  "for every swept source, so it has no figure: none of them changes the "
                  "distance from the RCM to the target, which sets Z.")
    if r.findings:
        n_ok = sum(f.agrees for f in r.findings)
        page.para(f"errorlab agrees with {n_ok} of the seed's {len(r.findings)} findings on "
                  "the error sources (verdicts from the fitted slopes, mean |slope| over the "
                  "targets).")
        rows = [[f.finding, f.seed, f.errorlab,
                 ("agrees", "agrees") if f.agrees else ("differs", "differs"), f.note]
                for f in r.findings]
        page.table(TableBlock("The seed's findings vs errorlab",
                              ["finding", "seed's statement", "errorlab", "verdict", "note"],
                              ["", "", "slopes", "", ""], rows, [False] * 5))
    page.data_table("fits", "Fitted lines per source, target and joint",
                    note="r2 is meaningless where the joint barely moves (|slope| ~ 1e-16): "
                         "there it fits rounding noise.")


def run_rows(study: Study, r: Result) -> list:
    return [("error sources swept", len(study.config.sweeps), "one at a time, the others 0"),
            ("sweep model runs", len(r.table) // max(study.n_targets, 1), "")]


def lines(study: Study, r: Result) -> list:
    return [f"  finding {f.finding}: {'agrees' if f.agrees else 'DIFFERS'} - {f.seed}"
            for f in r.findings]


ANALYSIS = register(Analysis(
    kind="sweep",
    summary_line="each source alone over a range: slopes and the seed's findings",
    tables={"sweep": None}, shared=frozenset(), analysis_keys=frozenset(),
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=run_rows, lines=lines))
