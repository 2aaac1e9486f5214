"""Convergence of the Monte Carlo mean with the number of samples, per sampler."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ...outputs import MAIN
from .style import (
    CYCLE,
    LINESTYLES,
    MARKERS,
    axes_for,
    legend_from,
    new_figure,
    output_label,
    output_unit,
    plain_log_ticks,
    styled,
)


@styled
def plot_convergence(rows: Sequence, *, output: str, ax: Axes | None = None) -> Axes:
    """Error of the mean vs the number of samples (log-log), one line per sampler, with
    an N^(-1/2) reference through the first random point. rows: ConvergenceRow
    (sampler, samples, rmse_<output>)."""
    ax = axes_for(ax, 2.2)
    key = f"rmse_{output}"
    unit = output_unit(output)
    samplers = list(dict.fromkeys(r.sampler for r in rows))
    drew = False
    ref_line = None
    for i, s in enumerate(samplers):
        pts = sorted((r.samples, getattr(r, key)) for r in rows if r.sampler == s)
        pts = [(n, v) for n, v in pts if v is not None and v > 0]
        if not pts:
            continue
        n, v = np.array(pts, dtype=float).T
        ax.plot(n, v, marker=MARKERS[i % len(MARKERS)], color=CYCLE[i % len(CYCLE)],
                ls=LINESTYLES[i % len(LINESTYLES)], label=s)
        if s == "random" or (i == 0 and "random" not in samplers):
            ref_line = (n, v[0] * np.sqrt(n[0] / n))
        drew = True
    if ref_line is not None:
        ax.plot(*ref_line, color="0.5", lw=0.8, ls=(0, (1, 1.5)), label="∝ 1/√N")
    if drew:
        ax.set_xscale("log", base=2)
        ax.set_yscale("log")
        ns = sorted({int(r.samples) for r in rows})
        ax.set_xticks(ns, [f"{n:g}" for n in ns], rotation=45)
        ax.minorticks_off()
        vals = [getattr(r, key) for r in rows if getattr(r, key) and getattr(r, key) > 0]
        if ref_line is not None:
            vals += list(ref_line[1])
        # 1, 2, 5 x 10^k as plain numbers: at least two labelled ticks on every panel
        plain_log_ticks(ax.yaxis, min(vals), max(vals))
        ax.yaxis.set_minor_locator(mpl.ticker.LogLocator(subs="auto"))
        ax.yaxis.set_minor_formatter(mpl.ticker.NullFormatter())
    else:
        ax.text(0.5, 0.5, "error of the mean is zero\n(constant output)",
                transform=ax.transAxes, ha="center", va="center", color="0.3")
    ax.set_xlabel("samples N")
    ax.set_ylabel(f"RMS error of mean ({unit})")
    ax.set_title(output_label(output, unit=False), loc="left")
    return ax


@styled
def convergence_figure(rows: Sequence, names: Sequence[str] = MAIN, repeats: int | None = None,
                       reference: str | None = None) -> Figure:
    """plot_convergence for each output in one row at full width; ``repeats`` (the
    replications behind each RMS error) and ``reference`` (what the error is measured
    against) are stated on the figure."""
    fig = new_figure(6.8, 2.3)
    axs = fig.subplots(1, len(names)).ravel()
    for ax, name in zip(axs, names, strict=False):
        plot_convergence(rows, output=name, ax=ax)
    for ax in axs[1:]:
        ax.set_ylabel("")
    axs[0].set_ylabel("RMS error of the mean (unit\nof the panel: deg or mm)")
    for ax, name in zip(axs, names, strict=False):
        ax.set_title(f"{output_label(name, unit=False)} ({output_unit(name)})", loc="left")
    legend_from(fig, axs, ncol=4)
    if repeats or reference:
        text = "; ".join(t for t in (f"{repeats} replications per point" if repeats else "",
                                     f"error against {reference}" if reference else "") if t)
        fig.text(0.5, 0.0, text, ha="center", va="top", fontsize=6.5, color="0.25")
    return fig
