"""The report of the map kind: the fundus figures (expected tip error, landing-error
ellipses, P(reach)), the map's table and the interactive page ``map.html``."""

from __future__ import annotations

import numpy as np

from ..propagate.landing import CHI2_2_95, covariance_of, ellipse_polyline
from ..report import figures as F
from ..report.html import fmt, fmt_pct, key_value_table
from .landingtargets import reach_deg


def ellipse_spacing_deg(table, radius_mm: float) -> float:
    """Map degrees between drawn ellipses: the largest 95 % ellipse's major axis (so that
    neighbours do not overlap), at least 10 deg."""
    major = np.max(np.maximum(table.landing_sd_right_mm, table.landing_sd_up_mm))
    return max(10.0, float(2.0 * CHI2_2_95 * major * np.degrees(1.0 / radius_mm)))


def ellipse_points(table, spacing_deg: float) -> list:
    """Rows of the grid to draw ellipses at: rings about ``spacing_deg`` apart and, on
    each ring, points about ``spacing_deg`` apart along it (the pole always)."""
    a = 180.0 - table.theta_deg.to_numpy()
    rings = np.unique(np.round(a, 9))
    step = float(np.min(np.diff(rings))) if rings.size > 1 else spacing_deg
    every = max(1, int(np.ceil(spacing_deg / step - 1e-9)))
    keep = []
    for k, ring in enumerate(rings):
        if k % every:
            continue
        rows = np.flatnonzero(np.isclose(a, ring))
        if ring == 0:
            keep += list(rows[:1])
            continue
        phis = table.phi_deg.to_numpy()[rows]
        dphi = np.min(np.diff(np.sort(phis))) if len(phis) > 1 else 360.0
        want = np.degrees(np.radians(spacing_deg) / np.sin(np.radians(ring)))
        stride = max(1, int(np.ceil(want / dphi - 1e-9)))
        order = rows[np.argsort(phis)]
        keep += list(order[::stride])
    return sorted(int(i) for i in keep)


def ellipses(table, radius_mm: float, rows) -> list:
    """The ellipse polylines (Monte Carlo and linear, 1σ and 95 %) at ``rows``."""
    out = []
    for i in rows:
        row = table.iloc[i]
        target = [float(row.theta_deg), float(row.phi_deg)]
        mc = covariance_of(row.landing_sd_right_mm, row.landing_sd_up_mm, row.landing_corr)
        lin = covariance_of(row.linear_sd_right_mm, row.linear_sd_up_mm, row.linear_corr)
        mean = [float(row.landing_mean_right_mm), float(row.landing_mean_up_mm)]
        out.append({"target": target,
                    "mc": [ellipse_polyline(target, radius_mm, mean, mc, k)
                           for k in (1.0, CHI2_2_95)],
                    "linear": [ellipse_polyline(target, radius_mm, [0.0, 0.0], lin, k)
                               for k in (1.0, CHI2_2_95)]})
    return out


def _tip_note(e, n: int) -> str:
    text = (f"Monte Carlo ({n:,} samples per point): SE of a point's mean ≤ "
            f"{fmt(e.tip_error_sem_mm, 2)} mm; SE of a difference between points ≤ "
            f"{fmt(e.tip_error_difference_se_mm, 2)} mm (common random numbers); range "
            f"across the map {fmt(e.tip_error_range_mm, 2)} mm")
    if e.within_point_error:
        text += " — within the Monte Carlo error of a point"
    return text + "."


def p_scale(p) -> tuple[float, float]:
    """The P(reach) map's colour range: the map's own range, rounded out to 0.01."""
    lo, hi = float(np.min(p)), float(np.max(p))
    # rounded out to 0.01, so that the colour map spans the map's own range (a range of
    # a few percent would otherwise sit in the grey middle of the colour map)
    lo, hi = np.floor(lo * 100) / 100, np.ceil(hi * 100) / 100
    return (lo, hi) if hi > lo else (max(0.0, lo - 0.01), min(1.0, hi + 0.01))


