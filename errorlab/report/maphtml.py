"""``map.html``: the fundus map as one self-contained interactive page.

One HTML file with its data (JSON), style and script inline: no network access, no
other file. The map is drawn as SVG by the script, in the azimuthal equidistant
projection of the figures (``figures.fundus.PROJECTION``); hovering a grid point shows
its plan (trocar, eye tilt, theta_ini, theta2, theta4, Z), its flags, its errors and its
landing-error ellipses (drawn as the figures draw them: ``propagate.landing.
ellipse_polyline``, in JavaScript); a click pins the point. The values shown are those
of summary.json's ``map.points`` (tests/test_map_page.py reads them in headless Chromium).
"""

from __future__ import annotations

import html
import json

import numpy as np

from ..propagate.landing import CHI2_2_95

KEYS = ("theta_deg", "phi_deg", "trocar_index", "alpha_deg", "beta_deg", "theta_ini_deg",
        "theta2_deg", "theta4_deg", "depth_mm", "flags", "reachable", "tip_error_mean_mm",
        "tip_error_sd_mm", "p_within", "landing_mean_right_mm", "landing_mean_up_mm",
        "landing_sd_right_mm", "landing_sd_up_mm", "landing_corr", "linear_sd_right_mm",
        "linear_sd_up_mm", "linear_corr")

CSS = """
body { font-family: "Helvetica Neue", Helvetica, Arial, sans-serif; color: #1a1a1a;
       margin: 1rem; font-size: 14px; }
h1 { font-size: 1.3rem; margin: 0 0 .3rem; }
p.meta { color: #555; margin: 0 0 .6rem; max-width: 60rem; }
#wrap { display: flex; flex-wrap: wrap; gap: 1.2rem; align-items: flex-start; }
svg { background: #fff; border: 1px solid #ddd; }
circle.pt { cursor: pointer; stroke: #fff; stroke-width: .6; }
circle.pt:hover, circle.pt.sel { stroke: #000; stroke-width: 1.6; }
table { border-collapse: collapse; font-size: .9rem; }
th, td { padding: .15rem .5rem; border-bottom: 1px solid #e2e2e2; text-align: left; }
td.n { text-align: right; font-variant-numeric: tabular-nums; }
#hint { color: #555; font-size: .85rem; }
"""

