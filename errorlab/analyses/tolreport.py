"""The report of the tolerance kind: P(spec) against each source's SD, the allocation,
and per spec its allocation, single-source and conditional tables."""

from __future__ import annotations

from ..outputs import BY_NAME
from ..report import figures as F
from ..report.html import TableBlock, fmt, fmt_pct, unit_of_source

MEASURES = ("What the outputs measure: tip_error_mm is lateral, the distance on the retina "
            "from the target to where the instrument's line meets it, whatever the depth (a "
            "depth error alone never changes it); tip_gap_mm is the depth, along the "
            "instrument from the commanded tip to the retina (> 0 stops short, < 0 would "
            "pierce); a spec on both (`[[tolerance.combined]]`) bounds both at once "
            "(docs/model.md section 14).")


def _spec_text(s) -> str:
    outs = ", ".join(f"|{o}| ≤ {fmt(lim)} {BY_NAME[o].unit}"
                     for o, lim in zip(s.outputs, s.limits, strict=True))
    v = s.verification
    if not s.feasible:
        return (f"Requirement: {outs} with probability ≥ {s.probability}. No allocation meets "
                f"it with the floors stated: with every source at its floor (0 without one), "
                f"P = {fmt(v.probability)} (95 % CI {fmt(v.ci_low)} to {fmt(v.ci_high)}; "
                f"{v.samples} Monte Carlo samples). With the current SDs: P = "
                f"{fmt(s.current.probability)}. The allocation table below shows that limit "
                "(the free sources at 0).")
    text = (f"Requirement: {outs} with probability ≥ {s.probability}. Verified by Monte Carlo "
            f"({v.samples} samples): P = {fmt(v.probability)} (95 % CI {fmt(v.ci_low)} to "
            f"{fmt(v.ci_high)}), " + ("meets the spec." if v.meets else
                                      "does NOT meet the spec."))
    text += (f" With the current SDs: P = {fmt(s.current.probability)}, "
             + ("meets." if s.current.meets else "fails."))
    floored = [nm for nm, a in s.allocation.items() if a.at_floor]
    if floored:
        text += (" Held at their floors (they cannot be made better): "
                 + ", ".join(f"`{nm}`" for nm in floored) + ".")
    if not s.feasible:
        text += " No allocation meets the spec with these floors."
    return text + (f" The linear allocation was scaled by {fmt(s.mc_scale)} to meet the spec "
                   "under Monte Carlo.")


def _allocation_table(page, s) -> None:
    rows = [[nm, a.unit or unit_of_source(nm), fmt(a.current_sd), fmt(a.floor or None),
             fmt(a.linear_sd), fmt(a.mc_sd), fmt(a.factor), fmt(a.meets),
             "yes" if a.at_floor else "", fmt(a.cost)]
            for nm, a in s.allocation.items()]
    page.table(TableBlock(f"Allocation for {s.label}",
                          ["source", "unit", "current SD", "floor", "allocated SD (linear)",
                           "allocated SD (Monte Carlo)", "factor current/allocated",
                           "meets now", "at floor", "cost"],
                          ["", "", "→ unit", "→ unit", "→ unit", "→ unit", "1", "", "", "1"],
                          rows, [False, False, True, True, True, True, True, False, False,
                                 True],
                          note="floor: the smallest SD the source can be made "
                               "(`sources.NAME.floor`; – none stated)."))


def _single_table(page, s) -> None:
    rows = [[nm, a.unit, fmt(a.current_sd), fmt(a.linear_sd), fmt(a.mc_sd)]
            for nm, a in s.single_source.items()]
    page.table(TableBlock(f"Each source alone for {s.label}",
                          ["source", "unit", "current SD", "allowed SD (linear)",
                           "allowed SD (Monte Carlo)"],
                          ["", "", "→ unit", "→ unit", "→ unit"], rows,
                          [False, False, True, True, True],
                          note="The others at zero. ∞ or –: the source alone cannot break "
                               "the spec."))


