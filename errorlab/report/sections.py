"""Report sections several study kinds share: the output errors (Monte Carlo or
linearised), the linearised contributions, the validation against the seed's
measurements, the variants and the convergence of the mean.

Each reads typed results (``errorlab.analyses.common``): no summary dictionaries.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ..outputs import BY_NAME, FLAG_NAMES, MAIN
from . import figures as F
from .html import TableBlock, fmt, fmt_pct, fmt_pm
from .page import Page


def slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in str(name))


def targets_text(targets_deg) -> str:
    t = np.asarray(targets_deg)
    pts = [f"({p[0]:g}°, {p[1]:g}°)" for p in t[:6]]
    more = f" and {len(t) - 6} more" if len(t) > 6 else ""
    return ", ".join(pts) + more


def validation(page: Page, comparisons: Sequence, outputs: Mapping) -> None:
    """The study (and its variants) beside the seed's measurements: each experiment
    simulated as it was run, the measured mean and SD placed in their predictive
    distributions, and the sources that move each output (all computed)."""
    page.section("Validation against the seed's measurements", "validation")
    for cmp in comparisons:
        note = cmp.note.strip().rstrip(".")
        note = (note[:1].upper() + note[1:] + ".") if note else ""
        who = f"Variant `{cmp.variant}`" if cmp.variant != "base" else "The study"
        page.para(f"{who} against {cmp.label} (seed section `{cmp.section}`). {note}")
        if cmp.explanation:
            page.para("What moves each output (first order, at the sources' expectations): "
                      + " ".join(cmp.explanation))
        if cmp.predictive:
            level = f"{cmp.design.level:.0%}"
            page.figure(
                f"predictive_{slug(cmp.variant)}", lambda cmp=cmp: F.predictive_figure(cmp),
                f"{who} ({cmp.experiment}): predictive distributions of the experiment's "
                f"mean (top) and SD (bottom) of each joint error, from "
                f"{cmp.design.replications:,} simulated repeats of the experiment as run "
                f"({cmp.design.trials} trials x {cmp.design.targets} targets, each source "
                f"drawn at its scope); shaded: the central {level} interval; vermillion line: the "
                "seed's measured value, or an arrow at the edge with its value where it lies "
                "far outside the predictive distribution (the axis then keeps the "
                "distribution readable; 0.5 % tails of the draws beyond the axis are not "
                "drawn).", alt=f"predictive distributions, {cmp.variant}")
    rows = []
    several = len(comparisons) > 1
    for cmp in comparisons:
        for name, row in cmp.rows.items():
            lead = [f"{cmp.variant} ({cmp.experiment})"] if several else []
            if row.mean_check is None:
                rows.append(lead + [BY_NAME[name].symbol, BY_NAME[name].unit,
                                    fmt_pm(row.seed_mean, row.seed_sd),
                                    fmt_pm(row.errorlab_mean, row.errorlab_sd),
                                    "–", "–", "–", "–",
                                    fmt((row.errorlab_sd / row.seed_sd) ** 2
                                        if row.seed_sd else None, 3)])
                continue
            m, sd = row.mean_check, row.sd_check
            rows.append(lead + [
                BY_NAME[name].symbol, BY_NAME[name].unit, fmt_pm(row.seed_mean, row.seed_sd),
                fmt_pm(row.errorlab_mean, row.errorlab_sd),
                f"{fmt(m.interval[0], 3)} to {fmt(m.interval[1], 3)} ({m.verdict})",
                fmt(m.p_two_sided, 2),
                f"{fmt(sd.interval[0], 3)} to {fmt(sd.interval[1], 3)} ({sd.verdict})",
                fmt(sd.p_two_sided, 2), fmt(row.variance_ratio, 3)])
    lead = ["variant (seed experiment)"] if several else []
    level = next((f"{c.design.level:.0%}" for c in comparisons if c.design), "90%")
    page.table(TableBlock(
        "Validation: the measured mean and SD in the experiment's predictive distribution",
        lead + ["output", "unit", "seed, measured", "errorlab per point",
                f"mean: {level} interval", "p (mean)", f"SD: {level} interval", "p (SD)",
                "variance ratio"],
        [""] * len(lead) + ["", "", "→ unit", "→ unit", "→ unit", "", "→ unit", "", "1"],
        rows, [False] * len(lead) + [False, False, True, True, True, True, True, True, True],
        note="errorlab per point: mean ± SD over all samples and targets. Intervals: the "
             "central predictive interval of the experiment's mean and SD when the "
             "experiment is simulated as it was run (trials x targets points, each source "
             "drawn once per session, trial or target: its scope); p: two-sided tail "
             "probability of the measured value in that distribution. Variance ratio = "
             "E[predicted SD^2] / measured SD^2: the share of the measured variance the "
             "modelled sources account for (the square of an SD ratio)."))


def output_table(page: Page, outputs: Mapping, monte_carlo: bool) -> None:
    """The outputs table: Monte Carlo mean, SD, SEM, quantiles (and the linear mean and
    SD), or the linearised mean and SD."""
    levels = list(next(iter(outputs.values())).quantiles) if monte_carlo else []
    has_lin = monte_carlo and any(o.linear is not None for o in outputs.values())
    cols = ["output", "unit", "mean", "SD"] + (["SEM"] if monte_carlo else [])
    cols += [f"q{q}" for q in levels] + (["linear mean", "linear SD"] if has_lin else [])
    rows = []
    for name, o in outputs.items():
        row = [name, o.unit, fmt(o.mean), fmt(o.sd)]
        if monte_carlo:
            row.append(fmt(o.sem))
            row += [fmt(o.quantiles[q]) for q in levels]
        if has_lin:
            row += ([fmt(o.linear.mean), fmt(o.linear.sd)] if o.linear is not None
                    else ["–", "–"])
        rows.append(row)
    title = ("Outputs (pooled over targets)" if monte_carlo
             else "Outputs, linearised (first-order mean and SD, RMS over targets)")
    note = "SEM: standard error of the Monte Carlo mean; qX: quantile at level X. " \
        if monte_carlo else ""
    note += "; ".join(f"{n}: {o.meaning}" for n, o in outputs.items()) + "."
    page.table(TableBlock(title, cols, ["", ""] + ["→ unit"] * (len(cols) - 2), rows,
                          [c not in ("output", "unit") for c in cols], note=note))


def monte_carlo_outputs(page: Page, study, mc, outputs: Mapping, flags: Mapping,
                        comparison) -> None:
    """Distributions figure, outputs table, P(within) and flags of a Monte Carlo run."""
    analysis = study.analysis
    page.section("Output errors", "outputs")
    seed_txt = (f" Red squares and bands: the seed's measured mean ± SD ({comparison.label})."
                if comparison is not None else "")
    page.figure(
        "distributions",
        lambda: F.distributions_figure(mc.pooled_edges, mc.pooled_counts, outputs, comparison),
        f"Distributions of the θ2, θ4, Z and tip errors from {analysis['samples']:,} "
        f"{analysis['sampler']} Monte Carlo samples at each of {study.n_targets} targets, pooled "
        "over the targets (histograms). Blue points: errorlab's mean ± SD; dashed curves: "
        "the linearised prediction N(mean, SD) of the signed errors; dotted lines: "
        f"tip-error thresholds.{seed_txt}",
        alt="histograms of the joint and tip errors")
    output_table(page, outputs, monte_carlo=True)
    prow = [[name, fmt(float(t)), o.unit, fmt_pct(p)]
            for name, o in outputs.items() for t, p in o.p_within.items()]
    if prow:
        page.table(TableBlock("Probability within thresholds, P(|error| ≤ t)",
                              ["output", "t", "unit", "P"], ["", "→ unit", "", "%"], prow,
                              [False, True, False, True]))
    page.table(TableBlock("Flags: fraction of samples × targets", ["flag", "fraction"],
                          ["", "%"], [[f, fmt_pct(flags[f])] for f in FLAG_NAMES],
                          [False, True]))


def _measured_sd(comparison) -> dict:
    """{output: measured SD} of a seed experiment set beside the study (or {})."""
    rows = getattr(comparison, "rows", None) or {}
    return {k: float(r.seed_sd) for k, r in rows.items() if getattr(r, "seed_sd", None)}


def sensitivities(page: Page, outputs: Mapping, linear=None, comparison=None,
                  samples: int | None = None) -> None:
    """Variance shares that add up (with ``linear``, the LinearResult) and the table of
    the linearised sensitivities and contributions |J| sigma."""
    if not any(o.sensitivities for o in outputs.values()):
        return
    from ..analyses.common import variance_budget

    page.section("Linearised contributions", "sensitivities")
    if linear is not None:
        mc = samples is not None
        budgets = [variance_budget(linear, n, outputs[n] if mc else None) for n in MAIN]
        measured = _measured_sd(comparison)
        what = (f"the Monte Carlo variance ({samples:,} samples per target)" if mc
                else "the linearised variance")
        ref = (" Vermillion dashed line: the seed's measured SD² in the same units, "
               f"({comparison.label}); an arrow where it is off the scale."
               if measured else "")
        page.figure(
            "variance_shares", lambda: F.variance_figure(budgets, measured),
            f"Shares of {what} of the θ2, θ4 and Z errors, and of the mean square E[tip²] "
            "of the tip error (a norm, whose variance does not split by source), averaged "
            "over the targets: each source's first-order term (J_i σ_i)² (blue; J the "
            "autodiff Jacobian at the sources' expectations), the cross terms of correlated "
            "sources (purple)"
            + (", and the residue Monte Carlo minus linear: nonlinearity and interactions "
               "(orange, negative where the linear model overestimates)" if mc else "")
            + ". The bars add up to 100 % (the grey line)." + ref,
            alt="variance shares per source")
    rows = []
    for name in MAIN:
        sens = outputs[name].sensitivities or {}
        if not sens:
            continue
        big = max(v.sd_contribution for v in sens.values())
        items = sorted(((s, v) for s, v in sens.items() if v.sd_contribution > F.NOISE * big),
                       key=lambda sv: -sv[1].sd_contribution)
        for s, v in items:
            rows.append([name, s, fmt(v.per_unit), fmt(v.per_unit_rms), v.unit,
                         fmt(v.sd_contribution), BY_NAME[name].unit])
    page.table(TableBlock(
        "Sensitivities and SD contributions",
        ["output", "source", "per_unit (mean)", "per_unit (RMS)", "per_unit unit",
         "sd_contribution", "unit"],
        ["", "", "→ per_unit unit", "→ per_unit unit", "", "→ unit", ""],
        rows, [False, False, True, True, False, True, False],
        note="per_unit: d output / d source, mean and RMS over the targets (the mean "
             "cancels where the sign changes between targets); sd_contribution: |J|σ, RMS "
             "over the targets. For the tip error, a norm, per_unit is the derivative along "
             "the nominal landing offset (0 where that offset is 0, since the norm has no "
             "derivative there), while its contribution comes from the offset vector. "
             "Contributions below 1e-9 of the largest (rounding noise) are left out; per "
             "target in `sensitivities.csv`."))


def variants(page: Page, study, results: Mapping, comparisons: Mapping) -> None:
    """One subsection per variant: what it changes, its distributions and outputs."""
    page.section("Variants", "variants")
    base = {k: s.distribution.describe() for k, s in study.sources.items()}
    for vname, v in results.items():
        page.heading(f"Variant `{vname}`", 3)
        vs = {k: s.distribution.describe() for k, s in v.sources.items()}
        changed = [f"`{k}` {d}" for k, d in vs.items() if base.get(k) != d]
        text = f"Seed experiment: `{v.experiment}`. " if v.experiment else ""
        text += "Sources changed or added: " + ("; ".join(changed) or "none") + "."
        page.para(text)
        cmp = comparisons.get(vname)
        seed_txt = (f" Red squares and bands: the seed's measured mean ± SD ({cmp.label})."
                    if cmp is not None else "")
        page.figure(
            f"distributions_{slug(vname)}",
            lambda v=v, cmp=cmp: F.distributions_figure(v.mc.pooled_edges, v.mc.pooled_counts,
                                                        v.outputs, cmp),
            f"Variant {vname}: distributions of the θ2, θ4, Z and tip errors from "
            f"{study.analysis['samples']:,} Monte Carlo samples at each of "
            f"{study.n_targets} targets, pooled over the targets. Blue points: errorlab's "
            f"mean ± SD.{seed_txt}", alt=f"histograms of the errors, variant {vname}")
        levels = list(next(iter(v.outputs.values())).quantiles)
        rows = [[n, o.unit, fmt(o.mean), fmt(o.sd)] + [fmt(o.quantiles[q]) for q in levels]
                + ["; ".join(f"≤ {t}: {fmt_pct(p)}" for t, p in o.p_within.items()) or "–"]
                for n, o in v.outputs.items()]
        cols = ["output", "unit", "mean", "SD"] + [f"q{q}" for q in levels] + \
            ["P(|error| ≤ t)"]
        page.table(TableBlock(f"Outputs of variant {vname} (pooled over targets)", cols,
                              ["", ""] + ["→ unit"] * (len(cols) - 3) + ["t in unit"], rows,
                              [False, False] + [True] * (len(cols) - 3) + [False]))


def convergence(page: Page, rows: Sequence, repeats: int = 16, reference_n: int = 2**16,
                targets: int | None = None) -> None:
    page.section("Convergence of the mean", "convergence")
    ref = f"a {reference_n:,}-point scrambled Sobol' reference (another seed)"
    page.figure(
        "convergence",
        lambda: F.convergence_figure(rows, repeats=repeats, reference=ref),
        "RMS error of the Monte Carlo mean of the θ2, θ4, Z and tip errors (pooled over "
        f"{'the ' + str(targets) + ' ' if targets else 'the '}targets) against the number of "
        "samples N for random, scrambled Sobol' and Latin-hypercube sampling: each point is "
        f"the RMS over {repeats} replications (independent seeds) of the mean's error "
        f"against {ref}; the dotted line falls as N^-1/2, the rate of random sampling. "
        "The reference's own error bounds what the lowest points can show.",
        alt="log-log convergence of the mean")
    page.data_table("convergence", "RMS error of the mean (per sampler and N)")


def source_rows(sources: Mapping) -> list:
    """Rows of the error-source table (name, unit, seed error, side, distribution, SD,
    meaning)."""
    return [[n, v.unit, fmt(v.seed_error), v.side, v.distribution, fmt(v.sd_equivalent),
             v.meaning] for n, v in sources.items()]
