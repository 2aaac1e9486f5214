"""Predictive distributions of an experiment's mean and SD (the experiment simulated as
it was run, ``propagate.experiment``), with the measured values marked."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from ...outputs import JOINTS
from .style import COLUMN_WIDTH_IN, axes_for, new_figure, output_label, output_unit, styled


@styled
def plot_predictive(draws: np.ndarray, measured: float, interval, *, statistic: str,
                    output: str, ax: Axes | None = None) -> Axes:
    """Histogram of the predictive draws of one statistic (an experiment's mean or SD)
    with its central interval shaded and the measured value as a red line. The x axis
    spans the draws and the measured value, so both are visible however far apart."""
    ax = axes_for(ax, 1.6)
    lo = min(float(np.min(draws)), measured)
    hi = max(float(np.max(draws)), measured)
    pad = 0.05 * (hi - lo if hi > lo else 1.0)
    bins = np.linspace(lo - pad, hi + pad, 61)
    ax.hist(draws, bins=bins, color="#4a6fa5", alpha=0.8, density=True)
    ax.axvspan(interval[0], interval[1], color="#4a6fa5", alpha=0.15, lw=0)
    ax.axvline(measured, color="#b30000", lw=1.5)
    ax.set_xlim(lo - pad, hi + pad)
    ax.set_yticks([])
    unit = output_unit(output)
    ax.set_xlabel(f"{statistic} of {output_label(output, unit=False)} [{unit}]")
    return ax


def predictive_figure(comparison) -> Figure:
    """Two rows (the experiment's mean, its SD) x the joint outputs: predictive
    histograms, their intervals and the seed's measured values."""
    outputs = [o for o in JOINTS if o in comparison.predictive]
    fig = new_figure(2 * COLUMN_WIDTH_IN, 3.4)
    axes = fig.subplots(2, len(outputs), squeeze=False)
    rows: Mapping = comparison.rows
    for j, name in enumerate(outputs):
        r = rows[name]
        for i, (stat, check) in enumerate((("mean", r.mean_check), ("sd", r.sd_check))):
            plot_predictive(comparison.predictive[name][stat], check.measured, check.interval,
                            statistic="SD" if stat == "sd" else "mean", output=name,
                            ax=axes[i, j])
    return fig
