"""The report of a study: ``index.html``, ``index.md`` and ``figures/`` (PNG + PDF).

``write_report(out_dir, study, summary, tables, extras)`` is called by the runner after
a study ran (``errorlab.runner``); it reads only what the runner computed and draws it
(``figures``: plotting, ``html``: the pages). Which sections appear follows the data
present, so every kind of study gets the parts that apply to it:

* ``outputs`` (montecarlo, tolerance, linear): the output distributions (from the
  pooled histograms) with the seed's measured mean +- SD and the linear prediction,
  the outputs table, the flags, and the tornado chart of linearised contributions;
* ``comparison``: the validation table against the seed's measured errors;
* ``convergence``: the error of the mean vs N for the samplers;
* ``sweep``: the seed's error-source figure (Fig. errorsourse) and its findings;
* ``sobol``: first and total indices with their intervals;
* ``tolerance``: tolerance curves, the allocation and its verification;
* ``map``: fundus maps of the expected tip error and of P(tip error <= threshold).

A figure that fails to draw does not lose the run: the failure is written in the
report and returned under "warnings" (and printed to stderr).
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..propagate.problem import FLAGS, OUTPUT_MEANING, OUTPUT_UNITS
from . import figures as F
from .html import (
    Bullets,
    Code,
    Document,
    FigureBlock,
    Heading,
    Links,
    Para,
    TableBlock,
    fmt,
    fmt_pct,
    fmt_pm,
    frame_table,
    key_value_table,
    render_html,
    render_markdown,
    unit_of_source,
)

__all__ = ["write_report"]

DISPLAY_PPI = 144
MAIN_OUTPUTS = ("theta2_deg", "theta4_deg", "depth_mm", "tip_error_mm")
SHORT_NAME = {"theta2_deg": "θ2", "theta4_deg": "θ4", "depth_mm": "Z"}
PLAIN_NAME = {"theta2_deg": "θ2 error", "theta4_deg": "θ4 error", "depth_mm": "Z error",
              "tip_error_mm": "tip error", "tip_gap_mm": "tip gap",
              "visible_centre_error_mm": "visible-centre error"}


class _Report:
    def __init__(self, out: Path, tables: dict):
        self.out = out
        self.tables = tables
        self.doc: Document | None = None
        self.figures: list[str] = []
        self.warnings: list[str] = []
        self.n_fig = 0
        self.shown_tables: set[str] = set()
        self.sections: list[tuple[str, str]] = []

    def section(self, title: str, anchor: str):
        self.sections.append((title, anchor))
        self.doc.add(Heading(title, 2, anchor))

    def figure(self, stem: str, build: Callable, caption: str, alt: str = ""):
        """Draw, save as figures/<stem>.png and .pdf, and add the figure with its caption."""
        try:
            fig = build()
            F.save_figure(fig, self.out / "figures" / stem)
        except Exception as exc:  # a failed figure must not lose the run
            msg = f"figure {stem} could not be drawn: {type(exc).__name__}: {exc}"
            self.warnings.append(msg)
            print(f"errorlab report: {msg}\n{traceback.format_exc()}", file=sys.stderr)
            self.doc.add(Para(f"[{msg}]", css="warn"))
            return
        self.n_fig += 1
        png, pdf = f"figures/{stem}.png", f"figures/{stem}.pdf"
        self.figures += [png, pdf]
        # Shown at 144 px per inch, so 7.5 pt text reads like the page's own text.
        width = round(F.png_width_px(self.out / png) * DISPLAY_PPI / F.DPI)
        self.doc.add(FigureBlock(self.n_fig, png, pdf, caption, alt, width))

    def data_table(self, name: str, title: str = "", note: str = "", max_rows: int = 40):
        df = self.tables.get(name)
        if df is None:
            return
        self.shown_tables.add(name)
        self.doc.add(frame_table(title or f"Table `{name}`", df, csv=f"{name}.csv",
                                 max_rows=max_rows, note=note))


def _n_targets(study, summary) -> int:
    t = summary.get("nominal_plan", {}).get("targets")
    if t:
        return len(t)
    try:
        return int(np.asarray(study.scenario.targets_deg).shape[0])
    except AttributeError:
        return 0


def _targets_text(study, summary) -> str:
    t = summary.get("nominal_plan", {}).get("targets") or []
    pts = [f"({p['theta_deg']:g}°, {p['phi_deg']:g}°)" for p in t[:6]]
    more = f" and {len(t) - 6} more" if len(t) > 6 else ""
    return ", ".join(pts) + more


# ---------------------------------------------------------------------------------------
# Sections


def _header(r: _Report, study, summary):
    st = summary.get("study", {})
    name = getattr(study, "name", None) or st.get("name", "study")
    kind = getattr(study, "kind", None) or st.get("kind", "")
    desc = getattr(study, "description", None) or st.get("description", "")
    path = getattr(study, "path", None) or st.get("file", "")
    r.doc = Document(f"errorlab: {name}")
    r.doc.add(Heading(f"{name}", 1))
    r.doc.add(Para(f"errorlab study of kind `{kind}` · errorlab "
                   f"{summary.get('errorlab_version', '?')} · study file `{path}`",
                   css="meta"))
    if desc:
        r.doc.add(Para(desc))
    cmd = summary.get("command")
    if cmd:
        r.doc.add(Para("Command that produced this report:"), Code(str(cmd)))
    an = summary.get("analysis", {})
    n_t = _n_targets(study, summary)
    if "map" in summary and "map" in r.tables:
        rows = [("grid points (each planned as its own target)", len(r.tables["map"]), "")]
    else:
        rows = [("targets", n_t, "")]
        if n_t:
            rows.append(("target directions (θ, φ)", _targets_text(study, summary), "deg"))
    n_src = len(summary.get("sources", {}))
    rows.append(("error sources named", n_src, ""))
    if kind in ("montecarlo", "tolerance", "sobol", "map"):
        rows += [("samples", an.get("samples"), "sobol: base samples" if kind == "sobol"
                  else "per grid point" if kind == "map" else "per target"),
                 ("sampler", str(an.get("sampler")) if kind != "sobol" else "saltelli", ""),
                 ("seed", an.get("seed"), "")]
    if "sobol" in summary:
        rows += [("model runs", summary["sobol"].get("model_runs"), ""),
                 ("bootstrap resamples", an.get("bootstrap"), "")]
    if "sweep" in r.tables:
        rows.append(("sweep model runs", len(r.tables["sweep"]) // max(n_t, 1), ""))
    r.doc.add(key_value_table("Run", rows))


def _comparisons(summary) -> list[dict]:
    cmps = summary.get("comparisons")
    if cmps:
        return list(cmps)
    return [summary["comparison"]] if summary.get("comparison") else []


def _validation(r: _Report, summary):
    cmps = _comparisons(summary)
    outs = summary.get("outputs", {})
    r.section("Validation against the seed's measurements", "validation")
    for cmp in cmps:
        note = str(cmp.get("note") or "").strip().rstrip(".")
        note = (note[:1].upper() + note[1:] + ".") if note else ""
        who = f"Variant `{cmp['variant']}`" if cmp.get("variant", "base") != "base" \
            else "The study"
        r.doc.add(Para(f"{who} against {cmp.get('label', cmp.get('experiment'))} (seed "
                       f"section `{cmp.get('section', '')}`). {note}"))
    rows = []
    several = len(cmps) > 1
    for cmp in cmps:
        base = cmp.get("variant", "base") == "base"
        for name, row in cmp.get("rows", {}).items():
            lin = (outs.get(name, {}).get("linear") or {}) if base else {}
            sm, ss = row.get("seed_mean"), row.get("seed_sd")
            em, es = row.get("errorlab_mean"), row.get("errorlab_sd")
            diff = em - sm if em is not None and sm is not None else None
            ratio = es / ss if es is not None and ss else None
            rows.append(([f"{cmp.get('variant', 'base')} ({cmp.get('experiment', '')})"]
                         if several else [])
                        + [SHORT_NAME.get(name, name), OUTPUT_UNITS.get(name, ""),
                           fmt_pm(sm, ss), fmt_pm(em, es),
                           fmt_pm(lin.get("mean"), lin.get("sd")) if lin else "–",
                           fmt(diff, 3), fmt(ratio, 3)])
    lead = ["variant (seed experiment)"] if several else []
    r.doc.add(TableBlock(
        "Validation: predicted vs measured (mean ± SD)",
        lead + ["output", "unit", "seed, measured", "errorlab, Monte Carlo",
                "errorlab, linear", "Δ mean", "SD ratio"],
        [""] * len(lead) + ["", "", "→ unit", "→ unit", "→ unit", "→ unit", "1"], rows,
        [False] * len(lead) + [False, False, True, True, True, True, True],
        note="errorlab's numbers are pooled over the study's targets; errors are planned "
             "minus required (docs/model.md). Δ mean = errorlab mean − seed mean; SD ratio "
             "= errorlab SD / seed SD. The seed's "
             "numbers come from 4 targets × 4 repeats (or 4 trials), so its SDs are "
             "themselves uncertain by roughly ±20-35 %."))


def _variants(r: _Report, study, summary, extras):
    variants = summary.get("variants") or {}
    if not variants:
        return
    r.section("Variants", "variants")
    an = summary.get("analysis", {})
    cmps = {c.get("variant"): c for c in _comparisons(summary)}
    vmcs = extras.get("variants") or {}
    for vname, v in variants.items():
        r.doc.add(Heading(f"Variant `{vname}`", 3))
        base = {k: b.get("distribution") for k, b in summary.get("sources", {}).items()}
        vs = v.get("sources") or {}
        changed = [f"`{k}` {d}" for k, d in vs.items() if base.get(k) != d]
        dropped = [f"`{k}`" for k in base if k not in vs]
        text = f"Seed experiment: `{v.get('experiment')}`. " if v.get("experiment") else ""
        text += "Sources changed or added: " + ("; ".join(changed) or "none") + "."
        if dropped:
            text += " Sources dropped (fixed at 0): " + ", ".join(dropped) + "."
        r.doc.add(Para(text))
        vmc = vmcs.get(vname)
        cmp = cmps.get(vname)
        outs = v.get("outputs", {})
        if vmc is not None and getattr(vmc, "pooled_counts", None) is not None:
            seed_txt = (f" Red squares and bands: the seed's measured mean ± SD "
                        f"({cmp.get('label', cmp.get('experiment'))})." if cmp else "")
            r.figure(
                f"distributions_{_slug(vname)}",
                lambda vmc=vmc, outs=outs, cmp=cmp: F.distributions_figure(
                    vmc.pooled_edges, vmc.pooled_counts, outs, cmp),
                f"Variant {vname}: distributions of the θ2, θ4, Z and tip errors from "
                f"{an.get('samples', '?'):,} Monte Carlo samples at each of "
                f"{_n_targets(study, summary)} targets, pooled over the targets. Blue "
                f"points: errorlab's mean ± SD.{seed_txt}",
                alt=f"histograms of the errors, variant {vname}")
        levels = []
        for o in outs.values():
            levels = list(o.get("quantiles", {}))
            if levels:
                break
        rows = [[n, OUTPUT_UNITS.get(n, ""), fmt(o.get("mean")), fmt(o.get("sd"))]
                + [fmt(o.get("quantiles", {}).get(q)) for q in levels]
                + ["; ".join(f"≤ {t}: {fmt_pct(p)}" for t, p in (o.get("p_within") or {})
                             .items()) or "–"]
                for n, o in outs.items()]
        cols = ["output", "unit", "mean", "SD"] + [f"q{q}" for q in levels] + \
            ["P(|error| ≤ t)"]
        r.doc.add(TableBlock(f"Outputs of variant {vname} (pooled over targets)", cols,
                             ["", ""] + ["→ unit"] * (len(cols) - 3) + ["t in unit"], rows,
                             [False, False] + [True] * (len(cols) - 3) + [False]))


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in str(name))


def _outputs(r: _Report, study, summary, extras):
    outs = summary["outputs"]
    mc = extras.get("mc")
    an = summary.get("analysis", {})
    has_hist = mc is not None and getattr(mc, "pooled_counts", None) is not None
    is_mc = has_hist or any("quantiles" in o for o in outs.values())
    r.section("Output errors", "outputs")
    if has_hist:
        cmp = next((c for c in _comparisons(summary) if c.get("variant", "base") == "base"),
                   None)
        seed_txt = (f" Red squares and bands: the seed's measured mean ± SD "
                    f"({cmp.get('label', cmp.get('experiment'))})." if cmp else "")
        r.figure(
            "distributions",
            lambda: F.distributions_figure(mc.pooled_edges, mc.pooled_counts, outs, cmp),
            f"Distributions of the θ2, θ4, Z and tip errors from {an.get('samples', '?'):,} "
            f"{an.get('sampler', '')} Monte Carlo samples at each of "
            f"{_n_targets(study, summary)} targets, pooled over the targets (histograms). "
            "Blue points: errorlab's mean ± SD; dashed curves: the linearised prediction "
            f"N(mean, SD) of the signed errors; dotted lines: tip-error thresholds.{seed_txt}",
            alt="histograms of the joint and tip errors")
    levels = []
    for o in outs.values():
        levels = list(o.get("quantiles", {}))
        if levels:
            break
    cols = ["output", "unit", "mean", "SD"] + (["SEM"] if is_mc else [])
    cols += [f"q{q}" for q in levels]
    has_lin = is_mc and any(o.get("linear") for o in outs.values())
    if has_lin:
        cols += ["linear mean", "linear SD"]
    rows = []
    for name, o in outs.items():
        row = [name, o.get("unit", OUTPUT_UNITS.get(name, "")), fmt(o.get("mean")),
               fmt(o.get("sd"))]
        if is_mc:
            row.append(fmt(o.get("sem")))
        row += [fmt(o.get("quantiles", {}).get(q)) for q in levels]
        if has_lin:
            lin = o.get("linear") or {}
            row += [fmt(lin.get("mean")), fmt(lin.get("sd"))]
        rows.append(row)
    units = ["", ""] + ["→ unit"] * (len(cols) - 2)
    numeric = [c not in ("output", "unit") for c in cols]
    title = ("Outputs (pooled over targets)" if is_mc
             else "Outputs, linearised (first-order mean and SD, RMS over targets)")
    note = "SEM: standard error of the Monte Carlo mean; qX: quantile at level X. " \
        if is_mc else ""
    note += "; ".join(f"{n}: {o.get('meaning', OUTPUT_MEANING.get(n, ''))}"
                      for n, o in outs.items()) + "."
    r.doc.add(TableBlock(title, cols, units, rows, numeric, note=note))
    prow = [[name, fmt(float(t)), OUTPUT_UNITS.get(name, ""), fmt_pct(p)]
            for name, o in outs.items() for t, p in (o.get("p_within") or {}).items()]
    if prow:
        r.doc.add(TableBlock("Probability within thresholds, P(|error| ≤ t)",
                             ["output", "t", "unit", "P"], ["", "→ unit", "", "%"], prow,
                             [False, True, False, True]))
    flags = summary.get("flags")
    if flags:
        rows = [[f, fmt_pct(flags.get(f))] for f in FLAGS if f in flags]
        r.doc.add(TableBlock("Flags: fraction of samples × targets", ["flag", "fraction"],
                             ["", "%"], rows, [False, True]))


def _sensitivities(r: _Report, summary):
    outs = summary["outputs"]
    if not any(o.get("sensitivities") for o in outs.values()):
        return
    r.section("Linearised contributions", "sensitivities")
    r.figure(
        "tornado", lambda: F.tornado_figure(outs),
        "Contribution |J|σ of each error source to the SD of the θ2, θ4, Z and tip errors "
        "(first-order, from the autodiff Jacobian J at the sources' expectations and the "
        "sources' SDs σ; RMS over the targets; the 10 largest per output). For independent "
        "sources the squares add up to the linear variance.",
        alt="tornado chart of linearised contributions")
    rows = []
    for name in MAIN_OUTPUTS:
        sens = outs.get(name, {}).get("sensitivities", {})
        items = [(s, v) for s, v in sens.items() if v.get("sd_contribution") is not None]
        if not items:
            continue
        big = max(v["sd_contribution"] for _, v in items)
        items = [(s, v) for s, v in items if v["sd_contribution"] > F.NOISE * big]
        items.sort(key=lambda sv: -sv[1]["sd_contribution"])
        for s, v in items:
            by_t = v.get("per_unit_by_target")
            rms = float(np.sqrt(np.mean(np.square(by_t)))) if by_t else None
            rows.append([name, s, fmt(v.get("per_unit")), fmt(rms),
                         v.get("unit", f"{OUTPUT_UNITS[name]}/{unit_of_source(s)}"),
                         fmt(v.get("sd_contribution")), OUTPUT_UNITS[name]])
    r.doc.add(TableBlock("Sensitivities and SD contributions",
                         ["output", "source", "per_unit (mean)", "per_unit (RMS)",
                          "per_unit unit", "sd_contribution", "unit"],
                         ["", "", "→ per_unit unit", "→ per_unit unit", "", "→ unit", ""],
                         rows, [False, False, True, True, False, True, False],
                         note="per_unit: d output / d source, mean and RMS over the targets "
                              "(the mean cancels where the sign changes between targets); "
                              "sd_contribution: |J|σ, RMS over the targets. For the tip "
                              "error, a norm, per_unit is the derivative along the nominal "
                              "landing offset (0 where that offset is 0, since the norm has "
                              "no derivative there), while its contribution comes from the "
                              "offset vector. Contributions below 1e-9 of the largest "
                              "(rounding noise) are left out; per target in "
                              "`sensitivities.csv`."))


def _convergence(r: _Report, summary):
    rows = summary["convergence"]
    r.section("Convergence of the mean", "convergence")
    r.figure(
        "convergence", lambda: F.convergence_figure(rows),
        "RMS error of the Monte Carlo mean of the θ2, θ4, Z and tip errors against the "
        "number of samples N for random, scrambled Sobol' and Latin-hypercube sampling (16 "
        "repeats each, against a 2^16-point Sobol' reference); the dotted line falls as "
        "N^-1/2, the rate of random sampling.", alt="log-log convergence of the mean")
    r.data_table("convergence", "RMS error of the mean (per sampler and N)")


def _sweep(r: _Report, study, summary):
    table = r.tables["sweep"]
    fits = r.tables.get("fits")
    n_t = table["target"].nunique()
    sources = list(dict.fromkeys(table["source"]))
    r.section("Error-source sweeps (the seed's Fig. errorsourse)", "sweep")
    r.figure(
        "sweep_joints", lambda: F.sweep_figure(table, fits, sources),
        f"Each error source alone, swept over its values (all others zero), against the "
        f"resulting θ2 (t2) and θ4 (t4) errors at {n_t} targets ({_targets_text(study, summary)}"
        "), as in the seed's Fig. errorsourse: points are computed, lines are the "
        "least-squares fits, one line style per target.",
        alt="input error vs joint error per source")
    depth = np.abs(table["depth_mm"].to_numpy(dtype=float)) if "depth_mm" in table else None
    if depth is not None and depth.size and depth.max() > 1e-9:
        r.figure(
            "sweep_depth", lambda: F.sweep_figure(table, fits, sources, outputs=("depth_mm",)),
            "The same sweeps against the depth (Z) error, with the least-squares lines.",
            alt="input error vs depth error per source")
    elif depth is not None:
        r.doc.add(Para(f"The Z (depth) error stays below 1e-9 mm ({depth.max():.1e} mm at "
                       "most) for every swept source, so it has no panel: none of them changes "
                       "the distance from the RCM to the target, which sets Z."))
    findings = summary.get("sweep", {}).get("findings") or []
    if findings:
        n_ok = sum(bool(f.get("agrees")) for f in findings)
        r.doc.add(Para(f"errorlab agrees with {n_ok} of the seed's {len(findings)} findings "
                       "on the error sources (verdicts from the fitted slopes, mean |slope| "
                       "over the targets)."))
        rows = [[f.get("finding", ""), f.get("seed", ""), f.get("errorlab", ""),
                 ("agrees", "agrees") if f.get("agrees") else ("differs", "differs"),
                 f.get("note", "")] for f in findings]
        r.doc.add(TableBlock("The seed's findings vs errorlab", ["finding", "seed's statement",
                                                                  "errorlab", "verdict",
                                                                  "note"],
                             ["", "", "slopes", "", ""], rows,
                             [False, False, False, False, False]))
    r.data_table("fits", "Fitted lines per source, target and joint",
                 note="r2 is meaningless where the joint barely moves (|slope| ~ 1e-16): "
                      "there it fits rounding noise.")


def _sobol(r: _Report, summary):
    sb = summary["sobol"]
    idx = sb.get("indices", {})
    r.section("Sobol' sensitivity indices", "sobol")
    conf = sb.get("confidence", 0.95)
    r.figure(
        "sobol", lambda: F.sobol_figure(idx),
        f"First-order (light) and total (dark) Sobol' indices of the error sources for the "
        f"θ2, θ4, Z and tip errors, with {conf:.0%} bootstrap intervals (error bars), from "
        f"{sb.get('base_samples', '?')} base samples ({sb.get('model_runs', '?')} model runs); "
        "pooled over targets by variance weights. Only sources with a total index above "
        "0.005 are shown (at most 10).", alt="bar chart of Sobol' indices")
    rows = []
    for out, per in idx.items():
        for s in sorted(per, key=lambda s: -(per[s].get("total") or 0)):
            v = per[s]
            fci, tci = v.get("first_ci") or [None, None], v.get("total_ci") or [None, None]
            rows.append([out, s, fmt(v.get("first"), 3), f"[{fmt(fci[0], 3)}, {fmt(fci[1], 3)}]",
                         fmt(v.get("total"), 3), f"[{fmt(tci[0], 3)}, {fmt(tci[1], 3)}]"])
    r.doc.add(TableBlock("Sobol' indices (pooled over targets)",
                         ["output", "source", "first", "first CI", "total", "total CI"],
                         ["", "", "1", "1", "1", "1"], rows,
                         [False, False, True, True, True, True],
                         note="Indices of a source that does not act on an output are 0 up "
                              "to sampling noise; per target in `sobol.csv`."))


def _current_sd(summary, tol) -> dict:
    cur = {s: v.get("sd_equivalent") for s, v in summary.get("sources", {}).items()}
    for sp in tol.get("specs", []):
        for part in ("single_source", "allocation"):
            for s, v in (sp.get(part) or {}).items():
                if cur.get(s) in (None, 0) and v.get("current_sd"):
                    cur[s] = v["current_sd"]
    return cur


def _spec_outputs(out: str) -> str:
    return " and ".join(f"|{PLAIN_NAME.get(o.strip(), o.strip())}|"
                        for o in str(out).split(" and "))


def _tolerance(r: _Report, summary):
    tol = summary["tolerance"]
    r.section("Tolerance allocation", "tolerance")
    if tol.get("headline"):
        r.doc.add(Bullets([str(h) for h in tol["headline"]]))
    curves = tol.get("curves")
    cur = _current_sd(summary, tol)
    if curves and curves.get("sources"):
        out = curves.get("output", "")
        r.figure(
            "tolerance_curves", lambda: F.plot_tolerance_curves(curves, cur).figure,
            f"Largest SD each source may have, alone, for P({_spec_outputs(out)} ≤ "
            f"limit) ≥ {curves.get('probability')}, against the limit, divided by the "
            "source's current SD. The sources have different units (deg, mm, %); the ratio "
            "puts them on one axis and reads directly: below the dashed line at 1 the source "
            "alone already breaks the spec and must be made more precise by that factor.",
            alt="tolerance curves")
    specs = tol.get("specs", [])
    if any(sp.get("allocation") for sp in specs):
        r.figure(
            "tolerance_allocation", lambda: F.plot_allocation(specs).figure,
            "Allocation of the error budget: for each source, its current SD divided by the "
            "SD allocated to it so that all sources together meet the spec; beyond the line "
            "at 1 the source must improve by that factor, below it the source has margin.",
            alt="allocation factors per source")
    for sp in specs:
        label = sp.get("label", "spec")
        r.doc.add(Heading(f"Spec: {label}", 3))
        outs = ", ".join(f"|{o}| ≤ {fmt(lim)} {OUTPUT_UNITS.get(o, '')}"
                         for o, lim in zip(sp.get("outputs", []), sp.get("limits", []),
                                           strict=False))
        text = f"Requirement: {outs} with probability ≥ {sp.get('probability')}."
        ver = sp.get("verification") or {}
        if ver:
            text += (f" Verified by Monte Carlo ({ver.get('samples', '?')} samples): P = "
                     f"{fmt(ver.get('probability'))} (95 % CI {fmt(ver.get('ci_low'))} to "
                     f"{fmt(ver.get('ci_high'))}), "
                     + ("meets the spec." if ver.get("meets") else "does NOT meet the spec."))
        cur_p = sp.get("current") or {}
        if cur_p.get("probability") is not None:
            text += (f" With the current SDs: P = {fmt(cur_p['probability'])}, "
                     + ("meets." if cur_p.get("meets") else "fails."))
        if sp.get("mc_scale") is not None:
            text += (f" The linear allocation was scaled by {fmt(sp['mc_scale'])} to meet the "
                     "spec under Monte Carlo.")
        r.doc.add(Para(text))
        alloc = sp.get("allocation") or {}
        if alloc:
            rows = [[s, a.get("unit", unit_of_source(s)), fmt(a.get("current_sd")),
                     fmt(a.get("linear_sd")), fmt(a.get("mc_sd")), fmt(a.get("factor")),
                     fmt(a.get("meets")), fmt(a.get("cost"))] for s, a in alloc.items()]
            r.doc.add(TableBlock(f"Allocation for {label}",
                                 ["source", "unit", "current SD", "allocated SD (linear)",
                                  "allocated SD (Monte Carlo)", "factor current/allocated",
                                  "meets now", "cost"],
                                 ["", "", "→ unit", "→ unit", "→ unit", "1", "", "1"], rows,
                                 [False, False, True, True, True, True, False, True]))
        single = sp.get("single_source") or {}
        if single:
            rows = [[s, a.get("unit", unit_of_source(s)), fmt(a.get("current_sd")),
                     fmt(a.get("linear_sd")), fmt(a.get("mc_sd"))] for s, a in single.items()]
            r.doc.add(TableBlock(f"Each source alone for {label}",
                                 ["source", "unit", "current SD", "allowed SD (linear)",
                                  "allowed SD (Monte Carlo)"],
                                 ["", "", "→ unit", "→ unit", "→ unit"], rows,
                                 [False, False, True, True, True],
                                 note="∞ or –: the source alone cannot break the spec."))


def _map(r: _Report, summary):
    mp = summary["map"]
    table = r.tables["map"]
    thr = mp.get("threshold_mm")
    r.section("Fundus maps", "map")
    geometry = ("Polar fundus map seen from the microscope: the angle is the clock angle "
                "φ (0° at 12 o'clock, top; 90° at 3 o'clock, right; clockwise), the radius "
                "is 180° − θ, the angle from the posterior pole.")
    bounds = (" Solid black contour: boundary of the visible-accessible (reachable) region; "
              "dashed red: where the eye-tilt limit starts to bind.")
    r.figure(
        "map_tip_error",
        lambda: F.plot_fundus_map(table, "tip_error_mean_mm",
                                  label="expected tip error (mm)", cmap="viridis").figure,
        "Expected tip error (mm) over the fundus. " + geometry + bounds,
        alt="fundus map of the expected tip error")
    r.figure(
        "map_p_within",
        lambda: F.plot_fundus_map(table, "p_within", label=f"P(tip error ≤ {fmt(thr)} mm)",
                                  cmap="cividis", vmin=0.0, vmax=1.0).figure,
        f"Probability that the tip lands within {fmt(thr)} mm of the target. " + geometry
        + bounds, alt="fundus map of the probability of reaching the target")
    grid = mp.get("grid", {})
    rows = [("threshold", thr, "mm"),
            ("grid θ values", len(grid.get("theta_deg", [])), ""),
            ("grid φ values", len(grid.get("phi_deg", [])), "")]
    for c in ("reachable", "tilt_limited", "outside_visible", "outside_working_angle"):
        if c in table and f"{c}_fraction" not in mp:
            rows.append((f"fraction of grid {c}", fmt_pct(table[c].astype(float).mean()), ""))
    for k, v in mp.items():
        if k in ("threshold_mm", "grid"):
            continue
        if isinstance(v, dict) and {"theta_deg", "phi_deg"} <= set(v):
            extra = ", ".join(f"{kk} = {fmt(vv)}" for kk, vv in v.items()
                              if kk not in ("theta_deg", "phi_deg"))
            rows.append((f"{k} target", f"θ = {fmt(v['theta_deg'])}°, φ = "
                         f"{fmt(v['phi_deg'])}°" + (f"; {extra}" if extra else ""), ""))
        elif isinstance(v, int | float | str | bool):
            rows.append((k, fmt_pct(v) if k.endswith("_fraction") else v,
                         "" if k.endswith("_fraction") else OUTPUT_UNITS.get(k, "")))
    r.doc.add(key_value_table("Map", rows))


def _inputs(r: _Report, summary):
    src = summary.get("sources", {})
    plan = summary.get("nominal_plan", {})
    if not src and not plan:
        return
    r.section("Inputs", "inputs")
    if src:
        rows = [[n, v.get("unit", ""), fmt(v.get("seed_error")), v.get("side", ""),
                 v.get("distribution", ""), fmt(v.get("sd_equivalent")), v.get("meaning", "")]
                for n, v in src.items()]
        r.doc.add(TableBlock("Error sources", ["source", "unit", "seed error", "side",
                                               "distribution", "SD", "meaning"],
                             ["", "", "", "", "→ unit", "→ unit", ""], rows,
                             [False, False, True, False, False, True, False],
                             note="Sources not named are fixed at 0. seed error: the number "
                                  "(1)-(7) of the seed's Discussion."))
    if plan:
        scal = [(k, v if not isinstance(v, list) else ", ".join(fmt(x) for x in v),
                 "deg" if k.endswith("_deg") else "mm" if k.endswith("_mm") else "")
                for k, v in plan.items() if k != "targets"]
        r.doc.add(key_value_table("Nominal plan (no errors)", scal))
        tg = plan.get("targets") or []
        if tg:
            cols = list(tg[0])
            rows = [[fmt(t.get(c)) for c in cols] for t in tg]
            units = ["deg" if c.endswith("_deg") else "mm" if c.endswith("_mm") else ""
                     for c in cols]
            r.doc.add(TableBlock("Nominal joint targets", cols, units, rows,
                                 [isinstance(tg[0].get(c), int | float)
                                  and not isinstance(tg[0].get(c), bool) for c in cols]))


def _other_tables(r: _Report):
    rest = [n for n in r.tables if n not in r.shown_tables and n != "samples"]
    if not rest:
        return
    r.section("Tables", "tables")
    for n in rest:
        r.data_table(n)


def _files(r: _Report):
    r.section("Files", "files")
    items = [(f"{n}.csv", f"{n}.csv", f"{len(df)} rows × {len(df.columns)} columns")
             for n, df in r.tables.items()]
    items += [("summary.json", "summary.json", "every number of this report"),
              ("study.toml", "study.toml", "the study file as run")]
    r.doc.add(Links(items))


def _contents(r: _Report, at: int):
    if len(r.sections) > 2:
        r.doc.blocks.insert(at, Links([(t, f"#{a}", "") for t, a in r.sections]))


def write_report(out_dir: Path, study, summary: dict, tables: dict, extras: dict) -> dict:
    """Write index.html, index.md and figures/*.png|pdf of a study into ``out_dir``.

    Returns {"figures": [relative paths], "html": "index.html", "markdown": "index.md"}
    (and "warnings": [...] if a figure could not be drawn).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r = _Report(out, dict(tables or {}))
    extras = extras or {}
    _header(r, study, summary)
    contents_at = len(r.doc.blocks)
    if "tolerance" in summary:
        _tolerance(r, summary)
    if _comparisons(summary):
        _validation(r, summary)
    if "outputs" in summary:
        _outputs(r, study, summary, extras)
        _sensitivities(r, summary)
    _variants(r, study, summary, extras)
    if "convergence" in summary:
        _convergence(r, summary)
    if "sweep" in r.tables:
        _sweep(r, study, summary)
    if "sobol" in summary:
        _sobol(r, summary)
    if "map" in summary and "map" in r.tables:
        _map(r, summary)
    _inputs(r, summary)
    _other_tables(r)
    _files(r)
    _contents(r, contents_at)
    if r.warnings:
        r.doc.blocks.insert(contents_at, Bullets([f"Warning: {w}" for w in r.warnings]))
    (out / "index.html").write_text(render_html(r.doc), encoding="utf-8")
    (out / "index.md").write_text(render_markdown(r.doc), encoding="utf-8")
    result = {"figures": r.figures, "html": "index.html", "markdown": "index.md"}
    if r.warnings:
        result["warnings"] = r.warnings
    return result

