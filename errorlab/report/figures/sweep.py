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
    fsub = fits[fits["source"] == source] if fits is not None else None
    targets = list(dict.fromkeys(sub["target"]))
    x_all = sub["value"].to_numpy(dtype=float)
    xs = np.linspace(x_all.min(), x_all.max(), 2) if x_all.size else np.zeros(2)
    for j, t in enumerate(targets):
        g = sub[sub["target"] == t].sort_values("value")
        for out in outputs:
            c = JOINT_COLOUR.get(out, CYCLE[j % len(CYCLE)])
            ax.plot(g["value"], g[out], ls="none", marker=MARKERS[j % len(MARKERS)], ms=2.2,
                    mfc="none", mew=0.6, color=c)
            f = None
            if fsub is not None:
                f = fsub[(fsub["target"] == t) & (fsub["output"] == out)]
            if f is not None and len(f):
                ax.plot(xs, f["slope"].iloc[0] * xs + f["intercept"].iloc[0], color=c,
                        ls=LINESTYLES[j % len(LINESTYLES)], lw=0.9)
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


@styled
def sweep_figure(table, fits, sources: Sequence[str] | None = None,
                 outputs: Sequence[str] = ANGLES) -> Figure:
    """One plot_sweep panel per source in a 2-column grid; the legend (joints by
    colour, targets by line style) fills the free cell or sits below."""
    sources = list(sources or dict.fromkeys(table["source"]))
    n = len(sources)
    ncol = 2 if n > 1 else 1
    nrow = math.ceil((n + 1) / ncol) if ncol > 1 else 1
    fig = new_figure(COLUMN_WIDTH_IN, 0.3 + 1.45 * nrow)
    axs = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    for ax, s in zip(axs, sources, strict=False):
        plot_sweep(table, fits, s, outputs=outputs, ax=ax)
    for i, ax in enumerate(axs):
        if i % ncol and i < n:
            ax.set_ylabel("")
    free = axs[n:]
    for ax in free:
        ax.set_axis_off()
    handles = sweep_legend_handles(table, outputs)
    if len(free):
        free[0].legend(handles=handles, loc="center", handlelength=2.6, borderaxespad=0)
    else:
        fig.legend(handles=handles, loc="outside lower center", ncol=3, handlelength=2.6)
    return fig
