"""Calibration figures: the marginal posterior of each parameter over its prior."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .style import BLUE, COLUMN_WIDTH_IN, ORANGE, axes_for, new_figure, styled


@styled
def plot_marginal(draws: np.ndarray, prior_x: np.ndarray, prior_density: np.ndarray,
                  interval: Sequence[float], *, label: str, log: bool = False,
                  ax: Axes | None = None) -> Axes:
    """Histogram (density) of one parameter's posterior draws, its central interval
    shaded, and the prior's density as a line over the same axis. The x axis spans the
    posterior and the prior's central mass (``prior_x``), so a posterior that did not
    move from the prior reads as the two coinciding. With ``log`` (a positive parameter
    with a log-normal prior) the axis is logarithmic and both densities are per unit
    of log x, so that equal areas stay equal probabilities."""
    ax = axes_for(ax, 1.6)
    lo = min(float(np.min(prior_x)), float(np.quantile(draws, 0.001)))
    hi = max(float(np.max(prior_x)), float(np.quantile(draws, 0.999)))
    if log:
        edges = np.geomspace(lo, hi, 51)
        dens, _ = np.histogram(np.log(draws), bins=np.log(edges), density=True)
        ax.stairs(dens, edges, fill=True, color=BLUE, alpha=0.75, label="posterior")
        ax.plot(prior_x, prior_x * prior_density, color=ORANGE, lw=1.2, label="prior")
        ax.set_xscale("log")
    else:
        edges = np.linspace(lo, hi, 51)
        dens, _ = np.histogram(draws, bins=edges, density=True)
        ax.stairs(dens, edges, fill=True, color=BLUE, alpha=0.75, label="posterior")
        ax.plot(prior_x, prior_density, color=ORANGE, lw=1.2, label="prior")
    ax.axvspan(interval[0], interval[1], color=BLUE, alpha=0.15, lw=0)
    ax.set_xlim(lo, hi)
    ax.set_yticks([])
    ax.set_xlabel(label)
    return ax


def posterior_figure(panels: Sequence[dict]) -> Figure:
    """One panel per parameter: ``plot_marginal`` of each dict's draws, prior_x,
    prior_density, interval, label and log; one legend above the panels."""
    cols = 2 if len(panels) in (2, 4) else min(3, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig = new_figure(2 * COLUMN_WIDTH_IN, 1.5 * rows + 0.35)
    axes = fig.subplots(rows, cols, squeeze=False)
    for i, ax in enumerate(axes.flat):
        if i >= len(panels):
            ax.set_visible(False)
            continue
        p = panels[i]
        plot_marginal(p["draws"], p["prior_x"], p["prior_density"], p["interval"],
                      label=p["label"], log=p.get("log", False), ax=ax)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside upper center", ncols=2, frameon=False)
    return fig
