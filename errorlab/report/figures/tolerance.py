"""Tolerance figures: P(spec) against each source's SD (the others held), and the
allocation. One colour per spec throughout (``spec_colour``)."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Patch

from .style import (
    BLACK,
    BLUE,
    GREEN,
    ORANGE,
    PURPLE,
    SKY,
    YELLOW,
    axes_for,
    finite_or_none,
    legend_below,
    legend_from,
    new_figure,
    plain_log_ticks,
    styled,
)

SPEC_COLOURS = (BLUE, ORANGE, GREEN, PURPLE, SKY, "#999999", BLACK, YELLOW)
SHARED_LINE = "0.25"  # the required probability that several specs share


def spec_colour(k: int) -> str:
    """The colour of the k-th spec, the same in every tolerance figure."""
    return SPEC_COLOURS[k % len(SPEC_COLOURS)]


@styled
def plot_probability(curves, source: str, *, marks=None, ax: Axes | None = None) -> Axes:
    """P(spec) against the SD of ``source`` (as a multiple of its current SD), the
    others held, one line per spec with its probability as a dashed line of the same
    colour (dark grey, drawn once, where several specs require the same probability).

    curves: ``ProbabilityCurves`` (scales, current_sd, unit, floor, specs [{label,
    probability}], probability {spec: {source: [P per scale]}}); marks: {spec label:
    Conditional} of this source alone (drawn as circles where a tolerance exists).
    """
    ax = axes_for(ax, 2.2)
    x = np.asarray(curves.scales, dtype=float)
    # a probability that several specs require is one line, not coinciding coloured ones
    sharing = Counter(sp["probability"] for sp in curves.specs)
    drawn = set()
    for k, sp in enumerate(curves.specs):
        colour = spec_colour(k)
        ax.plot(x, curves.probability[sp["label"]][source], color=colour, marker="o", ms=2.0,
                lw=1.0, label=sp["label"])
        if sp["probability"] not in drawn:
            ax.axhline(sp["probability"], lw=0.7, ls="--",
                       color=colour if sharing[sp["probability"]] == 1 else SHARED_LINE)
            drawn.add(sp["probability"])
        m = (marks or {}).get(sp["label"])
        if m is not None and m.feasible and np.isfinite(m.scale) and m.scale <= x.max():
            ax.plot([m.scale], [sp["probability"]], marker="o", ms=4, mfc="white",
                    mec=colour, mew=1.0, ls="none", zorder=5)
    ax.axvline(1.0, color="0.4", lw=0.6, ls=":")
    floor = finite_or_none(curves.floor.get(source)) or 0.0
    cur = curves.current_sd[source]
    if floor > 0:
        ax.axvspan(0.0, floor / cur, color="0.85", lw=0, zorder=0)
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlim(0.0, x.max())
    ax.set_title(f"{source}\n(current SD {cur:.3g} {curves.unit.get(source, '')})", loc="left",
                 fontsize=6.5)
    ax.set_xlabel("SD / current SD")
    ax.set_ylabel("P(spec)")
    return ax


FLAT_P = 0.01  # a P(spec) curve that moves less than this is not drawn (listed instead)


def flat_sources(curves, min_change: float = FLAT_P) -> list:
    """The sources whose P(spec) moves by less than ``min_change`` (absolute) from its
    value at the current budget, for every spec and every SD of the curves: changing
    them alone does not move P(spec) visibly, so ``probability_figure`` names them
    instead of drawing a flat panel each."""
    def change(s):
        return max(float(np.max(np.abs(np.asarray(per[s]) - per[s][list(curves.scales)
                                                                        .index(1.0)])))
                   for per in curves.probability.values())

    return [s for s in curves.current_sd if change(s) < min_change]


@styled
def probability_figure(curves, marks=None, ncol: int = 4,
                       min_change: float = FLAT_P) -> Figure:
    """plot_probability for every source whose curve moves (``flat_sources``; a grid of
    panels sharing the P axis), the sources ordered by how much P(spec) falls between 0
    and 3 x their current SD; the specs' legend on top. marks: {spec label: {(source,):
    Conditional}}."""
    first = curves.specs[0]["label"]

    def drop(s):
        p = curves.probability[first][s]
        return p[0] - p[-1]

    flat = set(flat_sources(curves, min_change))
    sources = sorted([s for s in curves.current_sd if s not in flat]
                     or list(curves.current_sd), key=lambda s: -drop(s))
    nrow = int(np.ceil(len(sources) / ncol))
    fig = new_figure(6.8, 0.5 + 1.45 * nrow)
    axs = np.atleast_1d(fig.subplots(nrow, ncol, sharey=True, squeeze=False)).ravel()
    for ax, s in zip(axs, sources, strict=False):
        m = {label: per.get((s,)) for label, per in (marks or {}).items()}
        plot_probability(curves, s, marks=m, ax=ax)
    for i, ax in enumerate(axs):
        if i >= len(sources):
            ax.set_axis_off()
        elif i % ncol:
            ax.set_ylabel("")
        if i < len(sources) and i < len(sources) - ncol:
            ax.set_xlabel("")
    legend_from(fig, axs[:1], ncol=1)
    return fig


def allocation_factor(a) -> float | None:
    """Current SD / allocated SD of an ``Allocated`` (None: the source is not allocated,
    its allocated SD unbounded because the linear model sees no effect of it)."""
    alloc = finite_or_none(a.mc_sd) or finite_or_none(a.linear_sd)
    if alloc is None:
        return None
    f = finite_or_none(a.factor)
    if not f:
        cur = finite_or_none(a.current_sd)
        f = cur / alloc if cur else None
    return f


def unallocated_sources(specs: Sequence) -> list:
    """The sources no spec allocates (``allocation_factor`` None in every spec that can
    be met): ``allocation_figure`` leaves them out."""
    shown = [s for s in specs if getattr(s, "feasible", True)]
    names = list(dict.fromkeys(nm for s in shown for nm in s.allocation))
    return [nm for nm in names if all(allocation_factor(s.allocation[nm]) is None
                                      for s in shown if nm in s.allocation)]


@styled
def plot_allocation(specs: Sequence, *, colours: Sequence | None = None,
                    ax: Axes | None = None) -> Axes:
    """Factor current SD / allocated SD per source for each spec (log scale, one bar
    per spec and source); beyond the line at 1 the source must be made more precise.

    specs: [SpecResult] (label, allocation {source: Allocated (current_sd, mc_sd,
    linear_sd, factor, ...)}).
    """
    sources = list(dict.fromkeys(s for sp in specs for s in sp.allocation))
    factor = allocation_factor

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
        # Bars grow from the line at 1: right of it the source must improve by the factor.
        v = np.where(np.isfinite(vals) & (vals > 0), vals, 1.0)
        colour = colours[k] if colours is not None else spec_colour(k)
        bars = ax.barh(y + off, v - 1.0, height=h * 0.9, left=1.0, color=colour,
                       label=sp.label)
        for bar, s in zip(bars, sources, strict=True):
            if s in alloc and getattr(alloc[s], "at_floor", False):
                bar.set_hatch("////")
                bar.set_edgecolor("white")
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
    # (in grey: the colours mean the specs, as in the P(spec) figure)
    ax.text(1.0, 1.0, "  must improve →", transform=ax.get_xaxis_transform(), ha="left",
            va="bottom", fontsize=7, color="0.25")
    ax.text(1.0, 1.0, "← has margin  ", transform=ax.get_xaxis_transform(), ha="right",
            va="bottom", fontsize=7, color="0.25")
    handles = [Patch(color=colours[k] if colours is not None else spec_colour(k),
                     label=sp.label) for k, sp in enumerate(specs)]
    if any(getattr(a, "at_floor", False) for sp in specs for a in sp.allocation.values()):
        handles.append(Patch(facecolor="0.6", edgecolor="white", hatch="////",
                             label="held at its floor"))
    ax.legend(handles=handles, **legend_below(ax, 0.32))
    return ax


@styled
def allocation_figure(specs: Sequence) -> Figure:
    """plot_allocation at full width; specs no allocation can meet (``feasible`` False)
    and sources no spec allocates (``unallocated_sources``) are left out (the report's
    caption names them)."""
    shown = [s for s in specs if getattr(s, "feasible", True)]
    # sources no spec allocates get no empty row (the caption names them)
    none = set(unallocated_sources(specs))
    shown = [s._replace(allocation={k: v for k, v in s.allocation.items() if k not in none})
             for s in shown]
    n = len({nm for s in shown for nm in s.allocation})
    fig = new_figure(6.8, 1.0 + 0.12 * max(len(shown), 1) * max(n, 2) + 0.18 * len(specs))
    ax = fig.add_subplot()
    plot_allocation(shown, ax=ax, colours=[spec_colour(k) for k, s in enumerate(specs)
                                           if getattr(s, "feasible", True)])
    return fig
