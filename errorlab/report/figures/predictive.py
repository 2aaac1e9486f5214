"""Predictive distributions of an experiment's mean and SD (the experiment simulated as
it was run, ``propagate.experiment``), with the measured values marked."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, MaxNLocator

from ...outputs import JOINTS
from .style import (
    BLUE,
    FULL_WIDTH_IN,
    VERMILLION,
    axes_for,
    new_figure,
    output_label,
    output_unit,
    plain_number_zero,
    styled,
)

# The measured value is drawn inside the axis when it lies within this many widths of
# the draws' 0.5-99.5 % range from it; farther out the axis stays on the draws (so
# their shape is visible) and an arrow at the edge gives the measured value.
FAR = 1.0


def _span(draws: np.ndarray, measured: float, interval) -> tuple[float, float, bool]:
    """(low, high, measured inside) of the x axis."""
    lo, hi = (float(v) for v in np.quantile(draws, [0.005, 0.995]))
    lo, hi = min(lo, float(interval[0])), max(hi, float(interval[1]))
    width = hi - lo if hi > lo else 1.0
    inside = lo - FAR * width <= measured <= hi + FAR * width
    if inside:
        lo, hi = min(lo, measured), max(hi, measured)
    pad = 0.06 * (hi - lo if hi > lo else 1.0)
    return lo - pad, hi + pad, inside


@styled
def plot_predictive(draws: np.ndarray, measured: float, interval, *, statistic: str,
                    output: str, ax: Axes | None = None) -> Axes:
    """Histogram of the predictive draws of one statistic (an experiment's mean or SD)
    with its central interval shaded and the measured value as a vermillion line. The x
    axis spans the draws (0.5-99.5 %) and the interval, and the measured value when it
    is near them; a measured value far outside (``FAR``) is an arrow at the axis' edge
    with its value, so that the predictive distribution keeps a readable axis."""
    ax = axes_for(ax, 1.6)
    lo, hi, inside = _span(np.asarray(draws, dtype=float), float(measured), interval)
    # draws beyond the axis (its 0.5 % tails) are left out, not piled up at the edges;
    # one filled outline, not 50 bar patches (each drawn twice, PNG and PDF: the bars
    # were a sixth of the report's drawing time)
    density, edges = np.histogram(draws, bins=np.linspace(lo, hi, 51), density=True)
    ax.stairs(density, edges, fill=True, color=BLUE, alpha=0.75, lw=0)
    ax.axvspan(interval[0], interval[1], color=BLUE, alpha=0.15, lw=0)
    if inside:
        ax.axvline(measured, color=VERMILLION, lw=1.5)
    else:
        right = measured > hi
        ax.annotate(f"measured\n{measured:.3g} {output_unit(output)}",
                    xy=(0.995 if right else 0.005, 0.35), xycoords="axes fraction",
                    xytext=(0.97 if right else 0.03, 0.8), textcoords="axes fraction",
                    ha="right" if right else "left", va="center", fontsize=6.5,
                    color=VERMILLION, bbox={"fc": "white", "ec": "none", "alpha": 0.85},
                    arrowprops={"arrowstyle": "->", "color": VERMILLION, "lw": 1.2})
    ax.set_xlim(lo, hi)
    ax.set_yticks([])
    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.xaxis.set_major_formatter(FuncFormatter(plain_number_zero))
    unit = output_unit(output)
    ax.set_xlabel(f"{statistic} of {output_label(output, unit=False)} ({unit})")
    return ax


@styled
def predictive_figure(comparison) -> Figure:
    """Two rows (the experiment's mean, its SD) x the joint outputs: predictive
    histograms, their intervals and the seed's measured values."""
    outputs = [o for o in JOINTS if o in comparison.predictive]
    fig = new_figure(FULL_WIDTH_IN, 3.2)
    axes = fig.subplots(2, len(outputs), squeeze=False)
    rows: Mapping = comparison.rows
    for j, name in enumerate(outputs):
        r = rows[name]
        for i, (stat, check) in enumerate((("mean", r.mean_check), ("sd", r.sd_check))):
            plot_predictive(comparison.predictive[name][stat], check.measured, check.interval,
                            statistic="SD" if stat == "sd" else "mean", output=name,
                            ax=axes[i, j])
    return fig
