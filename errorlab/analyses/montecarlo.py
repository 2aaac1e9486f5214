"""Study kind ``montecarlo``: propagate the error sources by (quasi-)Monte Carlo.

The run streams the samples in chunks (``propagate.montecarlo``) and reports, for every
output, the mean, SD, quantiles and P(|error| <= t) pooled over the targets and per
target, the fractions of flagged samples, and (``compare_linear``) the linearised mean,
SD and per-source contributions beside them. ``[variants.NAME]`` reruns it with other
sources (e.g. the silicon phantom), ``[compare]`` sets a seed experiment beside it, and
``convergence`` measures the error of the mean against N for the three samplers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .. import heap
from ..errors import InputError
from ..model.scene import PERTURBATION_FIELDS
from ..outputs import OUTPUT_NAMES
from ..propagate.chunks import BLOCK
from ..propagate.experiment import simulate_experiment, simulate_experiment_ahead
from ..propagate.linear import done as linear_done
from ..propagate.linear import linearise, linearise_ahead
from ..propagate.montecarlo import ChunkSource, MonteCarloResult, reduction_ahead, run_montecarlo
from ..propagate.problem import shared_draw_columns
from ..propagate.qmc import unit_samples
from ..report import sections
from ..schema import Choice, Integer, Number, as_table, check_table, reject, unknown_key
from ..seed import MEASURED
from ..study import BYTES_PER_ROW, NAME_TEXT, Study, analysis_key, source_specs, valid_name
from . import common
from .interface import Analysis, Cost, register
from .landingtargets import landing_at_targets
from .landingtargets import section as landing_section

EXPERIMENTS = tuple(MEASURED)
COMPARE = {
    "experiment": Choice("seed experiment to set beside", options=EXPERIMENTS),
    "trials": Integer("trials of the simulated experiment, each at every target (default: "
                      "the seed's, 4)", None, low=2, high=1000),
    "replications": Integer("simulated repeats of the whole experiment (its predictive "
                            "distribution)", 4000, low=100, high=10**6),
    "interval": Number("level of the predictive intervals", 0.9, low=0.0, high=1.0,
                       low_open=True, high_open=True),
}
ANALYSIS_KEYS = frozenset({"samples", "seed", "sampler", "chunk_size", "quantiles",
                           "keep_samples", "compare_linear", "convergence", "thresholds",
                           "landing"})
MAX_VARIANTS = 20


class Variant(NamedTuple):
    experiment: str | None
    sources: dict  # {name: SourceSpec}: the study's, with the variant's changes


class Config(NamedTuple):
    compare: str | None
    variants: dict  # {name: Variant}
    design: dict = {}  # [compare]'s trials (None: the seed's), replications, interval


class VariantResult(NamedTuple):
    experiment: str | None
    sources: dict
    mc: MonteCarloResult
    outputs: dict  # {output: OutputStats}
    flags: dict


# One row of the convergence study: sampler, N and the RMS error of the mean of every
# output (rmse_<output>), as summary.json and convergence.csv hold it.
ConvergenceRow = NamedTuple("ConvergenceRow", [("sampler", str), ("samples", int)]
                            + [(f"rmse_{o}", float) for o in OUTPUT_NAMES])


class Result(NamedTuple):
    mc: MonteCarloResult
    linear: object  # LinearResult or None
    outputs: dict  # {output: OutputStats}
    flags: dict  # {flag: fraction}
    comparison: common.Comparison | None
    variants: dict  # {name: VariantResult}
    comparisons: list  # [Comparison]: the study's and its variants'
    convergence: list | None  # [ConvergenceRow]
    landing: object = None  # landingtargets.Landing (analysis.landing)


# --- parse -----------------------------------------------------------------------------------

def parse(ctx) -> Config:
    table = check_table(ctx.path, "compare", ctx.table("compare"), COMPARE)
    compare = table["experiment"]
    analysis = ctx.analysis
    if analysis["sampler"] == "sobol" and analysis["samples"] > 2**30:
        raise reject(ctx.path, analysis_key("samples", ctx.overrides), analysis["samples"],
                     "<= 2^30 samples for the sobol sampler (scipy's sequence length)")
    design = {k: table[k] for k in ("trials", "replications", "interval")}
    return Config(compare, parse_variants(ctx), design)


def parse_variants(ctx) -> dict:
    path = ctx.path
    table = as_table(path, "variants", ctx.table("variants"), "a table of [variants.NAME] "
                     "tables")
    if len(table) > MAX_VARIANTS:
        raise reject(path, "variants", list(table), f"at most {MAX_VARIANTS} variants")
    out = {}
    for vname, vt in table.items():
        key = f"variants.{vname}"
        if not valid_name(vname):
            raise reject(path, key, "{...}", NAME_TEXT)
        vt = as_table(path, key, vt, "a table with experiment and sources")
        for k in vt:
            if k not in ("experiment", "sources"):
                raise unknown_key(path, f"{key}.{k}", vt[k], k, ["experiment", "sources"])
        exp = Choice("", options=EXPERIMENTS).check(path, f"{key}.experiment",
                                                    vt["experiment"]) \
            if "experiment" in vt else None
        vs = dict(ctx.sources)
        vs.update(source_specs(path, f"{key}.sources", vt.get("sources", {}), ctx.scenario,
                               ctx.analysis_kind))
        if not any(s.distribution.random for s in vs.values()):
            raise InputError(f"{path}: {key}.sources: no random source (allowed: at least "
                             "one source with sd > 0 or a range)")
        if ctx.correlation is not None:
            for n in ctx.correlation.names:
                if not vs[n].distribution.random:
                    raise reject(path, f"{key}.sources.{n}", vs[n].distribution.describe(),
                                 "a random distribution: the source is in [correlation]")
        out[vname] = Variant(exp, vs)
    return out


CONVERGENCE_SAMPLES = (256, 512, 1024, 2048, 4096)
CONVERGENCE_REPEATS = 16
CONVERGENCE_REFERENCE = 2**16


def estimate(study: Study) -> Cost:
    analysis = study.analysis
    t = study.n_targets
    d = sum(s.distribution.random for s in study.sources.values())
    n = analysis["samples"]
    evaluations = n * t * (1 + len(study.config.variants))
    design = study.config.design
    compared = [study.config.compare] + [v.experiment for v in study.config.variants.values()]
    for exp in (e for e in compared if e is not None):
        trials = design.get("trials") or MEASURED[exp].trials
        evaluations += design.get("replications", 4000) * trials * t * t
    if analysis["convergence"]:  # its runs fill whole chunks of the study's shape
        c = -(-analysis["chunk_size"] // BLOCK) * BLOCK  # (and whole blocks per device)

        def padded(rows: int) -> int:
            return -(-rows // c) * c

        evaluations += (padded(CONVERGENCE_REFERENCE) + CONVERGENCE_REPEATS * (
            2 * padded(max(CONVERGENCE_SAMPLES)) + padded(sum(CONVERGENCE_SAMPLES)))) * t
    if analysis.get("landing"):
        evaluations += min(n, 65536) * t
    memory = min(analysis["chunk_size"], n) * t * BYTES_PER_ROW
    c = min(analysis["chunk_size"], n)
    shapes = (f"the model for chunks of {c:,} samples x {t} targets x "
              f"{len(PERTURBATION_FIELDS)} sources -> outputs "
              f"({c:,}, {t}, 6) and flags ({c:,}, {t}, 8)"
              + ("; its Jacobian at one point (the linearisation)"
                 if analysis.get("compare_linear") else ""))
    if analysis["sampler"] == "lhs":
        # scipy builds the design with about four n x d float64 arrays alive at once
        return Cost(evaluations, memory + 4 * n * d * 8, "an lhs design is held in memory "
                    "whole", "analysis.samples", shapes=shapes)
    return Cost(evaluations, memory, shapes=shapes)


# --- run -------------------------------------------------------------------------------------

def problem_of(study: Study, sources: dict | None = None):
    """``common.problem_of``, its draws laid out for the study and all its variants
    (``propagate.problem.shared_draw_columns``): the variants' runs and simulated
    experiments use the base run's compiled draws, not one program each (the same
    numbers; two programs fewer to compile or load per variant)."""
    parts = [study.sources] + [v.sources for v in study.config.variants.values()]
    columns = shared_draw_columns([{n: s.distribution for n, s in p.items()} for p in parts],
                                  study.correlation)
    return common.problem_of(study, sources, draw_columns=columns)


def run_sources(study: Study, sources: dict, progress: bool) -> MonteCarloResult:
    analysis = study.analysis
    return run_montecarlo(problem_of(study, sources), analysis["samples"], analysis["seed"],
                          sampler=analysis["sampler"], chunk_size=analysis["chunk_size"],
                          thresholds=analysis["thresholds"], quantiles=analysis["quantiles"],
                          keep_samples=analysis["keep_samples"] and sources is study.sources,
                          progress=progress)


def run(study: Study, progress: bool = False) -> Result:
    analysis, cfg = study.analysis, study.config
    programs_ahead(study)
    mc = run_sources(study, study.sources, progress)
    lin = linearise(problem_of(study)) if analysis["compare_linear"] else None
    # Every linearisation the simulated experiments explain themselves by, made now: the
    # Jacobian's program is then dropped before the experiments and the variants' runs,
    # the study's peak of memory (errorlab.heap).
    why = {}
    for name, experiment, sources in _parts(study):
        if experiment is not None:
            problem = problem_of(study, sources)
            why[name] = common.explain(linearise(problem), problem.distributions)
    linear_done()  # the landing study below has a Jacobian program of its own
    outputs = common.output_stats(study, mc, lin)
    cmp = experiment_comparison(study, cfg.compare, study.sources, outputs, "base",
                                why.get("base"))
    comparisons = [cmp] if cmp is not None else []
    variants = {}
    for vname, v in cfg.variants.items():
        vmc = run_sources(study, v.sources, progress)
        vout = common.output_stats(study, vmc, None)
        variants[vname] = VariantResult(v.experiment, v.sources, vmc, vout,
                                        common.flag_fractions(vmc))
        vcmp = experiment_comparison(study, v.experiment, v.sources, vout, vname,
                                     why.get(vname))
        if vcmp is not None:
            comparisons.append(vcmp)
    conv = convergence_study(study) if analysis["convergence"] else None
    landing = None
    if analysis.get("landing"):
        # the landing study's model and Jacobian are programs of their own, and nothing
        # after it needs the run's: one set loaded at a time (errorlab.heap)
        heap.between_parts()
        landing = landing_at_targets(study, lin)
    return Result(mc, lin, outputs, common.flag_fractions(mc), cmp, variants, comparisons,
                  conv, landing)


def _parts(study: Study) -> list:
    """(name, experiment or None, sources) of the base study and each variant."""
    cfg = study.config
    return [("base", cfg.compare, study.sources)] + [
        (name, v.experiment, v.sources) for name, v in cfg.variants.items()]


def programs_ahead(study: Study) -> None:
    """The programs the study needs after its first Monte Carlo run (the linearisation,
    the simulated experiments, the variants' draws), made in a background thread while
    that run compiles and computes, in the order they are needed (``traced``; the same
    programs, so the same numbers). A cold run's compilations then overlap."""
    analysis, cfg = study.analysis, study.config
    if analysis["compare_linear"]:
        linearise_ahead(problem_of(study))
    base = problem_of(study).draws.layout
    for i, (_, experiment, sources) in enumerate(_parts(study)):
        problem = problem_of(study, sources)
        # the variant's own run, unless it shares the base run's draws (``problem_of``),
        # which the base run makes first: queued here, behind the linearisation, that
        # program would keep the base run waiting
        if i and problem.draws.layout != base:
            ChunkSource(problem, analysis["samples"], analysis["seed"], analysis["sampler"],
                        analysis["chunk_size"]).ahead()
        if experiment is not None:
            design = cfg.design
            simulate_experiment_ahead(problem, design.get("trials")
                                      or MEASURED[experiment].trials,
                                      design.get("replications", 4000))
    # made only after the model's program otherwise (the run reduces its outputs)
    reduction_ahead(problem_of(study), analysis["chunk_size"], analysis["thresholds"])


def experiment_comparison(study: Study, experiment: str | None, sources: dict, outputs: dict,
                          variant: str, why: list | None = None) -> common.Comparison | None:
    """The seed experiment simulated as it was run with these sources (their scopes),
    and the explanation of each joint output from the linearisation (``why``:
    ``common.explain`` of it, made here if not given)."""
    if experiment is None:
        return None
    design = study.config.design
    problem = problem_of(study, sources)
    trials = design.get("trials") or MEASURED[experiment].trials
    draws = simulate_experiment(problem, {n: s.scope for n, s in sources.items()}, trials,
                                design.get("replications", 4000),
                                study.analysis["seed"] + 7919 * (1 + len(variant)),
                                study.analysis["chunk_size"])
    if why is None:
        why = common.explain(linearise(problem), problem.distributions)
    return common.comparison(experiment, outputs, variant, draws,
                             design.get("interval", 0.9), why)


def convergence_study(study: Study) -> list:
    """RMS error of the mean of every output vs N for random, sobol and lhs sampling,
    measured against a 2**16-sample Sobol' reference (per-target outputs pooled).

    Every run goes through the study's own compiled draws and model (its chunk shape),
    so the study compiles no second model: a run of N random or Sobol' samples is the
    first N samples of its seed's sequence, so one repeat's runs of every N are the
    prefixes of one run of the largest N; the Latin hypercubes (one design per N) of a
    repeat share its chunks."""
    problem, seed = problem_of(study), study.analysis["seed"]
    chunk = study.analysis["chunk_size"]
    ref = run_montecarlo(problem, CONVERGENCE_REFERENCE, seed=10_000 + seed, sampler="sobol",
                         chunk_size=chunk).pooled["mean"]
    rows = []
    for sampler in ("random", "sobol", "lhs"):
        means = [_run_means(problem, sampler, seed + 1 + r, chunk)
                 for r in range(CONVERGENCE_REPEATS)]
        for n in CONVERGENCE_SAMPLES:
            e = np.sqrt(np.mean(np.square([m[n] - ref for m in means]), axis=0))
            rows.append(ConvergenceRow(sampler, n, *map(float, e)))
    return rows


def _run_means(problem, sampler: str, seed: int, chunk: int) -> dict:
    """{N: the pooled mean of every output of the run of N samples} for
    CONVERGENCE_SAMPLES (``convergence_study``)."""
    n_max = max(CONVERGENCE_SAMPLES)
    source = ChunkSource(problem, n_max, seed, sampler, chunk)
    if sampler == "lhs":
        designs = [unit_samples("lhs", n, problem.dimension, seed, n_total=n)
                   for n in CONVERGENCE_SAMPLES]
        outs = source.outputs_of_rows(sum(map(len, designs)), np.concatenate(designs))
        ends = np.cumsum([len(d) for d in designs])
        runs = dict(zip(CONVERGENCE_SAMPLES, np.split(outs, ends[:-1]), strict=True))
    else:
        outs = source.outputs_of_rows(n_max)
        runs = {n: outs[:n] for n in CONVERGENCE_SAMPLES}
    for n, o in runs.items():
        if not np.all(np.isfinite(o)):
            raise FloatingPointError(f"non-finite outputs in the convergence study's {sampler} "
                                     f"run of {n} samples: the model left its domain")
    return {n: o.reshape(-1, o.shape[-1]).mean(axis=0) for n, o in runs.items()}


# --- summary, tables, report --------------------------------------------------------------------

def summary(study: Study, r: Result) -> dict:
    out = {"outputs": r.outputs, "flags": r.flags}
    if r.comparison is not None:
        out["comparison"] = r.comparison._replace(predictive=None)
    if r.variants:
        out["variants"] = {
            name: {"experiment": v.experiment,
                   "sources": {n: s.distribution.describe() for n, s in v.sources.items()},
                   "outputs": {k: {"mean": o.mean, "sd": o.sd, "quantiles": o.quantiles,
                                   "p_within": o.p_within} for k, o in v.outputs.items()},
                   "flags": v.flags}
            for name, v in r.variants.items()}
    if r.comparisons:
        out["comparisons"] = [c._replace(predictive=None) for c in r.comparisons]
    if r.convergence is not None:
        out["convergence"] = r.convergence
    if r.landing is not None:
        out["landing"] = r.landing
    return out


def tables(study: Study, r: Result) -> dict:
    import pandas as pd

    out = {"per_target": common.per_target_table(study, r.mc)}
    if r.linear is not None:
        out["sensitivities"] = common.sensitivity_table(r.linear)
    if r.mc.samples is not None:
        out["samples"] = r.mc.samples
    if r.convergence is not None:
        out["convergence"] = pd.DataFrame(r.convergence, columns=ConvergenceRow._fields)
    return out


def report(page, study: Study, r: Result) -> None:
    if r.comparisons:
        sections.validation(page, r.comparisons, r.outputs)
    sections.monte_carlo_outputs(page, study, r.mc, r.outputs, r.flags, r.comparison)
    sections.sensitivities(page, r.outputs, r.linear, r.comparison, study.analysis["samples"])
    if r.variants:
        sections.variants(page, study, r.variants,
                          {c.variant: c for c in r.comparisons if c.variant != "base"})
    if r.landing is not None:
        landing_section(page, study, r.landing)
    if r.convergence is not None:
        sections.convergence(page, r.convergence, CONVERGENCE_REPEATS, CONVERGENCE_REFERENCE,
                             study.n_targets)


def run_rows(study: Study, r: Result) -> list:
    analysis = study.analysis
    return [("samples", analysis["samples"], "per target"), ("sampler", analysis["sampler"], ""),
            ("seed", analysis["seed"], "")]


def output_lines(outputs: dict) -> list:
    return [f"  {name:<16} mean {outputs[name].mean:+.3f}  sd {outputs[name].sd:.3f} "
            f"{outputs[name].unit}" for name in ("theta2_error_deg", "theta4_error_deg",
                                                  "depth_error_mm", "tip_error_mm")]


def lines(study: Study, r: Result) -> list:
    return output_lines(r.outputs)


ANALYSIS = register(Analysis(
    kind="montecarlo",
    summary_line="distributions of the errors under the study's error sources",
    tables={"compare": COMPARE, "variants": None},
    shared=frozenset({"sources", "calibrated", "correlation"}),
    analysis_keys=ANALYSIS_KEYS,
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=run_rows, lines=lines))
