"""Tolerance figures: allowed SD of each source against the limit, and the allocation."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.patches import Patch

from .style import (
    BLACK,
    BLUE,
    CYCLE,
    LINESTYLES,
    MARKERS,
    VERMILLION,
    axes_for,
    finite_or_none,
    legend_below,
    output_label,
    output_unit,
    plain_log_ticks,
    styled,
)


@styled
def plot_tolerance_curves(curves, current_sd: Mapping[str, float], *,
                          ax: Axes | None = None) -> Axes:
    """Allowed SD of each source (alone) vs the spec limit, normalised by the source's
    current SD, so that sources of different units share one axis and the line at 1
    reads directly: below it the source must be made more precise than it is now.

    curves: ``ToleranceCurves`` (outputs, probability, limits, sources {source: [allowed
    sd per limit]}, unit); current_sd {source: current SD}. Sources
    without a current SD, or whose allowed SD is unbounded at every limit, are left out.
    """
    ax = axes_for(ax, 4.0)
    limits = np.asarray(curves.limits, dtype=float)
    ratios = {}
    for i, (s, vals) in enumerate(curves.sources.items()):
        cur = finite_or_none(current_sd.get(s))
        if not cur or cur <= 0:
            continue
        allowed = [finite_or_none(v) for v in vals]
        r = np.array([np.nan if v is None else v for v in allowed]) / cur
        if np.any(np.isfinite(r) & (r > 0)):
            ratios[s] = (i, r)
    order = sorted(ratios, key=lambda s: np.nanmin(ratios[s][1]))
    for j, s in enumerate(order):
        _, r = ratios[s]
        ok = np.isfinite(r) & (r > 0)
        ax.plot(limits[ok], r[ok], color=CYCLE[j % len(CYCLE)],
                ls=LINESTYLES[(j // len(CYCLE)) % len(LINESTYLES)],
                marker=MARKERS[j % len(MARKERS)], ms=2.5, label=s)
    ax.axhline(1.0, color="0.3", lw=0.8, ls="--", label="allowed = current SD")
    vals = np.concatenate([r[np.isfinite(r) & (r > 0)] for _, r in ratios.values()]) \
        if ratios else np.array([1.0])
    if vals.max() / max(vals.min(), 1e-300) > 10:
        ax.set_yscale("log")
        plain_log_ticks(ax.yaxis, min(vals.min(), 1.0), max(vals.max(), 1.0))
    if limits.size > 1 and limits.min() > 0 and limits.max() / limits.min() > 4:
        ax.set_xscale("log")
        plain_log_ticks(ax.xaxis, limits.min(), limits.max())
    parts = list(curves.outputs)
    names = " and ".join(f"|{output_label(o, unit=False)}|" for o in parts)
    unit = "/".join(dict.fromkeys(output_unit(o) for o in parts))
    ax.set_xlabel(f"spec limit on {names} ({unit})")
    ax.set_ylabel("allowed SD / current SD")
    ax.set_title(f"each source alone, P(within limit) ≥ {curves.probability:g}", loc="left")
    if order:
        ax.legend(**legend_below(ax, 0.36), ncol=2, handlelength=2.4, columnspacing=1.0)
    return ax


@styled
def plot_allocation(specs: Sequence, *, ax: Axes | None = None) -> Axes:
    """Factor current SD / allocated SD per source for each spec (log scale, one bar
    per spec and source); beyond the line at 1 the source must be made more precise.

    specs: [SpecResult] (label, allocation {source: Allocated (current_sd, mc_sd,
    linear_sd, factor, ...)}).
    """
    sources = list(dict.fromkeys(s for sp in specs for s in sp.allocation))

    def factor(a):
        f = finite_or_none(a.factor)
        if f is None:
            cur = finite_or_none(a.current_sd)
            alloc = finite_or_none(a.mc_sd) or finite_or_none(a.linear_sd)
            f = cur / alloc if cur and alloc else None
        return f

    worst = {s: max([factor(sp.allocation[s]) or 0.0 for sp in specs
                     if s in sp.allocation] or [0.0]) for s in sources}
    sources.sort(key=lambda s: -worst[s])
    n_spec = max(len(specs), 1)
    ax = axes_for(ax, 0.6 + 0.12 * n_spec * max(len(sources), 2))
    y = np.arange(len(sources))[::-1].astype(float)
    h = 0.8 / n_spec
    vals_all = []
    for k, sp in enumerate(specs):
        alloc = sp.allocation
        vals = np.array([factor(alloc[s]) if s in alloc and factor(alloc[s]) else np.nan
                         for s in sources], dtype=float)
        vals_all.extend(v for v in vals if np.isfinite(v) and v > 0)
        off = (n_spec - 1) / 2 * h - k * h
        if n_spec == 1:
            colours = [VERMILLION if v > 1 else BLUE for v in np.nan_to_num(vals)]
        else:
            colours = CYCLE[k % len(CYCLE)]
        # Bars grow from the line at 1: right of it the source must improve by the factor.
        v = np.where(np.isfinite(vals) & (vals > 0), vals, 1.0)
        ax.barh(y + off, v - 1.0, height=h * 0.9, left=1.0, color=colours,
                label=sp.label)
    ax.set_xscale("log")
    if vals_all:
        lo, hi = min(vals_all + [1.0]), max(vals_all + [1.0])
        ax.set_xlim(lo / 1.6, hi * 1.6)
        plain_log_ticks(ax.xaxis, lo / 1.6, hi * 1.6)
    ax.axvline(1.0, color=BLACK, lw=0.9)
    ax.set_yticks(y, sources)
    if len(sources):
        ax.set_ylim(-0.6, len(sources) - 0.4)
    ax.set_xlabel("current SD / allocated SD")
    ax.text(1.0, 1.0, "  must improve →", transform=ax.get_xaxis_transform(), ha="left",
            va="bottom", fontsize=7, color=VERMILLION)
    ax.text(1.0, 1.0, "← has margin  ", transform=ax.get_xaxis_transform(), ha="right",
            va="bottom", fontsize=7, color=BLUE)
    below = legend_below(ax, 0.32)
    if n_spec > 1:
        ax.legend(**below)
    else:
        ax.legend(handles=[Patch(color=VERMILLION, label="must improve (> 1)"),
                           Patch(color=BLUE, label="meets now (≤ 1)")], **below)
    return ax
