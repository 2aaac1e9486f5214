"""One-at-a-time sweeps (the seed's Fig. errorsourse): input error against joint error."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from .style import (
    BLACK,
    BLUE,
    COLUMN_WIDTH_IN,
    CYCLE,
    FLAT,
    GREEN,
    LINESTYLES,
    MARKERS,
    VERMILLION,
    axes_for,
    legend_from,
    new_figure,
    output_unit,
    seed_number,
    source_label,
    source_unit,
    styled,
)

JOINT_COLOUR = {"theta2_error_deg": BLUE, "theta4_error_deg": VERMILLION,
                "depth_error_mm": GREEN}
JOINT_SEED_NAME = {"theta2_error_deg": "t2 (θ₂)", "theta4_error_deg": "t4 (θ₄)",
                   "depth_error_mm": "Z"}
ANGLES = ("theta2_error_deg", "theta4_error_deg")


def _target_label(theta, phi) -> str:
    return f"({theta:g}°, {phi:g}°)"


@styled
def plot_sweep(table, fits, source: str, *, outputs: Sequence[str] = ANGLES,
               ax: Axes | None = None) -> Axes:
    """Input error vs joint error for one swept source: the computed points and the
    least-squares lines, one colour per joint (t2, t4 as the seed labels them, or Z)
    and one line style per target.

    table: the long sweep table (source, value, target, theta_deg, phi_deg, outputs...);
    fits: the fit table (source, target, output, slope, intercept, ...).
    """
    ax = axes_for(ax, 2.0)
    sub = table[table["source"] == source]
    targets = list(dict.fromkeys(sub["target"]))
    by_target = dict(tuple(sub.groupby("target", sort=False)))  # one pass, not one per target
    lines = {}  # (target, output) -> (slope, intercept) of its first fit row
    if fits is not None:
        fsub = fits[fits["source"] == source]
        for t, o, slope, icpt in zip(fsub["target"], fsub["output"], fsub["slope"],
                                     fsub["intercept"], strict=True):
            lines.setdefault((t, o), (slope, icpt))
    x_all = sub["value"].to_numpy(dtype=float)
    xs = np.linspace(x_all.min(), x_all.max(), 2) if x_all.size else np.zeros(2)
    for j, t in enumerate(targets):
        g = by_target[t].sort_values("value")
        for out in outputs:
            c = JOINT_COLOUR.get(out, CYCLE[j % len(CYCLE)])
            ax.plot(g["value"], g[out], ls="none", marker=MARKERS[j % len(MARKERS)], ms=2.2,
                    mfc="none", mew=0.6, color=c)
            if (t, out) in lines:
                slope, icpt = lines[(t, out)]
                ax.plot(xs, slope * xs + icpt, color=c, ls=LINESTYLES[j % len(LINESTYLES)],
                        lw=0.9)
    ax.axhline(0, color="0.8", lw=0.5, zorder=0)
    ys = sub[list(outputs)].to_numpy(dtype=float) if len(sub) else np.zeros(1)
    if np.nanmax(np.abs(ys)) < FLAT:  # rounding noise only: do not magnify it
        ax.set_ylim(-1, 1)
        ax.text(0.5, 0.8, "no effect (|error| < 1e-9)", transform=ax.transAxes,
                ha="center", va="center", fontsize=7, color="0.3")
    ax.set_title(source_label(source, seed_number(source)), loc="left")
    ax.set_xlabel(f"input error ({source_unit(source)})")
    units = {output_unit(o) for o in outputs}
    what = "joint error" if set(outputs) <= set(ANGLES) else (
        "Z error" if tuple(outputs) == ("depth_error_mm",) else "error")
    ax.set_ylabel(f"{what} ({'/'.join(sorted(units))})")
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.yaxis.set_major_locator(MaxNLocator(5))
    return ax


def sweep_legend_handles(table, outputs: Sequence[str]):
    handles = [Line2D([], [], color=JOINT_COLOUR.get(o, BLACK), lw=1.2,
                      label=JOINT_SEED_NAME.get(o, o)) for o in outputs]
    tg = table.drop_duplicates("target")[["target", "theta_deg", "phi_deg"]]
    for j, (_, r) in enumerate(tg.iterrows()):
        handles.append(Line2D([], [], color="0.2", ls=LINESTYLES[j % len(LINESTYLES)],
                              marker=MARKERS[j % len(MARKERS)], ms=2.5, mfc="none",
                              label="target " + _target_label(r["theta_deg"], r["phi_deg"])))
    return handles


def _by_unit(sources) -> list:
    """Sources grouped by input unit (deg, mm, %), each group in the given order."""
    units = list(dict.fromkeys(source_unit(s) for s in sources))
    return [s for u in units for s in sources if source_unit(s) == u]


@styled
def sweep_figure(table, fits, sources: Sequence[str] | None = None,
                 outputs: Sequence[str] = ANGLES, ncol: int = 4) -> Figure:
    """One plot_sweep panel per source at full width, grouped by the input's unit; panels
    of one input unit share their y axis (their slopes compare by eye: the seed's
    finding 5 is about relative slopes). The legend (joints by colour, targets by line
    style) fills the free cells or sits below."""
    sources = _by_unit(list(sources or dict.fromkeys(table["source"])))
    n = len(sources)
    ncol = max(1, min(ncol, n + 1))
    nrow = math.ceil((n + 1) / ncol)
    fig = new_figure(6.8 if ncol > 2 else COLUMN_WIDTH_IN, 0.35 + 1.5 * nrow)
    axs = np.atleast_1d(fig.subplots(nrow, ncol, squeeze=False)).ravel()
    first = {}
    for ax, s in zip(axs, sources, strict=False):
        u = source_unit(s)
        if u in first:
            ax.sharey(first[u])
        else:
            first[u] = ax
        plot_sweep(table, fits, s, outputs=outputs, ax=ax)
    for i, ax in enumerate(axs[:n]):
        if i % ncol:
            ax.set_ylabel("")
    free = axs[n:]
    for ax in free:
        ax.set_axis_off()
    handles = sweep_legend_handles(table, outputs)
    if len(free):
        free[0].legend(handles=handles, loc="upper left", handlelength=2.6, borderaxespad=0)
    else:
        fig.legend(handles=handles, loc="outside lower center", ncol=3, handlelength=2.6)
    return fig


@styled
def plot_visible_sweep(table, source: str, *, ax: Axes | None = None) -> Axes:
    """The visible-area centre's error (a distance, so V-shaped) against a swept source,
    one line style per target."""
    ax = axes_for(ax, 2.0)
    sub = table[table["source"] == source]
    for j, t in enumerate(dict.fromkeys(sub["target"])):
        g = sub[sub["target"] == t].sort_values("value")
        ax.plot(g["value"], g["visible_centre_error_mm"], color=BLUE,
                ls=LINESTYLES[j % len(LINESTYLES)], marker=MARKERS[j % len(MARKERS)], ms=2.2,
                mfc="none", mew=0.6, lw=0.8)
    ax.set_title(source_label(source, seed_number(source)), loc="left")
    ax.set_xlabel(f"input error ({source_unit(source)})")
    ax.set_ylabel("visible-centre error (mm)")
    ax.set_ylim(bottom=0)
    ax.xaxis.set_major_locator(MaxNLocator(5))
    return ax


@styled
def visible_sweep_figure(table, sources: Sequence[str]) -> Figure:
    """plot_visible_sweep per source in one row (shared y axis)."""
    fig = new_figure(6.8 if len(sources) > 2 else COLUMN_WIDTH_IN, 1.9)
    axs = np.atleast_1d(fig.subplots(1, max(len(sources), 1), sharey=True, squeeze=False)).ravel()
    for ax, s in zip(axs, sources, strict=True):
        plot_visible_sweep(table, s, ax=ax)
    for ax in axs[1:]:
        ax.set_ylabel("")
    return fig


def slope_rows(fits, sources: Sequence[str], output: str) -> list:
    """(source, mean |slope|, min |slope|, max |slope|) over the targets."""
    rows = []
    for s in sources:
        v = np.abs(fits[(fits.source == s) & (fits.output == output)]["slope"].to_numpy())
        rows.append((s, float(v.mean()) if v.size else 0.0, float(v.min()) if v.size else 0.0,
                     float(v.max()) if v.size else 0.0))
    return rows


@styled
def plot_slopes(fits, sources: Sequence[str], *, outputs: Sequence[str] = ANGLES,
                ax: Axes | None = None) -> Axes:
    """|slope| per source and joint (mean over the targets; the line spans the targets'
    range), one bar per joint, for sources of one input unit."""
    ax = axes_for(ax, 0.5 + 0.22 * max(len(sources), 2))
    y = np.arange(len(sources))[::-1].astype(float)
    h = 0.8 / len(outputs)
    for k, o in enumerate(outputs):
        rows = slope_rows(fits, sources, o)
        off = (len(outputs) - 1) / 2 * h - k * h
        mean = np.array([r[1] for r in rows])
        ax.barh(y + off, mean, height=0.9 * h, color=JOINT_COLOUR.get(o, BLACK),
                label=JOINT_SEED_NAME.get(o, o))
        for yi, (_, _, lo, hi) in zip(y + off, rows, strict=True):
            if hi > lo:
                ax.plot([lo, hi], [yi, yi], color="0.15", lw=0.7)
    ax.set_yticks(y, [source_label(s, seed_number(s)) for s in sources])
    ax.set_ylim(-0.6, len(sources) - 0.4)
    ax.set_xlim(left=0)
    unit = {source_unit(s) for s in sources}
    out_unit = "/".join(sorted({output_unit(o) for o in outputs}))
    ax.set_xlabel(f"|slope| ({out_unit} per {'/'.join(sorted(unit))})")
    ax.xaxis.set_major_locator(MaxNLocator(5))
    return ax


@styled
def slopes_figure(fits, sources: Sequence[str]) -> Figure:
    """plot_slopes for the joint angles (left) and Z (right), one row per input unit
    (rows of different units do not share an axis)."""
    groups = {}
    for s in sources:
        groups.setdefault(source_unit(s), []).append(s)
    heights = [0.45 + 0.2 * len(g) for g in groups.values()]
    fig = new_figure(6.8, sum(heights) + 0.3)
    axs = np.atleast_2d(fig.subplots(len(groups), 2, height_ratios=heights, squeeze=False,
                                     width_ratios=[1.6, 1.0]))
    for row, g in zip(axs, groups.values(), strict=True):
        order = sorted(g, key=lambda s: -max(r[1] for o in ANGLES
                                             for r in slope_rows(fits, [s], o)))
        plot_slopes(fits, order, outputs=ANGLES, ax=row[0])
        plot_slopes(fits, order, outputs=("depth_error_mm",), ax=row[1])
        row[1].set_yticks(row[1].get_yticks(), [""] * len(order))
    legend_from(fig, [axs[0, 0], axs[0, 1]], ncol=3)
    return fig
