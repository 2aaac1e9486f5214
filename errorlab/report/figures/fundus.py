"""Fundus maps: a quantity over the retina in the azimuthal equidistant projection about
the posterior pole, seen from the microscope (angle = the clock angle phi, 0 at 12
o'clock, clockwise; radius = the angle from the posterior pole about the eye centre), with
the landmarks (fovea, optic disc, trocars) and the plan's boundaries."""

from __future__ import annotations

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from .style import (
    BLACK,
    BLUE,
    FULL_WIDTH_IN,
    VERMILLION,
    axes_for,
    degrees,
    legend_below,
    new_figure,
    styled,
)

PROJECTION = ("azimuthal equidistant projection about the posterior pole, seen from the "
              "microscope: the angle is the clock angle φ (0° at 12 o'clock, top; 90° at 3 "
              "o'clock, right; clockwise), the radius is 180° − θ, the angle from the "
              "posterior pole about the eye centre")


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


def polar_xy(points_deg):
    """[theta, phi] rows -> (phi [rad], radius = 180 - theta [deg]) for a polar Axes."""
    p = np.asarray(points_deg, dtype=float).reshape(-1, 2)
    # unwrapped, so that a line crossing 12 o'clock does not go round the map
    return np.unwrap(np.radians(p[:, 1])), 180.0 - p[:, 0]


def _orient(ax, r_max: float) -> None:
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)
    ax.set_thetagrids([0, 45, 90, 135, 180, 225, 270, 315],
                      ["0°\n(12)", "45°", "90° (3)", "135°", "(6)\n180°", "225°",
                       "(9) 270°", "315°"])
    ax.set_rlim(0, r_max)
    ax.yaxis.set_major_locator(MaxNLocator(4))
    ax.yaxis.set_major_formatter(mpl.ticker.FuncFormatter(degrees))
    ax.set_rlabel_position(112.5)
    ax.tick_params(axis="y", labelsize=7, colors="0.15")
    # the clock labels clear the trocar marks drawn just outside the rim ("90° (3)" sat
    # under the main trocar's)
    ax.tick_params(axis="x", pad=14)
    ax.text(np.radians(112.5), r_max * 1.12, "180° − θ", fontsize=7, ha="left",
            va="center", color="0.2")


