"""Study kind ``tolerance``: how tight must each error source be to meet a spec?

It runs the study as the Monte Carlo kind does (composition: ``montecarlo.parse`` and
``montecarlo.run``), then, for each spec, the largest SD of every source alone, an
allocation across all sources (equal or cost-weighted) from the linear model corrected
and verified by Monte Carlo, and the allowed SD of each source against the limit
(``allocation`` has the method).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import pandas as pd

from ..errors import InputError
from ..outputs import BY_NAME, OUTPUT_NAMES, canonical
from ..propagate.linear import linearise
from ..propagate.montecarlo import BLOCK, perturbation_samples
from ..report import figures as F
from ..report.html import TableBlock, fmt, unit_of_source
from ..schema import Choice, Integer, Names, Number, Numbers, Pairs, as_table, check_table, reject
from ..sources import REGISTRY
from ..study import Study
from . import allocation as A
from . import common, montecarlo
from .interface import Analysis, Cost, register

TOLERANCE = {
    "output": Choice("the output the spec bounds", "tip_error_mm", options=OUTPUT_NAMES),
    "outputs": Names("several outputs bounded together (all must hold; instead of output)",
                     options=OUTPUT_NAMES, max_length=len(OUTPUT_NAMES)),
    "limit": Number("|output| <= limit, in the output's unit ...", 1.0, low=0.0,
                    low_open=True),
    "limits": Numbers("one limit per entry of outputs (instead of limit)", low=0.0,
                      low_open=True, max_length=len(OUTPUT_NAMES)),
    "probability": Number("... with at least this probability", 0.95, low=0.0, high=1.0,
                          low_open=True, high_open=True),
    "allocation": Choice("how to share the budget", "equal", options=("equal", "cost")),
    "verify_samples": Integer("Monte Carlo samples per verification", 20000, low=1024,
                              high=10**8),
    "specs": Pairs("[[limit, probability], ...] several specs to allocate (instead of "
                   "limit(s) and probability)",
                   first=Number("limit", low=0.0, low_open=True),
                   second=Number("probability", low=0.0, high=1.0, low_open=True,
                                 high_open=True),
                   pair_text="[limit, probability]", max_length=10),
}


class Config(NamedTuple):
    mc: montecarlo.Config
    specs: tuple  # (allocation.Spec, ...)
    allocation: str
    verify_samples: int


class Result(NamedTuple):
    mc: montecarlo.Result
    specs: list  # [allocation.SpecResult]
    headline: list  # [str]
    curves: A.ToleranceCurves


def _old_names(path: str, given: dict, notes: list) -> dict:
    """tolerance.output(s) under the names of errorlab 0.1, renamed (with a note)."""
    out = dict(given)
    old = []
    if isinstance(given.get("output"), str) and canonical(given["output"]) != given["output"]:
        old.append(given["output"])
        out["output"] = canonical(given["output"])
    if isinstance(given.get("outputs"), list):
        old += [o for o in given["outputs"] if isinstance(o, str) and canonical(o) != o]
        out["outputs"] = [canonical(o) if isinstance(o, str) else o for o in given["outputs"]]
    for o in old:
        notes.append(f"{path}: tolerance: {o} is the old name of {canonical(o)} (accepted "
                     "in this version)")
    return out


def _exclusive(path: str, given: dict) -> None:
    for a, b in (("output", "outputs"), ("limit", "limits")):
        if a in given and b in given:
            raise InputError(f"{path}: tolerance.{a} and tolerance.{b} are both given "
                             "(allowed: one of them)")
    if "specs" in given:
        for k in ("limit", "limits", "probability"):
            if k in given:
                raise InputError(f"{path}: tolerance.{k} is given with tolerance.specs, "
                                 "which sets the limits and probabilities (allowed: one of "
                                 "them)")


def _specs(path: str, given: dict, tol: dict) -> tuple:
    outputs = tuple(tol["outputs"] or [tol["output"]])
    if "limits" in given and len(tol["limits"]) != len(outputs):
        raise reject(path, "tolerance.limits", given["limits"],
                     f"one limit per output of {list(outputs)} ({len(outputs)} numbers > 0)")
    if "specs" in given:
        if len(outputs) > 1:
            raise reject(path, "tolerance.specs", given["specs"],
                         "specs with a single output (use limits and probability for several)")
        return tuple(A.Spec(outputs, (lim,), p) for lim, p in tol["specs"])
    limits = tuple(tol["limits"] or [tol["limit"]] * len(outputs))
    return (A.Spec(outputs, limits, tol["probability"]),)


def parse(ctx) -> Config:
    path = ctx.path
    given = _old_names(path, as_table(path, "tolerance", ctx.table("tolerance")), ctx.notes)
    tol = check_table(path, "tolerance", given, TOLERANCE)
    _exclusive(path, given)
    specs = _specs(path, given, tol)
    costed = [n for n, s in ctx.sources.items() if s.cost_given]
    if tol["allocation"] == "cost" and not costed:
        raise InputError(f"{path}: tolerance.allocation = 'cost' but no source has a cost "
                         "(allowed: give sources.NAME.cost > 0, or allocation = 'equal')")
    if costed and tol["allocation"] != "cost":
        raise InputError(f"{path}: sources.{costed[0]}.cost = {ctx.sources[costed[0]].cost:g} "
                         f"is not used with tolerance.allocation = {tol['allocation']!r} "
                         "(allowed: only with allocation = 'cost'; remove it)")
    return Config(montecarlo.parse(ctx), specs, tol["allocation"], tol["verify_samples"])


def estimate(study: Study) -> Cost:
    cfg = study.config
    mc = montecarlo.estimate(dataclasses.replace(study, config=cfg.mc))
    d = sum(s.distribution.random for s in study.sources.values())
    # the single-source searches and the allocation's bisection, per spec
    search = cfg.verify_samples * study.n_targets * (12 * d + 40) * len(cfg.specs)
    time_key = "tolerance.verify_samples" if search > mc.evaluations else mc.time_key
    return mc._replace(evaluations=mc.evaluations + search, time_key=time_key)


def run(study: Study, progress: bool = False) -> Result:
    cfg, analysis = study.config, study.analysis
    mc = montecarlo.run(dataclasses.replace(study, config=cfg.mc), progress)
    problem = common.problem_of(study)
    lin = mc.linear if mc.linear is not None else linearise(problem)
    chunk = -(-int(analysis["chunk_size"]) // BLOCK) * BLOCK
    seed, n = int(analysis["seed"]), int(cfg.verify_samples)
    ev = A.Evaluator(problem, n, seed, lin, chunk)
    search = A.Search(ev, ev.names, [study.sources[nm].cost for nm in ev.names],
                      {nm: REGISTRY[nm].unit for nm in ev.names})
    x_fresh = perturbation_samples(problem, n, seed + 1_000_003)
    specs = [A.solve_spec(search, spec, cfg.allocation, x_fresh) for spec in cfg.specs]
    curves = A.tolerance_curves(search, cfg.specs[0])
    return Result(mc, specs, [A.headline(s) for s in specs], curves)


def summary(study: Study, r: Result) -> dict:
    out = montecarlo.summary(study, r.mc)
    out["tolerance"] = {"specs": r.specs, "headline": r.headline, "curves": r.curves}
    return out


def tables(study: Study, r: Result) -> dict:
    out = montecarlo.tables(study, r.mc)
    out["tolerance_allocation"] = pd.DataFrame(
        [{"spec": s.label, "source": nm, "unit": a.unit, **a._asdict()}
         for s in r.specs for nm, a in s.allocation.items()])
    out["tolerance_single"] = pd.DataFrame(
        [{"spec": s.label, "source": nm, "unit": a.unit, **a._asdict()}
         for s in r.specs for nm, a in s.single_source.items()])
    return out


def _spec_outputs(outputs) -> str:
    return " and ".join(f"|{BY_NAME[o].label}|" for o in outputs)


def _current_sd(study: Study) -> dict:
    return {s: spec.distribution.sd_equivalent for s, spec in study.sources.items()}


def _spec_text(s: A.SpecResult) -> str:
    outs = ", ".join(f"|{o}| ≤ {fmt(lim)} {BY_NAME[o].unit}"
                     for o, lim in zip(s.outputs, s.limits, strict=True))
    v = s.verification
    text = (f"Requirement: {outs} with probability ≥ {s.probability}. Verified by Monte Carlo "
            f"({v.samples} samples): P = {fmt(v.probability)} (95 % CI {fmt(v.ci_low)} to "
            f"{fmt(v.ci_high)}), " + ("meets the spec." if v.meets else
                                      "does NOT meet the spec."))
    text += (f" With the current SDs: P = {fmt(s.current.probability)}, "
             + ("meets." if s.current.meets else "fails."))
    return text + (f" The linear allocation was scaled by {fmt(s.mc_scale)} to meet the spec "
                   "under Monte Carlo.")


def _spec_tables(page, s: A.SpecResult) -> None:
    rows = [[nm, a.unit or unit_of_source(nm), fmt(a.current_sd), fmt(a.linear_sd),
             fmt(a.mc_sd), fmt(a.factor), fmt(a.meets), fmt(a.cost)]
            for nm, a in s.allocation.items()]
    page.table(TableBlock(f"Allocation for {s.label}",
                          ["source", "unit", "current SD", "allocated SD (linear)",
                           "allocated SD (Monte Carlo)", "factor current/allocated",
                           "meets now", "cost"],
                          ["", "", "→ unit", "→ unit", "→ unit", "1", "", "1"], rows,
                          [False, False, True, True, True, True, False, True]))
    rows = [[nm, a.unit, fmt(a.current_sd), fmt(a.linear_sd), fmt(a.mc_sd)]
            for nm, a in s.single_source.items()]
    page.table(TableBlock(f"Each source alone for {s.label}",
                          ["source", "unit", "current SD", "allowed SD (linear)",
                           "allowed SD (Monte Carlo)"],
                          ["", "", "→ unit", "→ unit", "→ unit"], rows,
                          [False, False, True, True, True],
                          note="∞ or –: the source alone cannot break the spec."))


def report(page, study: Study, r: Result) -> None:
    page.section("Tolerance allocation", "tolerance")
    page.bullets(r.headline)
    c = r.curves
    page.figure(
        "tolerance_curves", lambda: F.plot_tolerance_curves(c, _current_sd(study)).figure,
        f"Largest SD each source may have, alone, for P({_spec_outputs(c.outputs)} ≤ "
        f"limit) ≥ {c.probability}, against the limit, divided by the source's current SD. "
        "The sources have different units (deg, mm, %); the ratio puts them on one axis and "
        "reads directly: below the dashed line at 1 the source alone already breaks the spec "
        "and must be made more precise by that factor.", alt="tolerance curves")
    page.figure(
        "tolerance_allocation", lambda: F.plot_allocation(r.specs).figure,
        "Allocation of the error budget: for each source, its current SD divided by the SD "
        "allocated to it so that all sources together meet the spec; beyond the line at 1 "
        "the source must improve by that factor, below it the source has margin.",
        alt="allocation factors per source")
    for s in r.specs:
        page.heading(f"Spec: {s.label}", 3)
        page.para(_spec_text(s))
        _spec_tables(page, s)
    montecarlo.report(page, study, r.mc)


def run_rows(study: Study, r: Result) -> list:
    return montecarlo.run_rows(study, r.mc)


def lines(study: Study, r: Result) -> list:
    return montecarlo.lines(study, r.mc) + [f"  {h}" for h in r.headline]


ANALYSIS = register(Analysis(
    kind="tolerance",
    summary_line="the largest SD of each source, alone and allocated, that meets a spec",
    tables={"tolerance": TOLERANCE},
    shared=frozenset({"sources", "correlation", "compare", "sources.cost"}),
    analysis_keys=montecarlo.ANALYSIS_KEYS,
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=run_rows, lines=lines))