SCRIPT = r"""
const D = JSON.parse(document.getElementById("data").textContent);
const S = 9, M = 40, R = D.r_max, W = 2 * (R * S + M), C = W / 2;
const NS = "http://www.w3.org/2000/svg", rad = Math.PI / 180;
function xy(t) { const a = 180 - t[0], p = t[1] * rad;
  return [C + S * a * Math.sin(p), C - S * a * Math.cos(p)]; }
function el(name, attrs, parent) { const e = document.createElementNS(NS, name);
  for (const k in attrs) e.setAttribute(k, attrs[k]); parent.appendChild(e); return e; }
function path(points, attrs, parent) {
  const d = points.map((p, i) => (i ? "L" : "M") + xy(p).map(v => v.toFixed(2)).join(" "));
  return el("path", Object.assign({d: d.join(" "), fill: "none"}, attrs), parent); }
const svg = el("svg", {width: W, height: W, viewBox: `0 0 ${W} ${W}`, id: "map"},
               document.getElementById("mapbox"));
for (const a of D.rings) el("circle", {cx: C, cy: C, r: S * a, fill: "none",
  stroke: "#ccc", "stroke-width": .5}, svg);
for (let p = 0; p < 360; p += 45) { const e = xy([180 - R, p]);
  el("line", {x1: C, y1: C, x2: e[0], y2: e[1], stroke: "#ddd", "stroke-width": .5}, svg);
  const q = xy([180 - R - 3.2, p]);
  const t = el("text", {x: q[0], y: q[1] + 4, "text-anchor": "middle", "font-size": 11,
    fill: "#333"}, svg); t.textContent = p + "°"; }
const rcell = Math.min(S * D.cell_deg * 0.3, 11);
D.points.forEach((pt, i) => { const c = xy([pt.theta_deg, pt.phi_deg]);
  const e = el("circle", {cx: c[0], cy: c[1], r: rcell, fill: pt.colour, class: "pt",
    "data-i": i, id: "pt-" + i}, svg);
  e.addEventListener("mouseenter", () => { if (pinned === null) show(i); });
  e.addEventListener("click", () => { pinned = i; show(i); }); });
for (const line of D.boundaries.reachable) path(line, {stroke: "#000", "stroke-width": 1.6}, svg);
for (const line of D.boundaries.tilt_limit) path(line, {stroke: "#D55E00",
  "stroke-width": 1.6, "stroke-dasharray": "5 3"}, svg);
const L = D.landmarks;
if (180 - L.fovea_deg[0] <= R) { const f = xy(L.fovea_deg);
  const t = el("text", {x: f[0], y: f[1] + 5, "text-anchor": "middle", "font-size": 16},
               svg); t.textContent = "★"; }
path(L.disc, {stroke: "#000", "stroke-width": 1}, svg);
L.trocars_deg.forEach((t, i) => { const q = xy([180 - R - 1.2, t[1]]);
  el("circle", {cx: q[0], cy: q[1], r: 4, fill: i === L.main_trocar ? "#000" : "#fff",
    stroke: "#000"}, svg); });
const layer = el("g", {id: "ellipses"}, svg);
let pinned = null;
function basis(t) { const th = t[0] * rad, ph = t[1] * rad;
  const u = [-Math.sin(th) * Math.cos(ph), Math.sin(th) * Math.sin(ph), Math.cos(th)];
  const w = [u[1], -u[0], 0];  // pole x u, with the posterior pole (0, 0, -1)
  const c = -u[2];
  function carry(v) { const wv = w[0] * v[0] + w[1] * v[1] + w[2] * v[2];
    const x = [w[1] * v[2] - w[2] * v[1], w[2] * v[0] - w[0] * v[2], w[0] * v[1] - w[1] * v[0]];
    return v.map((vi, k) => c * vi + x[k] + w[k] * wv / (1 + c)); }
  return [u, carry([0, 1, 0]), carry([-1, 0, 0])]; }
function ellipse(t, mean, sr, su, corr, k) {
  const a = sr * sr, b = corr * sr * su, d = su * su;
  const tr = (a + d) / 2, det = Math.sqrt(Math.max(((a - d) / 2) ** 2 + b * b, 0));
  const l1 = tr + det, l2 = Math.max(tr - det, 0);
  let v1 = Math.abs(b) > 1e-15 ? [l1 - d, b] : (a >= d ? [1, 0] : [0, 1]);
  const n1 = Math.hypot(v1[0], v1[1]); v1 = [v1[0] / n1, v1[1] / n1];
  const v2 = [-v1[1], v1[0]], s1 = Math.sqrt(l1), s2 = Math.sqrt(l2);
  const [u, right, up] = basis(t), pts = [];
  for (let j = 0; j <= 48; j++) { const q = 2 * Math.PI * j / 48;
    const e1 = mean[0] + k * (Math.cos(q) * s1 * v1[0] + Math.sin(q) * s2 * v2[0]);
    const e2 = mean[1] + k * (Math.cos(q) * s1 * v1[1] + Math.sin(q) * s2 * v2[1]);
    const p = [0, 1, 2].map(m => D.radius_mm * u[m] + e1 * right[m] + e2 * up[m]);
    pts.push([Math.atan2(Math.hypot(p[0], p[1]), p[2]) / rad,
              Math.atan2(p[1], -p[0]) / rad]); }
  return pts; }
function f3(x) { const v = Number(x); return (Math.abs(v) < 5e-4 ? 0 : v).toFixed(3); }
function show(i) {
  const p = D.points[i];
  document.querySelectorAll("circle.pt.sel").forEach(e => e.classList.remove("sel"));
  document.getElementById("pt-" + i).classList.add("sel");
  const set = (id, text) => { document.getElementById(id).textContent = text; };
  set("v-index", i); set("v-theta_deg", f3(p.theta_deg)); set("v-phi_deg", f3(p.phi_deg));
  set("v-trocar_index", p.trocar_index + " (offset " + D.offsets_deg[p.trocar_index] + "°)");
  for (const k of ["alpha_deg", "beta_deg", "theta_ini_deg", "theta2_deg", "theta4_deg",
                   "depth_mm", "tip_error_mean_mm", "tip_error_sd_mm",
                   "landing_sd_right_mm", "landing_sd_up_mm", "landing_corr",
                   "linear_sd_right_mm", "linear_sd_up_mm", "linear_corr"]) set("v-" + k, f3(p[k]));
  set("v-p_within", (100 * p.p_within).toFixed(1));
  set("v-flags", p.flags.length ? p.flags.join(", ") : "none");
  set("v-reachable", p.reachable ? "yes" : "no");
  layer.replaceChildren();
  const t = [p.theta_deg, p.phi_deg], mean = [p.landing_mean_right_mm, p.landing_mean_up_mm];
  for (const k of [1, D.chi2_95]) {
    path(ellipse(t, mean, p.landing_sd_right_mm, p.landing_sd_up_mm, p.landing_corr, k),
         {stroke: "#0072B2", "stroke-width": 2}, layer);
    path(ellipse(t, [0, 0], p.linear_sd_right_mm, p.linear_sd_up_mm, p.linear_corr, k),
         {stroke: "#000", "stroke-width": 1.2, "stroke-dasharray": "4 3"}, layer); }
}
show(0);
"""

