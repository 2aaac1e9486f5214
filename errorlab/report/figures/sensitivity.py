"""Sensitivity charts: linearised SD contributions (tornado) and Sobol' indices."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ...outputs import MAIN
from .style import (
    BLUE,
    COLUMN_WIDTH_IN,
    NOISE,
    ORANGE,
    PURPLE,
    SKY,
    VERMILLION,
    axes_for,
    legend_from,
    new_figure,
    output_label,
    output_unit,
    styled,
)


@styled
def plot_tornado(contributions: Mapping[str, float], *, output: str, top: int = 10,
                 total: float | None = None, ax: Axes | None = None) -> Axes:
    """Horizontal bars of |J| sigma per source (largest on top) for one output.

    contributions {source: sd contribution in the output's unit}; total: the output's
    linearised SD, quoted in the panel.
    """
    items = sorted(((k, float(v)) for k, v in contributions.items()
                    if v is not None and float(v) > 0), key=lambda kv: -kv[1])
    if items:  # below 1e-9 of the largest is floating-point noise, not a sensitivity
        items = [kv for kv in items if kv[1] > NOISE * items[0][1]]
    shown = items[:top]
    ax = axes_for(ax, 0.45 + 0.14 * max(len(shown), 2))
    unit = output_unit(output)
    if not shown:
        ax.text(0.5, 0.5, "no source acts on this output", transform=ax.transAxes,
                ha="center", va="center", color="0.3")
        ax.set_yticks([])
    else:
        y = np.arange(len(shown))[::-1]
        vals = [v for _, v in shown]
        ax.barh(y, vals, height=0.7, color=BLUE)
        ax.set_yticks(y, [k for k, _ in shown])
        vmax = max(vals)
        for yi, v in zip(y, vals, strict=True):
            ax.text(v + 0.01 * vmax, yi, f"{v:.2g}", va="center", ha="left", fontsize=7)
        ax.set_xlim(0, 1.18 * vmax)
        ax.set_ylim(-0.6, len(shown) - 0.4)
    note = []
    if total is not None:
        note.append(f"linear SD {total:.3g} {unit}")
    if len(items) > len(shown):
        note.append(f"{len(items) - len(shown)} smaller not shown")
    # The note sits on its own line under the title (the left title's second line is
    # empty), so the two never overlap however long the source names are.
    ax.set_title(output_label(output, unit=False) + ("\n" if note else ""), loc="left")
    if note:
        ax.set_title("; ".join(note), loc="right", fontsize=7, color="0.3")
    ax.set_xlabel(f"SD contribution |J|σ ({unit})")
    ax.xaxis.set_major_locator(MaxNLocator(5))
    return ax


@styled
def tornado_figure(outputs: Mapping, names: Sequence[str] = MAIN, top: int = 10) -> Figure:
    """plot_tornado stacked for the θ2, θ4, Z and tip errors. outputs: {name: stats with
    ``sensitivities`` {source: Sensitivity} (sd_contribution: the RMS over targets) and
    ``linear`` (its sd is quoted)}."""
    data = []
    for name in names:
        o = outputs[name]
        c = {k: v.sd_contribution for k, v in (o.sensitivities or {}).items()}
        vals = [float(v) for v in c.values() if v]
        n = sum(1 for v in vals if v > NOISE * max(vals)) if vals else 0
        total = o.linear.sd if o.linear is not None else None
        data.append((name, c, total, min(max(n, 1), top)))
    heights = [0.62 + 0.13 * n for *_, n in data]
    fig = new_figure(COLUMN_WIDTH_IN, sum(heights) + 0.1)
    axs = fig.subplots(len(data), 1, height_ratios=heights)
    for ax, (name, c, total, _) in zip(np.atleast_1d(axs), data, strict=True):
        plot_tornado(c, output=name, total=total, top=top, ax=ax)
    return fig


def select_sobol_sources(indices: Mapping[str, Mapping], min_total: float = 0.005,
                         top: int = 10) -> tuple[list[str], int]:
    """Sources with total index > min_total, largest first, at most ``top`` (the top
    ``top`` if none passes); returns (names, number left out)."""
    def total(s):
        v = indices[s].total
        return v if v is not None and np.isfinite(v) else 0.0

    ranked = sorted(indices, key=lambda s: -total(s))
    keep = [s for s in ranked if total(s) > min_total][:top]
    if not keep:
        keep = ranked[:top]
    return keep, len(ranked) - len(keep)


@styled
def plot_sobol(indices: Mapping[str, Mapping], *, output: str, min_total: float = 0.005,
               top: int = 10, title: str | None = None, ax: Axes | None = None) -> Axes:
    """First-order and total Sobol' indices with their bootstrap intervals, one pair of
    bars per source (sources as in select_sobol_sources).

    indices: {source: SobolIndex (first, first_ci [lo, hi], total, total_ci)}.
    """
    keep, left = select_sobol_sources(indices, min_total, top)
    ax = axes_for(ax, 0.5 + 0.2 * max(len(keep), 2))
    y = np.arange(len(keep))[::-1].astype(float)
    h = 0.38
    hi_all = 1.0
    lo_all = 0.0
    for off, key, colour, label in ((h / 2, "first", SKY, "first-order index"),
                                    (-h / 2, "total", BLUE, "total index")):
        vals = np.array([getattr(indices[s], key) for s in keep], dtype=float)
        vals = np.nan_to_num(vals)
        ci = np.array([[np.nan if v is None else v for v in getattr(indices[s], f"{key}_ci")]
                       for s in keep], dtype=float).reshape(-1, 2)
        err = np.vstack([np.clip(vals - ci[:, 0], 0, None), np.clip(ci[:, 1] - vals, 0, None)])
        err = np.nan_to_num(err)
        ax.barh(y + off, vals, height=h, color=colour, label=label,
                xerr=err if len(keep) else None,
                error_kw={"elinewidth": 0.7, "capsize": 1.5, "ecolor": "0.2"})
        if len(keep):
            hi_all = max(hi_all, float(np.nanmax(vals + err[1])))
            lo_all = min(lo_all, float(np.nanmin(vals - err[0])))
    ax.set_yticks(y, keep)
    ax.set_xlim(min(-0.05, lo_all - 0.02), max(1.05, hi_all + 0.02))
    ax.axvline(0, color="0.5", lw=0.5)
    ax.set_xlabel("Sobol' index (fraction of variance)")
    ax.set_title((title or output_label(output, unit=False)) + ("\n" if left else ""),
                 loc="left")
    if left:
        ax.set_title(f"{left} more with total ≤ {min_total:g}", loc="right", fontsize=7,
                     color="0.3")
    if len(keep):
        ax.set_ylim(-0.6, len(keep) - 0.4)
    return ax


@styled
def sobol_figure(indices: Mapping[str, Mapping], names: Sequence[str] | None = None,
                 min_total: float = 0.005, top: int = 10, ncol: int = 1,
                 titles: Mapping[str, str] | None = None) -> Figure:
    """plot_sobol for each output in ``names``, in ``ncol`` columns (full width for
    more than one), with one legend."""
    names = [n for n in (names or indices) if n in indices]
    counts = [max(len(select_sobol_sources(indices[n], min_total, top)[0]), 1) for n in names]
    ncol = max(1, min(ncol, len(names)))
    nrow = int(np.ceil(len(names) / ncol))
    heights = [0.55 + 0.2 * max(counts[r * ncol:(r + 1) * ncol]) for r in range(nrow)]
    fig = new_figure(COLUMN_WIDTH_IN if ncol == 1 else 6.8, sum(heights) + 0.3)
    axs = np.atleast_1d(fig.subplots(nrow, ncol, height_ratios=heights, squeeze=False)).ravel()
    for ax, n in zip(axs, names, strict=False):
        plot_sobol(indices[n], output=n, min_total=min_total, top=top,
                   title=(titles or {}).get(n), ax=ax)
    for ax in axs[len(names):]:
        ax.set_axis_off()
    legend_from(fig, axs[:1], ncol=2)
    return fig


def _share_bars(budget, top: int) -> list:
    """(label, share, colour) of a VarianceBudget: the largest sources, the rest as one
    bar, the cross terms, the nominal offset and the Monte Carlo residue."""
    items = sorted(budget.sources.items(), key=lambda kv: -kv[1])
    bars = [(k, v, BLUE) for k, v in items[:top]]
    rest = items[top:]
    if rest:
        bars.append((f"{len(rest)} other source{'s' if len(rest) > 1 else ''}",
                     sum(v for _, v in rest), SKY))
    if abs(budget.correlation) > 1e-3:
        bars.append(("correlation (cross terms)", budget.correlation, PURPLE))
    if abs(budget.nominal) > 1e-3:
        bars.append(("nominal offset²", budget.nominal, "0.5"))
    if budget.residue is not None:
        bars.append(("nonlinearity, interactions (MC − linear)", budget.residue, ORANGE))
    return bars


@styled
def plot_variance_shares(budget, *, top: int = 8, measured_sd: float | None = None,
                         ax: Axes | None = None) -> Axes:
    """Horizontal bars that add up to 100 %: each source's first-order share of an
    output's Monte Carlo variance (mean square for a norm), the cross terms, and the
    residue Monte Carlo minus linear. ``measured_sd``: a measured SD drawn as the
    reference line measured SD² / model variance (an arrow when it is off the scale).

    budget: ``analyses.common.VarianceBudget``.
    """
    bars = _share_bars(budget, top)
    ax = axes_for(ax, 0.5 + 0.14 * max(len(bars), 2))
    y = np.arange(len(bars))[::-1]
    vals = np.array([100.0 * v for _, v, _ in bars])
    ax.barh(y, vals, height=0.7, color=[c for *_, c in bars])
    ax.set_yticks(y, [lab for lab, *_ in bars])
    hi = max(100.0, float(vals.max()) if vals.size else 100.0)
    lo = min(0.0, float(vals.min()) if vals.size else 0.0)
    for yi, v in zip(y, vals, strict=True):
        # a negative share is labelled right of zero too: left of it sits the bar's name
        ax.text(max(v, 0.0) + 0.01 * hi, yi, f"{v:.2g} %", va="center", ha="left",
                fontsize=6.5)
    unit = output_unit(budget.output)
    root = np.sqrt(budget.total)
    what = "root mean square" if budget.quantity == "mean square" else "SD"
    src = "Monte Carlo" if budget.monte_carlo else "linear"
    title = f"{src} {what} {root:.3g} {unit}"
    right = 1.22 * hi
    if measured_sd is not None and budget.total > 0:
        ratio = 100.0 * measured_sd**2 / budget.total
        title += f"; measured SD {measured_sd:.3g} {unit}"
        if ratio <= 4 * hi:
            right = max(right, 1.12 * ratio)
            ax.axvline(ratio, color=VERMILLION, lw=0.9, ls="--")
            # along the line, inside the axes: above it sits the title
            ax.text(ratio, 0.02, "measured SD² ", color=VERMILLION, fontsize=6.5,
                    transform=ax.get_xaxis_transform(), ha="right", va="bottom",
                    rotation=90)
        else:
            ax.annotate(f"measured SD² = {ratio / 100:.3g} × this total →",
                        xy=(1.0, 1.0), xycoords="axes fraction", ha="right", va="bottom",
                        fontsize=6.5, color=VERMILLION)
    ax.axvline(100.0, color="0.3", lw=0.7)
    ax.axvline(0.0, color="0.5", lw=0.5)
    ax.set_xlim(lo * 1.25 if lo < 0 else 0.0, right)
    ax.set_ylim(-0.6, len(bars) - 0.4)
    ax.set_title(output_label(budget.output, unit=False) + "\n", loc="left")
    ax.set_title(title, loc="right", fontsize=6.5, color="0.3")
    ax.set_xlabel(f"share of the {src} {budget.quantity} (%)")
    # few ticks: the panels are narrow and the labels ran together at 6
    ax.xaxis.set_major_locator(MaxNLocator(4, steps=[1, 2, 2.5, 5, 10]))
    return ax


@styled
def variance_figure(budgets: Sequence, measured: Mapping | None = None,
                    top: int = 8) -> Figure:
    """plot_variance_shares for each output, in two columns at full width. measured:
    {output: measured SD} (a seed experiment's), drawn as reference lines."""
    n = len(budgets)
    counts = [len(_share_bars(b, top)) for b in budgets]
    ncol = 2 if n > 1 else 1
    nrow = int(np.ceil(n / ncol))
    heights = [0.62 + 0.14 * max(counts[r * ncol:(r + 1) * ncol]) for r in range(nrow)]
    fig = new_figure(6.8 if ncol == 2 else COLUMN_WIDTH_IN, sum(heights) + 0.1)
    axs = np.atleast_1d(fig.subplots(nrow, ncol, height_ratios=heights, squeeze=False)).ravel()
    for ax, b in zip(axs, budgets, strict=False):
        plot_variance_shares(b, top=top, measured_sd=(measured or {}).get(b.output), ax=ax)
    for ax in axs[n:]:
        ax.set_axis_off()
    return fig