def report(page, study, r) -> None:
    s, table = r.summary, r.table
    thr, n, e = s.threshold_mm, s.samples_per_point, s.monte_carlo_error
    marks, bounds = s.landmarks, s.boundaries
    page.section("Fundus maps", "map")
    eye = (f"{s.laterality} eye (errorlab's model as written)" if s.laterality == "right"
           else "left eye (the study mirrored across the 12-6 o'clock meridian, "
           "docs/model.md section 13)")
    geometry = (f" Projection: {F.PROJECTION}. {eye[:1].upper() + eye[1:]}; robot and main "
                f"trocar at {marks.side} o'clock.")
    bound_text = (" Solid black: boundary of the visible-accessible region; dashed "
                  "vermillion: where the eye-tilt limit starts to bind (zero contours of the "
                  f"nominal plan's margins on a {bounds.step_deg:g}° grid). Star: the fovea "
                  "(the model's kappa); circle: the optic disc (schematic); triangles at the "
                  "rim: the trocars' clock angles (they lie 46° from the anterior pole, off "
                  "the map).")
    each = (f" Each of the {len(table)} grid points is planned as its own target; "
            f"{n:,} samples per point, the same draws at every point.")
    r_max = float(np.max(180.0 - table.theta_deg)) + 0.5 * float(
        np.min(np.diff(np.unique(180.0 - table.theta_deg))) if len(table) > 1 else 1.0)

    def tip_map():
        fig, ax, side = F.fundus_figure()
        F.plot_fundus_map(table, "tip_error_mean_mm", label="expected tip error (mm)",
                          boundaries=bounds, landmarks=marks, note=_tip_note(e, n),
                          side=side, ax=ax)
        return fig

    def ellipse_map():
        fig, ax, side = F.fundus_figure()
        lines = ellipses(table, radius, rows)
        F.plot_landing_ellipses(lines, r_max=max(r_max, reach_deg(lines) + 1.0),
                                deg_per_mm=float(np.degrees(1 / radius)), boundaries=bounds,
                                landmarks=marks, side=side, ax=ax,
                                note=f"Ellipses at {len(rows)} grid points, about "
                                     f"{spacing:.0f}° apart.")
        return fig

    def p_map():
        fig, ax, side = F.fundus_figure()
        F.plot_fundus_map(
            table, "p_within", label=f"P(tip error ≤ {fmt(thr)} mm)", cmap="cividis",
            vmin=vmin, vmax=vmax, boundaries=bounds, landmarks=marks, side=side, ax=ax,
            note=f"Monte Carlo ({n:,} samples per point): binomial SE of a point ≤ "
                 f"{fmt(e.p_within_se, 2)}; range across the map {fmt(e.p_within_range, 2)}.")
        return fig

    radius = float(study.scenario.eye.radius_mm)
    spacing = ellipse_spacing_deg(table, radius)
    rows = ellipse_points(table, spacing)
    vmin, vmax = p_scale(table.p_within)
    page.figure(
        "map_tip_error", tip_map,
        "Expected tip error (mm) over the fundus; the colour scale spans the map's range."
        + each + geometry + bound_text, alt="fundus map of the expected tip error")
    page.figure(
        "map_landing_ellipses", ellipse_map,
        "Landing-error ellipses at true scale: where the tip lands on the retina around each "
        f"target (the 2×2 covariance of its miss toward 3 and 12 o'clock, in mm), at {len(rows)} "
        f"of the grid points. Blue: Monte Carlo ({n:,} samples), filled 1σ (39 % of the "
        "landings) and solid 95 % (radius factor 2.45); dashed black: the linearisation "
        "J Σ Jᵀ at the same levels." + geometry + bound_text,
        alt="landing-error ellipses on the fundus")
    page.figure(
        "map_p_within", p_map,
        f"Probability that the tip lands within {fmt(thr)} mm of the target; the colour "
        f"scale spans {fmt(vmin)} to {fmt(vmax)} (the map's range, not 0 to 1)." + each
        + geometry + bound_text, alt="fundus map of the probability of reaching the target")
    page.links([("map.html", "map.html", "the interactive map: hover or click a grid point "
                 "for its plan, ellipse and flags (one file, no network)")])
    from ..report.maphtml import map_page

    page.write_page("map.html", map_page(study.name, s, radius, r_max, n))
    rows_t = [("threshold", thr, "mm"),
              ("grid θ values", len(s.grid.theta_deg), ""),
              ("grid φ values", len(s.grid.phi_deg), ""),
              ("eye", s.laterality, ""),
              ("fraction of grid outside_visible", fmt_pct(table.outside_visible.mean()), ""),
              ("fraction of grid outside_working_angle",
               fmt_pct(table.outside_working_angle.mean()), ""),
              ("samples_per_point", s.samples_per_point, ""),
              ("reachable_fraction", fmt_pct(s.reachable_fraction), ""),
              ("tilt_limited_fraction", fmt_pct(s.tilt_limited_fraction), ""),
              ("largest SE of a point's tip error mean", e.tip_error_sem_mm, "mm"),
              ("largest SE of a difference between points", e.tip_error_difference_se_mm,
               "mm"),
              ("range of the tip error mean over the map", e.tip_error_range_mm, "mm")]
    for label, p in (("best", s.best), ("worst", s.worst)):
        rows_t.append((f"{label} target", f"θ = {fmt(p.theta_deg)}°, φ = {fmt(p.phi_deg)}°; "
                       f"tip_error_mean_mm = {fmt(p.tip_error_mean_mm)}", ""))
    page.table(key_value_table("Map", rows_t))
