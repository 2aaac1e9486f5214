"""Study kind ``linear``: first-order propagation by automatic differentiation.

The Jacobian of every output with respect to every source at the sources' expectations
(``propagate.linear``), the first-order mean and SD, and each source's contribution
|J| sigma. No sampling: the answer in seconds, exact for small errors; the Monte Carlo
kind shows where it holds.
"""

from __future__ import annotations

from typing import NamedTuple

from ..model.scene import PERTURBATION_FIELDS
from ..propagate.linear import LinearResult, linearise
from ..report import sections
from ..schema import check_table
from ..study import Study
from . import common
from .interface import Analysis, Cost, no_rows, register
from .montecarlo import COMPARE, output_lines


class Config(NamedTuple):
    compare: str | None


class Result(NamedTuple):
    linear: LinearResult
    outputs: dict  # {output: LinearOutput}
    comparison: common.Comparison | None


# The linear kind sets the per-point mean and SD beside the seed's (no experiment is
# simulated: the design keys of [compare] are the sampling kinds').
COMPARE_LINEAR = {"experiment": COMPARE["experiment"]}


def parse(ctx) -> Config:
    return Config(check_table(ctx.path, "compare", ctx.table("compare"),
                              COMPARE_LINEAR)["experiment"])


def estimate(study: Study) -> Cost:
    # one forward-mode Jacobian: about 1 + 2 x F evaluations per target (F tangents)
    f = len(PERTURBATION_FIELDS)
    return Cost((1 + 2 * f) * study.n_targets, 0,
                shapes=f"the model and its Jacobian ({f} forward-mode tangents) at one point x "
                       f"{study.n_targets} targets")


def run(study: Study, progress: bool = False) -> Result:
    lin = linearise(common.problem_of(study))
    outputs = common.linear_outputs(lin)
    problem = common.problem_of(study)
    return Result(lin, outputs, common.comparison(
        study.config.compare, outputs, explanation=common.explain(lin, problem.distributions)))


def summary(study: Study, r: Result) -> dict:
    out = {"outputs": r.outputs}
    if r.comparison is not None:
        out["comparison"] = r.comparison
        out["comparisons"] = [r.comparison]
    return out


def tables(study: Study, r: Result) -> dict:
    return {"sensitivities": common.sensitivity_table(r.linear)}


def report(page, study: Study, r: Result) -> None:
    if r.comparison is not None:
        sections.validation(page, [r.comparison], r.outputs)
    page.section("Output errors", "outputs")
    sections.output_table(page, r.outputs, monte_carlo=False)
    sections.sensitivities(page, r.outputs, r.linear, r.comparison)


def lines(study: Study, r: Result) -> list:
    return output_lines(r.outputs)


ANALYSIS = register(Analysis(
    kind="linear",
    summary_line="first-order mean, SD and per-source contributions (autodiff), no sampling",
    tables={}, shared=frozenset({"sources", "correlation", "compare"}),
    analysis_keys=frozenset(),
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=no_rows, lines=lines))