def _conditional_table(page, s) -> None:
    if not s.conditional:
        return
    rows = []
    for c in s.conditional:
        blocked = "; ".join(f"{b.source} → {fmt_pct(b.probability)}" for b in c.blocking)
        rows.append([" + ".join(c.sources), ", ".join(fmt(c.current_sd[n]) for n in c.sources),
                     ", ".join(fmt(c.allowed_sd[n]) for n in c.sources) if c.feasible
                     else "none suffices", fmt(c.scale) if c.feasible else "–",
                     fmt_pct(c.probability_at_floor),
                     fmt_pct(c.verification.probability) if c.verification else "–",
                     blocked or "–"])
    page.table(TableBlock(
        f"Conditional tolerance for {s.label}",
        ["sources", "current SD", "largest SD", "scale", "P at zero (floor)", "P verified",
         "blocking: P once each is at its floor too"],
        [""] * 7, rows, [False, True, True, True, True, True, False],
        note="The largest SD of the group, scaled together, with every other source at its "
             "current SD (Monte Carlo on the study's draws with a 2-SE margin, verified on "
             "fresh draws). Where none suffices, the other sources that block it, largest "
             "first-order contribution first, each set to its floor (0 without one) in "
             "turn until the spec can be met."))


def _probability_figure(page, r) -> None:
    c = r.curves
    marks = {s.label: {tuple(k.sources): k for k in s.conditional} for s in r.specs}
    required = [sp["probability"] for sp in c.specs]
    shared = ("dark grey where several specs require the same probability; "
              if len(set(required)) < len(required) else "")
    page.figure(
        "tolerance_probability", lambda: F.probability_figure(c, marks),
        f"P(spec) against the SD of each source (as a multiple of its current SD; its "
        f"current SD and unit in the panel title), the other sources held at their current "
        f"SDs, one colour per spec, with the spec's probability as a dashed line of the "
        f"same colour ({shared}grey band: below the source's floor); Monte Carlo, "
        f"{c.samples:,} "
        f"samples at each of the {len(c.scales)} SDs of every source (the same draws "
        "throughout, so every curve passes through the current budget's P at 1, the "
        "dotted line). Where a curve stays below its dashed line even at 0, no SD of that "
        "source alone is enough: other sources block it. Circles: the conditional "
        "tolerances of single sources." + flat_caption(c),
        alt="P(spec) against the SD of each source")


def unallocated_caption(specs) -> str:
    """The caption's sentence naming the sources ``allocation_figure`` leaves out."""
    none = F.unallocated_sources(specs)
    left = [s.label for s in specs if not s.feasible]
    return ((f" Not drawn: {', '.join(none)}: the linear model sees no effect of "
             f"{'it' if len(none) == 1 else 'them'} on the specs drawn, so that any SD meets "
             "them to first order (not allocated)." if none else "")
            + (" Not shown, as no allocation meets it with the floors stated: "
               + "; ".join(left) + "." if left else ""))


def flat_caption(curves) -> str:
    """The caption's sentence naming the sources ``probability_figure`` leaves out."""
    flat = F.flat_sources(curves)
    if not flat or len(flat) == len(curves.current_sd):
        return ""
    return (f" Not drawn: the {len(flat)} sources whose P(spec) moves by less than "
            f"{100 * F.FLAT_P:g} percentage point at every SD from 0 to "
            f"{max(curves.scales):g} x the current one: {', '.join(flat)}.")


def report(page, study, r) -> None:
    page.section("Tolerance allocation", "tolerance")
    page.bullets(r.headline)
    page.para(MEASURES)
    _probability_figure(page, r)
    page.figure(
        "tolerance_allocation", lambda: F.allocation_figure(r.specs),
        "Allocation of the error budget: for each source, its current SD divided by the SD "
        "allocated to it so that all sources together meet the spec (one colour per spec, "
        "as in the figure above); beyond the line at 1 the source must improve by that "
        "factor, below it the source has margin; hatched: held at its floor. Verified by "
        f"Monte Carlo ({r.specs[0].verification.samples:,} fresh samples per spec)."
        + unallocated_caption(r.specs),
        alt="allocation factors per source")
    for s in r.specs:
        page.heading(f"Spec: {s.label}", 3)
        page.para(_spec_text(s))
        for c in s.conditional:
            page.para(c.answer)
        _allocation_table(page, s)
        _single_table(page, s)
        _conditional_table(page, s)
