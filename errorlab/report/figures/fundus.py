"""Fundus maps: a quantity over the retina in a polar projection seen from the microscope."""

from __future__ import annotations

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from .style import BLACK, VERMILLION, axes_for, legend_below, styled


def _grid(table, column: str):
    """Pivot a (theta_deg, phi_deg) table onto a regular grid: radius = 180 - theta
    (deg from the posterior pole) by phi (deg), rows sorted by radius."""
    pv = table.pivot_table(index="theta_deg", columns="phi_deg", values=column,
                           aggfunc="mean")
    pv = pv.sort_index(ascending=False)  # theta descending = radius ascending
    r = 180.0 - pv.index.to_numpy(dtype=float)
    phi = pv.columns.to_numpy(dtype=float)
    z = np.array(pv.to_numpy(dtype=float), copy=True)
    # A ring given at one phi only (the posterior pole, where phi is undefined) holds for
    # every phi.
    for i in range(z.shape[0]):
        ok = np.isfinite(z[i])
        if phi.size > 1 and ok.sum() == 1:
            z[i] = z[i][ok][0]
    return r, phi, z


def _wrap(phi, z):
    """Close the circle: append the first phi column at +360 if the grid spans it."""
    if phi.size > 2:
        step = np.median(np.diff(phi))
        if abs(phi[-1] + step - (phi[0] + 360.0)) < 0.5 * step:
            return np.append(phi, phi[0] + 360.0), np.concatenate([z, z[:, :1]], axis=1)
    return phi, z


def _edges(c, lower=None):
    c = np.asarray(c, dtype=float)
    if c.size == 1:
        e = np.array([c[0] - 0.5, c[0] + 0.5])
    else:
        mid = 0.5 * (c[1:] + c[:-1])
        e = np.concatenate([[c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]])
    if lower is not None:
        e[0] = max(e[0], lower)
    return e


def _boundary(ax, r, phi, z, **kw):
    zz = np.nan_to_num(np.asarray(z, dtype=float), nan=0.0)
    if zz.min() == zz.max() or r.size < 2 or phi.size < 2:
        return False
    p2, z2 = _wrap(phi, zz)
    ax.contour(np.radians(p2), r, z2, levels=[0.5], **kw)
    return True


@styled
def plot_fundus_map(table, column: str, *, label: str, cmap: str = "viridis",
                    vmin: float | None = None, vmax: float | None = None,
                    boundaries: bool = True, ax: Axes | None = None) -> Axes:
    """A fundus map of ``column`` in a polar projection: angle = the clock angle phi (0
    at 12 o'clock, top; 90 deg at 3 o'clock, right; clockwise), radius = 180 - theta
    (deg from the posterior pole). With ``boundaries`` the visible-accessible region
    (``reachable``) and the tilt limit (``tilt_limited``) are drawn as contours.

    table: columns theta_deg, phi_deg, column (and reachable, tilt_limited).
    """
    ax = axes_for(ax, 3.2, polar=True)
    r, phi, z = _grid(table, column)
    finite = z[np.isfinite(z)]
    if vmin is None:
        vmin = float(finite.min()) if finite.size else 0.0
    extend = "neither"
    if vmax is None:
        vmax = float(finite.max()) if finite.size else 1.0
        if finite.size > 10:
            p98 = float(np.percentile(finite, 98))
            if vmax > 1.5 * p98 > vmin:
                vmax, extend = p98, "max"
    if vmax <= vmin:
        vmax = vmin + 1.0
    re = _edges(r, lower=0.0)
    pe = _edges(phi) if phi.size > 1 else np.array([0.0, 360.0])
    mesh = ax.pcolormesh(np.radians(pe), re, np.ma.masked_invalid(z), cmap=cmap, vmin=vmin,
                         vmax=vmax, shading="flat", rasterized=True)
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    ax.set_thetagrids([0, 45, 90, 135, 180, 225, 270, 315],
                      ["0°\n(12)", "45°", "90° (3)", "135°", "(6)\n180°", "225°",
                       "(9) 270°", "315°"])
    ax.set_rlim(0, float(re[-1]))
    ax.yaxis.set_major_locator(MaxNLocator(4))
    ax.yaxis.set_major_formatter(mpl.ticker.FuncFormatter(lambda v, _: f"{v:g}°"))
    ax.set_rlabel_position(112.5)
    ax.tick_params(axis="y", labelsize=7, colors="0.15")
    ax.grid(color="white", alpha=0.5, lw=0.4)
    fig = ax.figure
    cb = fig.colorbar(mesh, ax=ax, shrink=0.75, pad=0.1, extend=extend)
    cb.set_label(label)
    cb.ax.tick_params(labelsize=7)
    handles = []
    if boundaries:
        from matplotlib import patheffects

        halo = [patheffects.withStroke(linewidth=2.2, foreground="white")]
        if "reachable" in table and _boundary(
                ax, r, phi, _grid(table, "reachable")[2], colors=BLACK, linewidths=1.0):
            for c in ax.collections[-1:]:
                c.set_path_effects(halo)
            handles.append(Line2D([], [], color=BLACK, lw=1.0, path_effects=halo,
                                  label="visible-accessible boundary"))
        if "tilt_limited" in table and _boundary(
                ax, r, phi, _grid(table, "tilt_limited")[2], colors=VERMILLION,
                linewidths=1.0, linestyles="--"):
            for c in ax.collections[-1:]:
                c.set_path_effects(halo)
            handles.append(Line2D([], [], color=VERMILLION, lw=1.0, ls="--",
                                  path_effects=halo, label="tilt-limit boundary"))
    ax.text(np.radians(112.5), float(re[-1]) * 1.12, "180° − θ", fontsize=7,
            ha="left", va="center", color="0.2")
    if handles:
        ax.legend(handles=handles, **legend_below(ax, 0.3), ncol=1)
    return ax