def _circle_on_sphere(centre_deg, radius_deg: float, n: int = 48):
    """[theta, phi] points of a small circle of angular radius ``radius_deg`` about
    ``centre_deg`` on the sphere."""
    th, ph = np.radians(centre_deg)
    c = np.array([-np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
    a = np.cross(c, [0.0, 0.0, 1.0] if abs(c[2]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(c, a)
    t = np.linspace(0, 2 * np.pi, n)
    rr = np.radians(radius_deg)
    p = np.cos(rr) * c[None] + np.sin(rr) * (np.cos(t)[:, None] * a + np.sin(t)[:, None] * b)
    theta = np.degrees(np.arctan2(np.hypot(p[:, 0], p[:, 1]), p[:, 2]))
    return np.stack([theta, np.degrees(np.arctan2(p[:, 1], -p[:, 0])) % 360.0], -1)


def draw_boundaries(ax, boundaries, halo=True) -> list:
    """The visible-accessible (solid black) and tilt-limit (dashed vermillion) boundaries
    (``analyses.map.Boundaries``: [theta, phi] polylines); returns legend handles."""
    from matplotlib import patheffects

    pe = [patheffects.withStroke(linewidth=2.2, foreground="white")] if halo else None
    handles = []
    for lines, style, label in ((boundaries.reachable, {"color": BLACK, "lw": 1.0},
                                 "visible-accessible boundary"),
                                (boundaries.tilt_limit, {"color": VERMILLION, "lw": 1.0,
                                                         "ls": "--"}, "tilt-limit boundary")):
        for line in lines:
            t, r = polar_xy(line)
            ax.plot(t, r, path_effects=pe, **style)
        if lines:
            handles.append(Line2D([], [], path_effects=pe, label=label, **style))
    return handles


def draw_landmarks(ax, marks, r_max: float) -> list:
    """Fovea (star), optic disc (circle) and the trocars (triangles at the rim, the main
    one filled); returns legend handles."""
    handles = []
    t, r = polar_xy([marks.fovea_deg])
    if r[0] <= r_max:
        ax.plot(t, r, marker="*", ms=7, mfc="white", mec=BLACK, mew=0.6, ls="none")
        handles.append(Line2D([], [], marker="*", ms=7, mfc="white", mec=BLACK, mew=0.6,
                              ls="none", label="fovea"))
    if 180.0 - marks.disc_deg[0] <= r_max:
        t, r = polar_xy(_circle_on_sphere(marks.disc_deg, marks.disc_radius_deg))
        ax.plot(t, r, color="white", lw=1.6)
        ax.plot(t, r, color=BLACK, lw=0.7)
        handles.append(Line2D([], [], marker="o", ms=6, mfc="none", mec=BLACK, mew=0.7,
                              ls="none", label="optic disc (schematic)"))
    for i, (_, phi) in enumerate(marks.trocars_deg):
        main = i == marks.main_trocar
        ax.plot([np.radians(phi)], [r_max * 1.045], marker=(3, 0, -phi + 180), ms=6,
                mfc=BLACK if main else "white", mec=BLACK, mew=0.7, ls="none",
                clip_on=False, zorder=5)
    if marks.trocars_deg:
        handles.append(Line2D([], [], marker="v", ms=5, mfc="white", mec=BLACK, mew=0.7,
                              ls="none", label=f"trocars (clock angle; main filled; robot "
                              f"at {marks.side} o'clock)"))
    return handles


@styled
def plot_fundus_map(table, column: str, *, label: str, cmap: str = "viridis",
                    vmin: float | None = None, vmax: float | None = None,
                    boundaries=None, landmarks=None, note: str | None = None,
                    side: Axes | None = None, ax: Axes | None = None) -> Axes:
    """A fundus map of ``column`` (cells of the grid) in the projection of ``PROJECTION``.
    ``boundaries`` (``analyses.map.Boundaries``) and ``landmarks`` (``anatomy.Landmarks``)
    are drawn when given; ``note`` (e.g. its Monte Carlo error) and the legend go in
    ``side`` (an axes beside the map, ``fundus_figure``), or the legend below the map.

    table: columns theta_deg, phi_deg and column.
    """
    ax = axes_for(ax, 3.6, polar=True)
    r, phi, z = _grid(table, column)
    finite = z[np.isfinite(z)]
    vmin = float(finite.min()) if vmin is None and finite.size else (vmin or 0.0)
    vmax = float(finite.max()) if vmax is None and finite.size else (vmax or 1.0)
    if vmax <= vmin:
        vmax = vmin + 1.0
    re = _edges(r, lower=0.0)
    pe = _edges(phi) if phi.size > 1 else np.array([0.0, 360.0])
    mesh = ax.pcolormesh(np.radians(pe), re, np.ma.masked_invalid(z), cmap=cmap, vmin=vmin,
                         vmax=vmax, shading="flat", rasterized=True)
    r_max = float(re[-1])
    _orient(ax, r_max)
    ax.grid(color="white", alpha=0.5, lw=0.4)
    if side is not None:
        cax = side.inset_axes([0.04, 0.9, 0.8, 0.045])
        cb = ax.figure.colorbar(mesh, cax=cax, orientation="horizontal")
        cax.xaxis.set_label_position("top")
    else:
        cb = ax.figure.colorbar(mesh, ax=ax, shrink=0.75, pad=0.12)
    cb.set_label(label)
    cb.ax.tick_params(labelsize=7)
    handles = draw_boundaries(ax, boundaries) if boundaries is not None else []
    if landmarks is not None:
        handles += draw_landmarks(ax, landmarks, r_max)
    _key(ax, side, handles, note, top=0.78)
    return ax


def _key(ax, side, handles, note, top: float = 1.0) -> None:
    """The legend and the note: in ``side`` (an axes beside the map) or below the map."""
    import textwrap

    if side is not None:
        side.set_axis_off()
        if handles:
            side.legend(handles=handles, loc="upper left", bbox_to_anchor=(0.0, top),
                        ncol=1, handletextpad=0.5, borderaxespad=0.0)
        if note:
            side.text(0.0, 0.0, textwrap.fill(note, 58), transform=side.transAxes,
                      ha="left", va="bottom", fontsize=6.5, color="0.2")
        return
    if handles:
        ax.legend(handles=handles, **legend_below(ax, 0.3), ncol=2, columnspacing=1.0,
                  handletextpad=0.4)


def fundus_figure(height_in: float = 3.6):
    """(figure, map axes, key axes): a full-width figure with the fundus map on the left
    and its colour bar, legend and notes on the right."""
    fig = new_figure(FULL_WIDTH_IN, height_in)
    gs = fig.add_gridspec(1, 2, width_ratios=[1.0, 0.78])
    return fig, fig.add_subplot(gs[0], projection="polar"), fig.add_subplot(gs[1])


def scale_bar_place(drawn, r_max: float, length: float) -> tuple[float, float]:
    """(clock angle [rad], inner radius [deg]) of a radial scale bar of ``length`` map
    degrees: among radii along every 15° of clock angle, the one whose bar (its ends and
    middle) is farthest from the ``drawn`` polylines ((angle [rad], radius) pairs, as
    ``polar_xy`` gives them), on the map's plane."""
    if not drawn:
        return np.radians(240.0), 0.6 * r_max
    t = np.concatenate([np.asarray(a, float) for a, _ in drawn])
    r = np.concatenate([np.asarray(b, float) for _, b in drawn])
    pts = np.stack([r * np.sin(t), r * np.cos(t)], axis=-1)
    best, place = -1.0, (np.radians(240.0), 0.6 * r_max)
    for angle in np.radians(np.arange(0.0, 360.0, 15.0)):
        for a0 in (0.3, 0.45, 0.6, 0.75) * np.asarray(r_max):
            if a0 + length > 0.95 * r_max:
                continue
            ends = np.array([a0, a0 + 0.5 * length, a0 + length])
            bar = np.stack([ends * np.sin(angle), ends * np.cos(angle)], axis=-1)
            gap = float(np.min(np.linalg.norm(pts[:, None, :] - bar[None], axis=-1)))
            if gap > best:
                best, place = gap, (float(angle), float(a0))
    return place


@styled
def plot_landing_ellipses(ellipses, *, r_max: float, deg_per_mm: float, boundaries=None,
                          landmarks=None, note: str | None = None,
                          side: Axes | None = None, ax: Axes | None = None) -> Axes:
    """Landing-error ellipses at true scale on the fundus: Monte Carlo 1σ (filled) and
    95 % (solid), linearised 1σ and 95 % (dashed), each a [theta, phi] polyline.

    ellipses: [{"target": [theta, phi], "mc": [1σ, 95 %], "linear": [1σ, 95 %]}];
    deg_per_mm: map degrees per mm on the retina (the scale bar).
    """
    ax = axes_for(ax, 3.6, polar=True)
    _orient(ax, r_max)
    ax.grid(color="0.85", lw=0.4)
    for e in ellipses:
        t, r = polar_xy(e["mc"][0])
        ax.fill(t, r, color=BLUE, alpha=0.22, lw=0)
        ax.plot(t, r, color=BLUE, lw=0.5)
        t, r = polar_xy(e["mc"][1])
        ax.plot(t, r, color=BLUE, lw=0.9)
        for line, lw in zip(e["linear"], (0.5, 0.7), strict=True):
            t, r = polar_xy(line)
            ax.plot(t, r, color=BLACK, lw=lw, ls=(0, (2.5, 1.5)))
        t, r = polar_xy([e["target"]])
        ax.plot(t, r, marker="+", ms=3, color=BLACK, mew=0.6, ls="none")
    handles = [Line2D([], [], color=BLUE, lw=0.9, label="Monte Carlo 95 % (fill: 1σ)"),
               Line2D([], [], color=BLACK, lw=0.7, ls=(0, (2.5, 1.5)),
                      label="linearised 1σ and 95 %"),
               Line2D([], [], marker="+", color=BLACK, ls="none", label="target")]
    if boundaries is not None:
        handles += draw_boundaries(ax, boundaries)
    if landmarks is not None:
        handles += draw_landmarks(ax, landmarks, r_max)
    # scale bar: 1 mm on the retina, along a radius, where it is farthest from the
    # ellipses and the targets (it was drawn on top of one)
    drawn = [polar_xy(line) for e in ellipses for line in (e["mc"][1], [e["target"]])]
    angle, a0 = scale_bar_place(drawn, r_max, deg_per_mm)
    ax.plot([angle] * 2, [a0, a0 + deg_per_mm], color=BLACK, lw=1.8,
            solid_capstyle="butt", zorder=6)
    ax.text(angle + 3.0 / (a0 + 0.5 * deg_per_mm), a0 + 0.5 * deg_per_mm,
            "1 mm", fontsize=6.5, ha="center", va="center", zorder=6)
    _key(ax, side, handles, note)
    return ax
