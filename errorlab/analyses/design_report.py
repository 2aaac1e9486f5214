"""The design kind's report sections: the verified result, the optimisation's path,
baseline against optimum (table and fundus map), the sensitivity of the optimum, the
smoothing bias, the constraints and flags. Every sentence is built from the result."""

from __future__ import annotations

from ..outputs import BY_NAME
from ..report import figures as F
from ..report.html import TableBlock, fmt, fmt_pct
from ..study import Study


def _est(s, e) -> str:
    if s.objective["measure"] == "probability":
        return f"{fmt_pct(e.value)} ({fmt_pct(e.ci_low)} to {fmt_pct(e.ci_high)})"
    return f"{fmt(e.value)} ({fmt(e.ci_low)} to {fmt(e.ci_high)})"


def _diff(s, lo, hi, est=None) -> str:
    if lo is None:
        return "–"
    k, u = (100.0, " pp") if s.objective["measure"] == "probability" else (1.0, "")
    head = f"{k * est:+.3g}{u} " if est is not None else ""
    return f"{head}({k * lo:+.3g} to {k * hi:+.3g}{u})"


def _method(s, study: Study) -> str:
    st = s.settings
    temps = ", ".join(f"{t:g}" for t in st["temperatures"])
    text = (f"Method: {st['optimizer']}; learning rate {fmt(st['learning_rate'])} of each "
            f"variable's range; {len(st['temperatures'])} stages of "
            f"{st['iterations_per_stage']} steps, each on its own {st['samples_per_stage']} "
            f"common random draws of the study's error sources. ")
    if s.objective["measure"] != "mean_sd":
        text += (f"The indicators are smoothed as sigmoid(margin / t), t = {temps} by stage "
                 "(a fraction of the limit" + (", or of the baseline's quantile" if
                                               s.objective["measure"] == "quantile" else "")
                 + "). ")
    return text + (f"Gradient: {st['gradient']}. Verification: {st['evaluation']}, "
                   f"{st['verify_samples']} fresh draws common to both designs.")


def _variables_table(page, s) -> None:
    rows = [[n, v.unit, f"[{fmt(v.low)}, {fmt(v.high)}]", fmt(v.start), fmt(v.optimum),
             v.at_bound or "–"] for n, v in s.variables.items()]
    if len(s.sides) > 1 or s.chosen_side != s.baseline_side:
        rows.append(["side", "o'clock", "/".join(str(r.side) for r in s.sides),
                     str(s.baseline_side), str(s.chosen_side), "–"])
    rows.append([s.objective["label"], s.objective["unit"], "–", _est(s, s.baseline),
                 _est(s, s.optimum), "–"])
    d = s.difference
    note = (f"Objective verified on fresh draws with the discrete planner (95 % intervals: "
            f"{s.baseline.interval}). Optimum − baseline: "
            f"{_diff(s, d.ci_low, d.ci_high, d.estimate)}, {d.method}")
    if d.sign_test_p is not None:
        note += (f"; {d.discordant_better} draws better with the optimum, "
                 f"{d.discordant_worse} worse, p = {fmt(d.sign_test_p)} "
                 "(a verdict needs the interval and this test, at 0.05)")
    if d.unpaired_ci_low is not None:
        note += (f"; unpaired, as if the runs were independent: "
                 f"{_diff(s, d.unpaired_ci_low, d.unpaired_ci_high)}")
    page.table(TableBlock("Baseline and optimum", ["variable", "unit", "bounds", "baseline",
                                                   "optimum", "at bound"],
                          ["", "", "", "", "", ""], rows, [False] * 6, note=note + "."))


def _sensitivity(page, s) -> None:
    rows = []
    for n, v in s.variables.items():
        span = v.high - v.low
        rows.append([n, v.unit, fmt(v.gradient), fmt(v.gradient_se), fmt(v.gradient * span),
                     fmt(v.curvature), fmt(v.slope_resolved)])
    unit = s.objective["unit"] or "1"
    page.table(TableBlock(
        "Sensitivity of the optimum",
        ["variable", "unit", "gradient", "SE", "gradient × range", "curvature",
         "slope resolved"],
        ["", "", f"{unit}/unit", f"{unit}/unit", unit, f"{unit}/unit²", ""], rows,
        [False, False, True, True, True, True, False],
        note="Derivatives of the smoothed objective at the optimum (last stage's draws and "
             "temperature): gradient per unit of the variable with its standard error over "
             "the draws, the first-order change over the whole bound range, and the "
             "curvature (Hessian diagonal, central differences of the gradient at 2 % of "
             "the range, one-sided at a bound). Slope resolved: |gradient| > 2 SE."))
    scale = max([abs(v.gradient) * (v.high - v.low) for v in s.variables.values()] + [1e-300])
    inert = [n for n, v in s.variables.items()
             if abs(v.gradient) * (v.high - v.low) <= 1e-12 * scale
             and abs(v.curvature) * (v.high - v.low) ** 2 <= 1e-12 * scale]
    flat = [n for n, v in s.variables.items() if v.slope_resolved is False and n not in inert]
    up = 1.0 if s.objective["maximised"] else -1.0  # the direction that improves

    def pushes(v) -> bool:  # the improving direction points out of the box
        return up * v.gradient * (1.0 if v.at_bound == "high" else -1.0) > 0

    bound = [f"{n} ({v.at_bound})" for n, v in s.variables.items() if v.at_bound and pushes(v)]
    back = [f"{n} ({v.at_bound})" for n, v in s.variables.items()
            if v.at_bound and not pushes(v)]
    parts = []
    if bound:
        parts.append("At a bound: " + ", ".join(bound) + " (its gradient pushes against the "
                     "bound: the objective would improve beyond it).")
    if back:
        parts.append("At a bound, with a gradient that points back inside at the end: "
                     + ", ".join(back) + ".")
    if inert:
        parts.append("No effect on the smoothed objective on the last stage's draws "
                     "(gradient and curvature zero to rounding; a variable that acts only "
                     "through a limit that never binds on these draws, or only on a "
                     "discrete choice the smooth planner replaces): "
                     + ", ".join(f"{n} (baseline {fmt(s.variables[n].start)}, optimum "
                                 f"{fmt(s.variables[n].optimum)})" for n in inert) + ".")
    if flat:
        parts.append("Flat within the sampling noise at the optimum (|gradient| <= 2 SE): "
                     + ", ".join(f"{n} (baseline {fmt(s.variables[n].start)}, optimum "
                                 f"{fmt(s.variables[n].optimum)})" for n in flat)
                     + "; the objective does not determine where these end.")
    if parts:
        page.para(" ".join(parts))


