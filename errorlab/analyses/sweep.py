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
    return Cost(sum(len(v) for v in study.config.sweeps.values()) * study.n_targets, 0)


def run(study: Study, progress: bool = False) -> Result:
    table = run_sweep(study.scenario, study.config.sweeps)
    fits = fit_lines(table)
    findings = seed_findings(fits) if has_seed_sweep(study.config.sweeps) else []
    return Result(table, fits, findings)


def summary(study: Study, r: Result) -> dict:
    return {"sweep": {"fits": r.fits.to_dict(orient="records"), "findings": r.findings}}


def tables(study: Study, r: Result) -> dict:
    return {"sweep": r.table, "fits": r.fits}


def report(page, study: Study, r: Result) -> None:
    sources = list(study.config.sweeps)
    page.section("Error-source sweeps (the seed's Fig. errorsourse)", "sweep")
    page.figure(
        "sweep_joints", lambda: F.sweep_figure(r.table, r.fits, sources),
        f"Each error source alone, swept over its values (all others zero), against the "
        f"resulting θ2 (t2) and θ4 (t4) errors at {study.n_targets} targets "
        f"({targets_text(study.scenario.targets_deg)}), as in the seed's Fig. errorsourse: "
        "points are computed, lines are the least-squares fits, one line style per target.",
        alt="input error vs joint error per source")
    depth = np.abs(r.table["depth_error_mm"].to_numpy(dtype=float))
    if depth.max() > 1e-9:
        page.figure(
            "sweep_depth",
            lambda: F.sweep_figure(r.table, r.fits, sources, outputs=("depth_error_mm",)),
            "The same sweeps against the depth (Z) error, with the least-squares lines.",
            alt="input error vs depth error per source")
    else:
        page.para(f"The Z (depth) error stays below 1e-9 mm ({depth.max():.1e} mm at most) "
                  "for every swept source, so it has no panel: none of them changes the "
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
    return [("sweep model runs", len(r.table) // max(study.n_targets, 1), "")]


def lines(study: Study, r: Result) -> list:
    return [f"  finding {f.finding}: {'agrees' if f.agrees else 'DIFFERS'} - {f.seed}"
            for f in r.findings]


ANALYSIS = register(Analysis(
    kind="sweep",
    summary_line="each source alone over a range: slopes and the seed's findings",
    tables={"sweep": None}, shared=frozenset(), analysis_keys=frozenset(),
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=run_rows, lines=lines))
