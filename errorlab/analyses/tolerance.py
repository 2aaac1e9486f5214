"""Study kind ``tolerance``: how tight must each error source be to meet a spec?

It runs the study as the Monte Carlo kind does (composition: ``montecarlo.parse`` and
``montecarlo.run``), then, for each spec, the largest SD of every source alone, an
allocation across all sources (equal or cost-weighted, each source at least at its
floor) from the linear model corrected and verified by Monte Carlo (``allocation`` has
the method), the largest SD of the ``conditional`` groups with the other sources held
at their current SDs, and P(spec) against each source's SD, the others held
(``conditional``). A spec bounds one output, or several together
(``[[tolerance.combined]]``: e.g. the lateral tip error and the tip gap, the depth).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from ..outputs import OUTPUT_NAMES, canonical
from ..propagate.linear import linearise
from ..propagate.montecarlo import BLOCK, perturbation_samples
from ..schema import (
    Choice,
    Groups,
    Integer,
    Names,
    Number,
    Numbers,
    Pairs,
    Records,
    as_table,
    check_table,
    reject,
    suggest,
)
from ..sources import REGISTRY
from ..study import Study
from . import allocation as A
from . import common, montecarlo, tolreport
from .conditional import probability_curves
from .interface import Analysis, Cost, register

COMBINED = (
    ("outputs", Names("outputs bounded together (all must hold)", options=OUTPUT_NAMES,
                      max_length=len(OUTPUT_NAMES))),
    ("limits", Numbers("one limit per output, in its unit", low=0.0, low_open=True,
                       max_length=len(OUTPUT_NAMES))),
    ("probability", Number("with at least this probability (default: tolerance.probability)",
                           low=0.0, high=1.0, low_open=True, high_open=True)),
)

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
    "combined": Records("specs on several outputs at once, allocated beside the others: "
                        "[[tolerance.combined]] outputs = [...], limits = [...], probability "
                        "(e.g. tip_error_mm, lateral, and tip_gap_mm, depth)",
                        fields=COMBINED, max_length=10),
    "conditional": Groups("sources whose largest SD is searched with every other source held "
                          "at its current SD: a name, or a list of names scaled together",
                          what="random sources"),
}


class Config(NamedTuple):
    mc: montecarlo.Config
    specs: tuple  # (allocation.Spec, ...)
    allocation: str
    verify_samples: int
    conditional: tuple = ()  # ((source, ...), ...)


class Result(NamedTuple):
    mc: montecarlo.Result
    specs: list  # [allocation.SpecResult]
    headline: list  # [str]
    curves: object  # conditional.ProbabilityCurves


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


def _combined(path: str, tol: dict) -> list:
    out = []
    for i, rec in enumerate(tol["combined"] or []):
        key = f"tolerance.combined[{i}]"
        for k in ("outputs", "limits"):
            if k not in rec:
                raise InputError(f"{path}: {key}.{k} is missing (allowed: "
                                 f"{dict(COMBINED)[k].allowed()})")
        if len(rec["limits"]) != len(rec["outputs"]):
            raise reject(path, f"{key}.limits", rec["limits"],
                         f"one limit per output of {rec['outputs']} ({len(rec['outputs'])} "
                         "numbers > 0)")
        out.append(A.Spec(tuple(rec["outputs"]), tuple(rec["limits"]),
                          rec.get("probability", tol["probability"])))
    return out


def _specs(path: str, given: dict, tol: dict) -> tuple:
    outputs = tuple(tol["outputs"] or [tol["output"]])
    if "limits" in given and len(tol["limits"]) != len(outputs):
        raise reject(path, "tolerance.limits", given["limits"],
                     f"one limit per output of {list(outputs)} ({len(outputs)} numbers > 0)")
    combined = _combined(path, tol)
    if "specs" in given:
        if len(outputs) > 1:
            raise reject(path, "tolerance.specs", given["specs"],
                         "specs with a single output (use limits and probability for several, "
                         "or [[tolerance.combined]])")
        specs = [A.Spec(outputs, (lim,), p) for lim, p in tol["specs"]]
    elif combined and not any(k in given for k in ("output", "outputs", "limit", "limits")):
        specs = []  # only the combined specs: no default spec beside them
    else:
        specs = [A.Spec(outputs, tuple(tol["limits"] or [tol["limit"]] * len(outputs)),
                        tol["probability"])]
    return tuple(specs + combined)


def _conditional(path: str, tol: dict, sources: dict) -> tuple:
    random = [n for n, s in sources.items() if s.distribution.random]
    for i, group in enumerate(tol["conditional"] or []):
        for j, name in enumerate(group):
            if name not in random:
                key = f"tolerance.conditional[{i}]" + (f"[{j}]" if len(group) > 1 else "")
                raise reject(path, key, name, suggest(name, random) + "a random source of "
                             "the study: " + ", ".join(random))
        if len(group) == len(random) > 1:
            raise reject(path, f"tolerance.conditional[{i}]", list(group),
                         "a group that leaves some source held (all of them together: see "
                         "the allocation)")
    return tuple(tol["conditional"] or ())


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
    return Config(montecarlo.parse(ctx), specs, tol["allocation"], tol["verify_samples"],
                  _conditional(path, tol, ctx.sources))


def estimate(study: Study) -> Cost:
    cfg = study.config
    mc = montecarlo.estimate(dataclasses.replace(study, config=cfg.mc))
    d = sum(s.distribution.random for s in study.sources.values())
    # the single-source searches, the allocation's bisection and the conditional searches
    # per spec, and the curves (8 scales per source, shared by the specs)
    search = cfg.verify_samples * study.n_targets * (
        (12 * d + 40 + 30 * len(cfg.conditional)) * len(cfg.specs) + 8 * d)
    time_key = "tolerance.verify_samples" if search > mc.evaluations else mc.time_key
    return mc._replace(evaluations=mc.evaluations + search, time_key=time_key)


def run(study: Study, progress: bool = False) -> Result:
    cfg, analysis = study.config, study.analysis
    seed, n = int(analysis["seed"]), int(cfg.verify_samples)
    # One compiled shape for the Monte Carlo and the hundreds of verification runs, and
    # none larger than a verification run: padded to a larger chunk, each of them would
    # evaluate its padding (roll_near_fovea: 8192 samples in 16384-row calls, half the
    # study's time). The numbers do not depend on the chunk size (propagate.montecarlo).
    chunk = -(-min(int(analysis["chunk_size"]), n) // BLOCK) * BLOCK
    problem = common.problem_of(study)
    # the search's program (the bounded outputs alone) compiled while the study runs
    problem.evaluate_columns_ahead(chunk, A.spec_columns(cfg.specs))
    mc = montecarlo.run(dataclasses.replace(study, config=cfg.mc,
                                            analysis={**analysis, "chunk_size": chunk}),
                        progress)
    lin = mc.linear if mc.linear is not None else linearise(problem)
    ev = A.Evaluator(problem, n, seed, lin, chunk, cfg.specs)
    search = A.Search(ev, ev.names, [study.sources[nm].cost for nm in ev.names],
                      {nm: REGISTRY[nm].unit for nm in ev.names},
                      np.array([study.sources[nm].floor for nm in ev.names]))
    x_fresh = perturbation_samples(problem, n, seed + 1_000_003, chunk_size=chunk)
    specs = [A.solve_spec(search, spec, cfg.allocation, x_fresh, cfg.conditional)
             for spec in cfg.specs]
    curves = probability_curves(search, cfg.specs)
    lines = [A.headline(s) for s in specs] + [c.answer for s in specs for c in s.conditional]
    return Result(mc, specs, lines, curves)


def summary(study: Study, r: Result) -> dict:
    out = montecarlo.summary(study, r.mc)
    out["tolerance"] = {"specs": r.specs, "headline": r.headline, "curves": r.curves}
    return out


def tables(study: Study, r: Result) -> dict:
    import pandas as pd

    out = montecarlo.tables(study, r.mc)
    out["tolerance_allocation"] = pd.DataFrame(
        [{"spec": s.label, "source": nm, "unit": a.unit, **a._asdict()}
         for s in r.specs for nm, a in s.allocation.items()])
    out["tolerance_single"] = pd.DataFrame(
        [{"spec": s.label, "source": nm, "unit": a.unit, **a._asdict()}
         for s in r.specs for nm, a in s.single_source.items()])
    return out


def report(page, study: Study, r: Result) -> None:
    tolreport.report(page, study, r)
    montecarlo.report(page, study, r.mc)


def run_rows(study: Study, r: Result) -> list:
    return montecarlo.run_rows(study, r.mc)


def lines(study: Study, r: Result) -> list:
    return montecarlo.lines(study, r.mc) + [f"  {h}" for h in r.headline]


ANALYSIS = register(Analysis(
    kind="tolerance",
    summary_line="the largest SD of each source, alone and allocated, that meets a spec",
    tables={"tolerance": TOLERANCE},
    shared=frozenset({"sources", "calibrated", "correlation", "compare", "sources.cost",
                      "sources.floor"}),
    analysis_keys=montecarlo.ANALYSIS_KEYS,
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=run_rows, lines=lines))