ROWS = (("v-index", "grid point", ""), ("v-theta_deg", "θ", "deg"), ("v-phi_deg", "φ", "deg"),
        ("v-trocar_index", "trocar", ""), ("v-alpha_deg", "eye tilt α", "deg"),
        ("v-beta_deg", "eye tilt β", "deg"), ("v-theta_ini_deg", "robot tilt θ_ini", "deg"),
        ("v-theta2_deg", "θ2 (planned)", "deg"), ("v-theta4_deg", "θ4 (planned)", "deg"),
        ("v-depth_mm", "Z (planned)", "mm"), ("v-reachable", "visible and accessible", ""),
        ("v-flags", "flags", ""), ("v-tip_error_mean_mm", "tip error, mean", "mm"),
        ("v-tip_error_sd_mm", "tip error, SD", "mm"), ("v-p_within", "P(tip ≤ limit)", "%"),
        ("v-landing_sd_right_mm", "ellipse MC: SD toward 3 o'clock", "mm"),
        ("v-landing_sd_up_mm", "ellipse MC: SD toward 12 o'clock", "mm"),
        ("v-landing_corr", "ellipse MC: correlation", ""),
        ("v-linear_sd_right_mm", "ellipse linear: SD toward 3 o'clock", "mm"),
        ("v-linear_sd_up_mm", "ellipse linear: SD toward 12 o'clock", "mm"),
        ("v-linear_corr", "ellipse linear: correlation", ""))


def _colours(values, cmap: str = "viridis") -> tuple[list, float, float]:
    from matplotlib import colormaps
    from matplotlib.colors import to_hex

    v = np.asarray(values, dtype=float)
    lo, hi = float(v.min()), float(v.max())
    span = hi - lo if hi > lo else 1.0
    cm = colormaps[cmap]
    return [to_hex(cm((x - lo) / span)) for x in v], lo, hi


def map_page(study_name: str, s, radius_mm: float, r_max: float, n: int) -> str:
    """The whole page for a map kind's summary ``s`` (``analyses.map.MapSummary``)."""
    from ..propagate.landing import ellipse_polyline

    points = [{k: p[k] for k in KEYS} for p in s.points]
    colours, lo, hi = _colours([p["tip_error_mean_mm"] for p in points])
    for p, c in zip(points, colours, strict=True):
        p["colour"] = c
    m = s.landmarks
    disc = ellipse_polyline(m.disc_deg, radius_mm, [0.0, 0.0],
                            np.eye(2) * (np.radians(m.disc_radius_deg) * radius_mm) ** 2, 1.0)
    steps = np.diff(np.unique([180.0 - p["theta_deg"] for p in points]))
    data = {"study": study_name, "laterality": s.laterality, "samples": n,
            "threshold_mm": s.threshold_mm, "radius_mm": radius_mm, "r_max": r_max,
            "rings": [float(a) for a in s.grid.pole_angle_deg[1:]],
            "cell_deg": float(steps.min()) if steps.size else 5.0,
            "chi2_95": CHI2_2_95, "points": points,
            "offsets_deg": [float(o) for o in np.atleast_1d(m.offsets_deg)],
            "boundaries": {"reachable": s.boundaries.reachable,
                           "tilt_limit": s.boundaries.tilt_limit},
            "landmarks": {"fovea_deg": m.fovea_deg, "disc": disc,
                          "trocars_deg": m.trocars_deg, "main_trocar": m.main_trocar}}
    blob = json.dumps(data, allow_nan=False, separators=(",", ":")).replace("</", "<\\/")
    rows = "".join(f'<tr><th>{html.escape(label)}</th><td class="n" id="{i}"></td>'
                   f"<td>{html.escape(unit)}</td></tr>" for i, label, unit in ROWS)
    title = f"errorlab: {study_name}, interactive fundus map"
    meta = (f"{s.laterality.capitalize()} eye, robot at {m.side} o'clock; {len(points)} grid "
            f"points, each planned as its own target; {n:,} Monte Carlo samples per point. "
            f"Colour: expected tip error, {lo:.3g} (purple) to {hi:.3g} mm (yellow). Black "
            "line: visible-accessible boundary; dashed: eye-tilt limit; ★ fovea; circle: "
            "optic disc (schematic); dots at the rim: trocars (main filled). Blue ellipses: "
            "Monte Carlo 1σ and 95 % of the landing point; dashed: linearised. "
            "Projection: azimuthal equidistant about the posterior pole, seen from the "
            "microscope (12 o'clock up, 3 o'clock right).")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
            f"<h1>{html.escape(title)}</h1>\n<p class=\"meta\">{html.escape(meta)}</p>\n"
            '<div id="wrap"><div id="mapbox"></div><div><p id="hint">Hover over a grid point '
            "to see it; click to pin it.</p><table><tbody>"
            f"{rows}</tbody></table></div></div>\n"
            f'<script type="application/json" id="data">{blob}</script>\n'
            f"<script>{SCRIPT}</script>\n</body>\n</html>\n")