def _bias(page, s) -> None:
    b = s.bias
    if s.objective["measure"] == "mean_sd":
        page.para("Smoothing bias: none (mean + k SD is smooth; no indicator is smoothed). "
                  f"The smooth and the discrete planner differ by {fmt(b.planner)} on the "
                  "last stage's draws.")
        return
    se = f" ± {fmt(b.se)} (SE)" if b.se is not None else ""
    units = [BY_NAME[o].unit for o in s.objective["outputs"]]
    taus = ", ".join(f"{fmt(t)} {u}" for t, u in zip(b.tau, units, strict=False))
    verdict = "within" if b.within_bound else "OUTSIDE"
    fmax = ", ".join(fmt(f) for f in b.f_max)
    bound_text = ("2 ln 2 tau f_max + 2/(1 + e^10)" if s.objective["measure"] == "probability"
                  else "(2 ln 2 tau f_max + 2/(1 + e^10)) / f_min")
    page.para(
        f"Bias at the final temperature t = {fmt(b.temperature)} (tau = {taus}): smoothed "
        "minus hard objective on the last stage's draws "
        f"{fmt(b.measured)}{se}, {verdict} the stated first-order bound {fmt(b.bound)} "
        f"= {bound_text} with f_max = {fmax} per unit, the largest density of the output "
        "within 10 tau of the limit (propagate.smooth). The smooth planner (soft trocar "
        "choice, exact initial position) and the discrete one differ by "
        f"{fmt(b.planner)} on the same draws (hard objective).")


def _flags(page, s) -> None:
    if s.constraints:
        rows = [[f, fmt(c.max_rate), _est(s._replace(objective={"measure": "probability"}),
                                          c.baseline),
                 _est(s._replace(objective={"measure": "probability"}), c.optimum),
                 fmt(c.smoothed_at_optimum), fmt(c.meets)] for f, c in s.constraints.items()]
        page.table(TableBlock("Constraints", ["flag", "largest rate", "baseline",
                                              "optimum", "smoothed at optimum", "met"],
                              ["", "1", "", "", "1", ""], rows, [False, True, False, False,
                                                                 True, False],
                              note="Verified rates (95 % Wilson intervals) on the fresh draws."))
    rows = [[f, fmt_pct(v["baseline"]), fmt_pct(v["optimum"])] for f, v in s.flags.items()]
    page.table(TableBlock("Flags on the verification draws", ["flag", "baseline", "optimum"],
                          ["", "", ""], rows, [False, True, True],
                          note="Rate of each flag, weighted over the targets."))
    if len(s.sides) > 1:
        rows = [[str(r.side), fmt(r.hard_objective)] + [fmt(x) for x in r.hard_rates]
                for r in s.sides]
        page.table(TableBlock("Sides evaluated", ["side", "objective (discrete planner, "
                                                  "last stage's draws)"]
                              + [f"rate {f}" for f in s.constraints],
                              [""] * (2 + len(s.constraints)), rows,
                              [False] + [True] * (1 + len(s.constraints)),
                              note=f"Each side optimised on its own; kept: {s.chosen_side}."))


def design_report(page, study: Study, r) -> None:
    s = r.summary
    region = s.objective["targets"] == "region"
    page.section("Design", "design")
    page.para(s.headline)
    page.para(_method(s, study))
    _variables_table(page, s)
    d = s.difference
    paired = _diff(s, d.ci_low, d.ci_high, d.estimate)
    page.figure("design_objective",
                lambda: F.plot_design_path(s.path, label=s.objective["label"],
                                           baseline=s.baseline, optimum=s.optimum).figure,
                "The objective against the Adam iteration: smoothed on the stage's common "
                "draws (a line per stage: new draws, lower temperature), and hard on the "
                "same draws with the smooth planner (dots); "
                "dotted lines separate the temperature stages. At the right: baseline and "
                "optimum (side by side) verified on fresh draws with the discrete planner "
                "(95 % CIs); "
                f"their difference, paired on those draws, is {paired}.",
                alt="objective against iteration")
    page.figure("design_variables",
                lambda: F.plot_variable_path(s.path, s.variables).figure,
                "Each design variable's path, as its position within its bounds (0: low, "
                "1: high).", alt="design variables against iteration")
    what = ("P(spec)" if s.objective["measure"] == "probability" else s.objective["label"])
    where = "grid point of the region (each planned as its own target)" if region else "target"
    page.figure("design_map",
                lambda: F.design_map_figure(r.points, what, region),
                f"{what} at each {where} "
                "for the baseline, the optimum and their difference, from the verification "
                "draws. Polar view from the microscope: angle = clock angle φ (0° at 12 "
                "o'clock, clockwise), radius = 180° − θ.", alt="baseline and optimum on the "
                "fundus")
    _sensitivity(page, s)
    _bias(page, s)
    _flags(page, s)
    page.data_table("design_variables", "Table `design_variables`")
