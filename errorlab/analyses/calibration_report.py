"""The report section of a calibration: what was fitted, the convergence verdict, the
prior and posterior of every parameter with its contraction, and the marginal
posteriors over the priors (the predictive checks follow as the validation section)."""

from __future__ import annotations

import numpy as np

from ..report import figures as F
from ..report.html import TableBlock, fmt

PRIOR_MASS = 0.95  # the prior's central mass the figure's x axis spans


def report(page, study, r) -> None:
    s = r.summary
    page.section("Calibration", "calibration")
    page.para(
        f"Fitted to the measured mean and SD of {', '.join(s.outputs)} in "
        f"{', '.join(s.fit)}; predicted out of sample: {', '.join(s.predict) or 'none'}. "
        "Likelihood per output and experiment: the experiment's mean is Gaussian and "
        "(n - 1) s^2 a scaled chi-square, with moments from the linearised model laid out "
        "as the experiment was run (trials x targets, each source drawn at its scope; "
        "docs/model.md, calibration). NUTS: "
        f"{s.nuts['chains']} chains x ({s.nuts['warmup']} warm-up + {s.nuts['samples']} "
        f"draws), seed {s.nuts['seed']}. Convergence: {s.convergence}.")
    level = f"{s.interval:.0%}"
    rows = []
    for name, p in s.parameters.items():
        rows.append([name, p.kind, ", ".join(p.sources), p.unit, p.prior,
                     fmt(p.prior_mean, 3),
                     f"{fmt(p.prior_interval[0], 3)} to {fmt(p.prior_interval[1], 3)}",
                     fmt(p.posterior_mean, 3),
                     f"{fmt(p.posterior_interval[0], 3)} to "
                     f"{fmt(p.posterior_interval[1], 3)}",
                     fmt(p.rhat, 4), f"{p.ess:.0f}", fmt(p.contraction, 2)])
    page.table(TableBlock(
        "Calibration: prior and posterior of each parameter",
        ["parameter", "kind", "sources", "unit", "prior", "prior mean",
         f"prior {level}", "posterior mean", f"posterior {level}", "R-hat", "ESS",
         "contraction"],
        [""] * 12, rows, [False] * 5 + [True] * 7,
        note="contraction = 1 - posterior SD / prior SD (of the log for a log-normal "
             "prior, whose SD is its tail's): near 0 the data say nothing about "
             "the parameter (the posterior is the prior), near 1 they pin it down. "
             f"R-hat above 1.01 means the chains disagree: {s.convergence}."))
    panels = [marginal_panel(study, r, i, p) for i, p in enumerate(study.config.parameters)]
    page.figure("calibration_posteriors", lambda: F.posterior_figure(panels),
                f"Marginal posterior of each parameter (histogram, {level} interval shaded) "
                f"over its prior (line); x axis: the prior's central {PRIOR_MASS:.0%} and "
                "the posterior; a logarithmic axis (densities per unit log) for log-normal priors.",
                alt="marginal posteriors over priors")


def marginal_panel(study, r, i: int, p) -> dict:
    prior = p.prior.scipy()
    draws = r.posterior.samples[..., i].reshape(-1)
    lo, hi = prior.ppf([(1 - PRIOR_MASS) / 2, (1 + PRIOR_MASS) / 2])
    # the prior's line spans the whole axis (its central mass and the posterior's range,
    # as plot_marginal sets it), not only the central mass
    lo = min(float(lo), float(np.quantile(draws, 0.001)))
    hi = max(float(hi), float(np.quantile(draws, 0.999)))
    log = p.prior.kind == "lognormal"
    x = np.geomspace(lo, hi, 200) if log else np.linspace(lo, hi, 200)
    unit = "" if p.unit == "1" else f" [{p.unit}]"
    return {"draws": draws, "prior_x": x,
            "prior_density": prior.pdf(x),
            "interval": r.summary.parameters[p.name].posterior_interval,
            "label": f"{p.name}{unit}", "log": log}
