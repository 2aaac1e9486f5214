"""Study kind ``sobol``: global sensitivity by Sobol' indices (Saltelli design).

The first-order and total indices of every random source for the joint and tip errors,
with bootstrap intervals (``propagate.sobol``). Cost: N (d + 2) model runs for N base
samples and d random sources. Indices are estimated per target; the pooled index of an
output is the variance-weighted mean over targets, i.e. the index of the output of a
target drawn at random. With correlated sources the indices are those of the
independent copula variables.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import jax
import numpy as np

from ..model.scene import PERTURBATION_FIELDS, perturbation_from_vector
from ..model.workflow import simulate
from ..outputs import MAIN, index
from ..propagate.executor import map_rows
from ..propagate.landing import LANDING_COMPONENTS, landing_components
from ..propagate.problem import Draws, trial_arrays
from ..propagate.sobol import saltelli_design, sobol_indices
from ..report import figures as F
from ..report.html import TableBlock, fmt
from ..schema import reject
from ..study import Study, analysis_key
from ..traced import cached
from . import common
from .interface import Analysis, Cost, no_lines, register

if TYPE_CHECKING:  # pandas is imported where it is used (0.4 s at start-up)
    import pandas as pd
CHUNK = 65536  # model rows per compiled call
CONFIDENCE = 0.95


class SobolIndex(NamedTuple):
    first: float
    first_ci: list  # [low, high]
    total: float
    total_ci: list


class Result(NamedTuple):
    base_samples: int
    model_runs: int
    confidence: float
    indices: dict  # {output: {source: SobolIndex}}, pooled over the targets
    table: pd.DataFrame  # per target


def parse(ctx) -> None:
    n = ctx.analysis["samples"]
    if n & (n - 1):
        raise reject(ctx.path, analysis_key("samples", ctx.overrides), n,
                     "a power of two for kind = sobol")


def estimate(study: Study) -> Cost:
    n, t = study.analysis["samples"], study.n_targets
    d = sum(s.distribution.random for s in study.sources.values())
    rows = min(CHUNK, n)
    return Cost(n * (d + 2) * t, n * d * (d + 2) * 8 + n * (d + 2) * t * len(INDEXED) * 8 * 2,
                "the Saltelli design and its outputs are held in memory", "analysis.samples",
                shapes=f"the model for {rows:,} rows of the design x {t} targets x "
                       f"{len(PERTURBATION_FIELDS)} sources "
                       f"({d + 2} blocks of {n:,} rows)")


# The signed components of the miss beside the outputs: the two tangent components of the
# landing point on the retina (propagate.landing) and the depth, the tip gap.
SIGNED = LANDING_COMPONENTS + ("tip_gap_mm",)
INDEXED = MAIN + SIGNED
JOINT_PANELS = ("theta2_error_deg", "theta4_error_deg", "depth_error_mm")
LANDING_PANELS = ("lateral_right_mm", "lateral_up_mm", "tip_gap_mm", "tip_error_mm")
TITLES = {"lateral_right_mm": "landing, toward 3 o'clock (signed)",
          "lateral_up_mm": "landing, toward 12 o'clock (signed)",
          "tip_gap_mm": "tip gap: depth (signed)", "tip_error_mm": "tip error (norm)"}


def _outputs_at(scenario, draws: Draws, nominal, u):
    """The model's outputs (T, K) and landing components (T, 2) at unit-cube points (one
    compiled function per Draws, kept traced on disk: traced anew, it took 1.0 s of every
    run, and its lowering and cache look-up another 0.5 s)."""
    def one(v):
        p = perturbation_from_vector(v)
        trial = simulate(scenario, p)
        return trial_arrays(trial, nominal)[0], landing_components(scenario, trial, p)

    return jax.vmap(one)(draws.from_unit(u))


_outputs_at = cached(_outputs_at, "sobol_outputs", static_argnums=(1,))


def outputs_task(scenario, draws: Draws, nominal, u):
    """The outputs and landing components at unit-cube points u: the unit of work the
    design is mapped over (here or on a cluster, ``executor.map_rows``)."""
    return _outputs_at(scenario, draws, nominal, jax.device_put(np.asarray(u)))


def run(study: Study, progress: bool = False) -> Result:
    import pandas as pd

    analysis = study.analysis
    problem = common.problem_of(study)
    n, seed, d = analysis["samples"], analysis["seed"], problem.dimension
    a, b, ab = saltelli_design(d, n, seed)
    keep = [index(o) for o in MAIN] + [index("tip_gap_mm")]
    draws, nominal = problem.draws, jax.device_put(np.int32(problem.nominal_trocar))

    def f(u):
        y, land = map_rows(outputs_task, (problem.scenario, draws, nominal), u,
                           min(CHUNK, len(u)))
        y = np.concatenate([y[:, :, keep[:len(MAIN)]], land, y[:, :, keep[len(MAIN):]]], -1)
        return y.reshape(len(u), -1)  # (n, T * K'), K' in INDEXED order

    fa, fb = f(a), f(b)
    fab = np.stack([f(ab[i]) for i in range(d)])
    res = sobol_indices(fa, fb, fab, n_bootstrap=analysis["bootstrap"], confidence=CONFIDENCE,
                        seed=seed)
    t = fa.shape[1] // len(INDEXED)
    shape = (d, t, len(INDEXED))
    first, total = res.first.reshape(shape), res.total.reshape(shape)
    fci, tci = res.first_ci.reshape((2,) + shape), res.total_ci.reshape((2,) + shape)
    var = np.asarray(res.variance).reshape(t, len(INDEXED))
    w = var / np.where(var.sum(0) > 0, var.sum(0), 1.0)

    def pool(x):
        return np.einsum("...tk,tk->...k", np.nan_to_num(x), w)

    rows, indices = [], {}
    for k, o in enumerate(INDEXED):
        indices[o] = {}
        for i, name in enumerate(problem.random_names):
            indices[o][name] = SobolIndex(float(pool(first)[i, k]), pool(fci)[:, i, k].tolist(),
                                          float(pool(total)[i, k]), pool(tci)[:, i, k].tolist())
            for j in range(t):
                rows.append({"output": o, "source": name, "target": j,
                             "first": first[i, j, k], "first_low": fci[0, i, j, k],
                             "first_high": fci[1, i, j, k], "total": total[i, j, k],
                             "total_low": tci[0, i, j, k], "total_high": tci[1, i, j, k]})
    return Result(n, n * (d + 2), CONFIDENCE, indices, pd.DataFrame(rows))


def summary(study: Study, r: Result) -> dict:
    return {"sobol": {"base_samples": r.base_samples, "model_runs": r.model_runs,
                      "confidence": r.confidence, "indices": r.indices}}


def tables(study: Study, r: Result) -> dict:
    return {"sobol": r.table}


def report(page, study: Study, r: Result) -> None:
    page.section("Sobol' sensitivity indices", "sobol")
    how = (f"with {r.confidence:.0%} bootstrap intervals (error bars), from {r.base_samples} "
           f"base samples ({r.model_runs} model runs, {study.n_targets} targets); pooled over "
           "targets by variance weights. Only sources with a total index above 0.005 are "
           "shown (at most 10).")
    page.figure(
        "sobol", lambda: F.sobol_figure(r.indices, JOINT_PANELS, ncol=3),
        "First-order (light) and total (dark) Sobol' indices of the error sources for the "
        "θ2, θ4 and Z errors, " + how, alt="bar chart of Sobol' indices of the joint errors")
    page.figure(
        "sobol_landing", lambda: F.sobol_figure(r.indices, LANDING_PANELS, ncol=2,
                                                titles=TITLES),
        "Sobol' indices of where the tip lands: the signed components of the miss on the "
        "retina toward 3 and 12 o'clock (docs/model.md section 14) and its depth (the tip "
        "gap, along the instrument), beside those of the tip-error norm, "
        + how + " The norm √(right² + up²) couples every source that moves the tip: its "
        "first-order indices are small and its total indices large by construction (its "
        "variance is mostly interaction), so its ranking is read from the signed components, "
        "whose indices add up to about 1.", alt="Sobol' indices of the landing components")
    rows = []
    for out, per in r.indices.items():
        for s in sorted(per, key=lambda s: -per[s].total):
            v = per[s]
            rows.append([out, s, fmt(v.first, 3),
                         f"[{fmt(v.first_ci[0], 3)}, {fmt(v.first_ci[1], 3)}]",
                         fmt(v.total, 3), f"[{fmt(v.total_ci[0], 3)}, {fmt(v.total_ci[1], 3)}]"])
    page.table(TableBlock("Sobol' indices (pooled over targets)",
                          ["output", "source", "first", "first CI", "total", "total CI"],
                          ["", "", "1", "1", "1", "1"], rows,
                          [False, False, True, True, True, True],
                          note="Indices of a source that does not act on an output are 0 up "
                               "to sampling noise; per target in `sobol.csv`."))


def run_rows(study: Study, r: Result) -> list:
    analysis = study.analysis
    return [("samples", analysis["samples"], "sobol: base samples"), ("sampler", "saltelli", ""),
            ("seed", analysis["seed"], ""), ("model runs", r.model_runs, ""),
            ("bootstrap resamples", analysis["bootstrap"], "")]


ANALYSIS = register(Analysis(
    kind="sobol",
    summary_line="global sensitivity: first-order and total Sobol' indices",
    tables={}, shared=frozenset({"sources", "correlation"}),
    analysis_keys=frozenset({"samples", "seed", "bootstrap"}),
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=run_rows, lines=no_lines))
