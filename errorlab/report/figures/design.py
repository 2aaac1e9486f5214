"""Figures of the design kind: the objective and the design variables along the
optimisation, and the baseline against the optimum on the fundus."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from .fundus import plot_fundus_map
from .style import BLACK, BLUE, CYCLE, LINESTYLES, ORANGE, VERMILLION, axes_for, new_figure, styled


def _stage_edges(path) -> list:
    """Iterations where a new stage starts."""
    return [p.iteration for a, p in zip(path, path[1:], strict=False) if p.stage != a.stage]


@styled
def plot_design_path(path, *, label: str, baseline=None, optimum=None,
                     ax: Axes | None = None) -> Axes:
    """The smoothed objective (solid) and the hard objective on the same draws (dots)
    against the Adam iteration, stages shaded by their temperature; at the right, the
    verified baseline and optimum (fresh draws, discrete planner) with their 95 % CIs.

    path: [Step] (``propagate.descent``); baseline, optimum: ``Estimate`` or None.
    """
    ax = axes_for(ax, 2.4)
    it = np.array([p.iteration for p in path])
    smooth = np.array([p.objective for p in path])
    hard = np.array([p.hard for p in path])
    stage = np.array([p.stage for p in path])
    for k, st in enumerate(np.unique(stage)):  # one line per stage: new draws, new t
        on = stage == st
        ax.plot(it[on], smooth[on], color=BLUE, lw=1.1,
                marker="_" if on.sum() == 1 else None, ms=8,  # a one-step stage: a dash
                label="smoothed (stage draws)" if k == 0 else None)
    ax.plot(it, hard, ls="none", marker="o", ms=1.8, color=ORANGE,
            label="hard, same draws (smooth planner)")
    for edge in _stage_edges(path):
        ax.axvline(edge - 0.5, color="0.6", lw=0.6, ls=":")
    low, top = ax.get_ylim()
    starts = [0] + _stage_edges(path)
    for i, s0 in enumerate(starts):  # staggered: a stage that converged at once is narrow
        t = next(p.temperature for p in path if p.iteration == s0)
        ax.text(s0, top - (i % 2) * 0.06 * (top - low), f"t = {t:g}", fontsize=6, va="top",
                ha="left", color="0.35")
    x_end = it[-1] + max(2.0, 0.06 * it[-1])
    gap = 0.03 * max(1.0, float(it[-1]))  # side by side: equal estimates stay visible
    for dx, (est, colour, name) in zip((-gap, gap), ((baseline, BLACK, "baseline"),
                                                     (optimum, VERMILLION, "optimum")),
                                       strict=True):
        if est is None:
            continue
        ax.errorbar([x_end + dx], [est.value], yerr=[[est.value - est.ci_low],
                                                [est.ci_high - est.value]],
                    fmt="s", ms=3, color=colour, capsize=2, lw=0.8,
                    label=f"{name}, verified (95 % CI)")
    ax.set_xlabel("Adam iteration")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel(label.replace("<=", "≤"))
    ax.legend(loc="best", fontsize=6)
    return ax


@styled
def plot_variable_path(path, variables: dict, ax: Axes | None = None) -> Axes:
    """Each design variable's position within its bounds (0 = low, 1 = high) against
    the iteration; the legend gives the bounds in the variable's unit.

    variables: {name: VariableResult} (unit, low, high, ...), in the order of the path's
    values.
    """
    ax = axes_for(ax, 2.4)
    it = np.array([p.iteration for p in path])
    values = np.array([p.values for p in path])
    for j, (name, v) in enumerate(variables.items()):
        pos = (values[:, j] - v.low) / (v.high - v.low)
        ax.plot(it, pos, color=CYCLE[j % len(CYCLE)],  # own dash: paths that coincide
                ls=LINESTYLES[j % len(LINESTYLES)],
                label=f"{name} [{v.low:g}, {v.high:g}] {v.unit}")
    for edge in _stage_edges(path):
        ax.axvline(edge - 0.5, color="0.6", lw=0.6, ls=":")
    ax.set_ylim(-0.05, 1.05)
    ax.set_xlabel("Adam iteration")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_ylabel("position within bounds")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.25), fontsize=6, ncol=1)
    return ax


@styled
def plot_design_points(points, column: str, *, label: str, cmap: str = "viridis",
                       vmin: float | None = None, vmax: float | None = None,
                       ax: Axes | None = None) -> Axes:
    """The scenario's targets on a polar fundus view (angle = clock angle phi, 0 at 12
    o'clock, clockwise; radius = 180 - theta), coloured by ``column``."""
    ax = axes_for(ax, 3.0, polar=True)
    sc = ax.scatter(np.radians(points["phi_deg"]), 180.0 - points["theta_deg"],
                    c=points[column], cmap=cmap, vmin=vmin, vmax=vmax, s=22,
                    edgecolors="0.2", linewidths=0.4)
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    ax.set_rlim(0, max(5.0, float(np.max(180.0 - points["theta_deg"])) * 1.2))
    ax.yaxis.set_major_locator(MaxNLocator(3))  # few radius labels: they share one ray
    cb = ax.figure.colorbar(sc, ax=ax, shrink=0.75, pad=0.1)
    cb.set_label(label)
    cb.ax.tick_params(labelsize=7)
    return ax


def design_map_figure(points, label: str, region: bool) -> Figure:
    """Baseline, optimum and their difference over the fundus (the verification's
    per-target values): a fundus map of the region's grid, or the scenario's targets."""
    fig = new_figure(10.5, 3.3)  # one fundus map's column width per panel
    lo = float(min(points["baseline"].min(), points["optimum"].min()))
    hi = float(max(points["baseline"].max(), points["optimum"].max()))
    span = float(np.max(np.abs(points["difference"]))) or 1e-12
    panels = (("baseline", f"baseline: {label}", "cividis", lo, hi),
              ("optimum", f"optimum: {label}", "cividis", lo, hi),
              ("difference", "optimum − baseline", "RdBu", -span, span))
    for i, (col, lab, cmap, v0, v1) in enumerate(panels):
        ax = fig.add_subplot(1, 3, i + 1, projection="polar")
        if region:
            plot_fundus_map(points, col, label=lab, cmap=cmap, vmin=v0, vmax=v1,
                            ax=ax)  # the verification grid has no plan boundaries
        else:
            plot_design_points(points, col, label=lab, cmap=cmap, vmin=v0, vmax=v1, ax=ax)
    return fig
