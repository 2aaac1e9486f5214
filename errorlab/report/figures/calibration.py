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
                  interval: Sequence[float], *, label: str, ax: Axes | None = None) -> Axes:
    """Histogram (density) of one parameter's posterior draws, its central interval
    shaded, and the prior's density as a line over the same axis. The x axis spans the
    posterior and the prior's central 98 % (``prior_x``), so a posterior that did not
    move from the prior reads as the two coinciding."""
    ax = axes_for(ax, 1.6)
    lo = min(float(np.min(prior_x)), float(np.quantile(draws, 0.001)))
    hi = max(float(np.max(prior_x)), float(np.quantile(draws, 0.999)))
    bins = np.linspace(lo, hi, 51)
    ax.hist(draws, bins=bins, density=True, color=BLUE, alpha=0.75, label="posterior")
    ax.axvspan(interval[0], interval[1], color=BLUE, alpha=0.15, lw=0)
    ax.plot(prior_x, prior_density, color=ORANGE, lw=1.2, label="prior")
    ax.set_xlim(lo, hi)
    ax.set_yticks([])
    ax.set_xlabel(label)
    return ax


def posterior_figure(panels: Sequence[dict]) -> Figure:
    """One panel per parameter: ``plot_marginal`` of each dict's draws, prior_x,
    prior_density, interval and label; a shared legend on the first panel."""
    cols = min(3, len(panels))
    rows = math.ceil(len(panels) / cols)
    fig = new_figure(2 * COLUMN_WIDTH_IN, 1.6 * rows + 0.2)
    axes = fig.subplots(rows, cols, squeeze=False)
    for i, ax in enumerate(axes.flat):
        if i >= len(panels):
            ax.set_visible(False)
            continue
        p = panels[i]
        plot_marginal(p["draws"], p["prior_x"], p["prior_density"], p["interval"],
                      label=p["label"], ax=ax)
    axes.flat[0].legend(loc="upper right")
    return fig
