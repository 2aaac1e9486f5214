"""Figures of a study: one ``plot_x(data..., ax=None) -> Axes`` per kind of plot.

Plotting is kept apart from computation: every function takes numbers the runner has
already computed (histogram counts, fitted lines, indices, ...) and only draws them.
With ``ax=None`` a new figure sized for a journal column (``COLUMN_WIDTH_IN`` = 3.5 in)
is made; an existing Axes is drawn into instead. Figures are made with
``matplotlib.figure.Figure`` directly (no pyplot, no display): saving them uses the
Agg renderer for PNG and the PDF backend for papers (``save_figure``).

Every function draws under ``STYLE`` (fonts 7-7.5 pt, thin lines, TrueType fonts
embedded in PDFs). The ``*_figure`` functions compose several panels into the
figures the report writes.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib as mpl
import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.ticker import MaxNLocator

from ..propagate.problem import OUTPUT_UNITS, OUTPUTS

COLUMN_WIDTH_IN = 3.5
DPI = 200
STYLE = {
    "font.family": "DejaVu Sans",
    "mathtext.fontset": "dejavusans",
    "axes.formatter.use_mathtext": False,
    "axes.unicode_minus": True,
    "font.size": 7.5,
    "axes.labelsize": 7.5,
    "axes.titlesize": 7.5,
    "figure.titlesize": 7.5,
    "xtick.labelsize": 7.0,
    "ytick.labelsize": 7.0,
    "legend.fontsize": 7.0,
    "legend.title_fontsize": 7.0,
    "legend.frameon": False,
    "legend.handlelength": 1.8,
    "axes.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.titlepad": 3.0,
    "axes.labelpad": 2.0,
    "lines.linewidth": 1.0,
    "lines.markersize": 3.0,
    "patch.linewidth": 0.6,
    "xtick.major.width": 0.6,
    "ytick.major.width": 0.6,
    "xtick.major.size": 2.5,
    "ytick.major.size": 2.5,
    "xtick.major.pad": 2.0,
    "ytick.major.pad": 2.0,
    "grid.linewidth": 0.4,
    "pdf.fonttype": 42,
    "ps.fonttype": 42,
    "savefig.dpi": DPI,
}
# Okabe-Ito colours (colour-blind safe).
BLUE, ORANGE, VERMILLION, GREEN, SKY, PURPLE, YELLOW, BLACK = (
    "#0072B2", "#E69F00", "#D55E00", "#009E73", "#56B4E9", "#CC79A7", "#F0E442", "#000000")
CYCLE = (BLUE, ORANGE, GREEN, VERMILLION, PURPLE, SKY, "#999999", BLACK, YELLOW)
LINESTYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 3)))
MARKERS = ("o", "s", "^", "v", "D", "P", "X", "<", ">")

OUTPUT_LABEL = {
    "theta2_deg": "θ₂ error", "theta4_deg": "θ₄ error",
    "depth_mm": "Z error", "tip_error_mm": "tip error", "tip_gap_mm": "tip gap",
    "visible_centre_error_mm": "visible-centre error",
}
NOISE = 1e-9  # relative size below which a contribution or slope is rounding noise
FLAT = 1e-9  # deg or mm: a swept error below this everywhere is rounding noise
SIGNED = ("theta2_deg", "theta4_deg", "depth_mm", "tip_gap_mm")
# The seed's numbering of its error sources (Discussion, Fig. errorsourse).
SEED_LABEL = {"trocar_roll_deg": "4a", "trocar_yaw_deg": "4b"}


def _styled(fn):
    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with mpl.rc_context(STYLE):
            return fn(*args, **kwargs)
    return wrapper


def new_figure(width_in: float = COLUMN_WIDTH_IN, height_in: float = 2.4) -> Figure:
    """A figure without pyplot (nothing is displayed), laid out by constrained layout."""
    with mpl.rc_context(STYLE):
        fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)  # renders PNGs (and measures text) without any GUI backend
    return fig


def _axes(ax: Axes | None, height_in: float = 2.4, polar: bool = False) -> Axes:
    if ax is not None:
        if polar and getattr(ax, "name", "") != "polar":
            raise ValueError("this plot needs a polar Axes (projection='polar')")
        return ax
    fig = new_figure(COLUMN_WIDTH_IN, height_in)
    return fig.add_subplot(projection="polar" if polar else None)


def png_width_px(path: Path) -> int:
    """Pixel width of a PNG file (from its IHDR chunk)."""
    with open(path, "rb") as f:
        head = f.read(24)
    return int.from_bytes(head[16:20], "big")


def save_figure(fig: Figure, path_stem: Path, pad_inches: float = 0.03) -> list[Path]:
    """Write ``path_stem``.png (for pages) and .pdf (for papers), cropped to the tight
    bounding box of everything drawn (``bbox_inches="tight"``), so no text is clipped."""
    path_stem = Path(path_stem)
    path_stem.parent.mkdir(parents=True, exist_ok=True)
    png = path_stem.with_name(f"{path_stem.name}.png")
    pdf = path_stem.with_name(f"{path_stem.name}.pdf")
    if not hasattr(fig.canvas, "get_renderer"):
        FigureCanvasAgg(fig)
    with mpl.rc_context(STYLE):
        fig.savefig(png, dpi=DPI, bbox_inches="tight", pad_inches=pad_inches,
                    metadata={"Software": None})
        # The layout is done and the tight box known: reuse both for the PDF instead of
        # laying out and drawing the figure twice more.
        bbox = fig.get_tightbbox(fig.canvas.get_renderer()).padded(pad_inches)
        fig.set_layout_engine("none")
        fig.savefig(pdf, bbox_inches=bbox,
                    metadata={"Creator": None, "Producer": None, "CreationDate": None})
    return [png, pdf]


def output_label(output: str, unit: bool = True) -> str:
    label = OUTPUT_LABEL.get(output, output)
    return f"{label} ({OUTPUT_UNITS.get(output, '')})" if unit else label


def source_label(name: str, seed_number: int | str | None = None) -> str:
    """'trocar_roll_deg' -> '(4a) trocar roll': the unit suffix dropped, the seed's
    error number in front where known."""
    base = name
    for suffix in ("_deg", "_mm", "_percent"):
        if base.endswith(suffix):
            base = base[: -len(suffix)]
    base = base.replace("_", " ")
    num = SEED_LABEL.get(name, seed_number)
    return f"({num}) {base}" if num is not None else base


def _source_unit(name: str) -> str:
    from ..sources import REGISTRY

    s = REGISTRY.get(name)
    return s.unit if s is not None else ""


def _seed_number(name: str):
    from ..sources import REGISTRY

    s = REGISTRY.get(name)
    return s.seed_error if s is not None else None


# ---------------------------------------------------------------------------------------
# Monte Carlo distributions


def rebin_histogram(edges, counts, n_bins: int = 48):
    """Merge a fine histogram (counts with an underflow and an overflow bin at the ends)
    into about ``n_bins`` bins over its occupied range.

    Returns (edges, density, fraction_under, fraction_over); density integrates to the
    fraction of samples inside the edges.
    """
    edges = np.asarray(edges, dtype=float)
    counts = np.asarray(counts, dtype=float)
    if counts.shape != (edges.size + 1,):
        raise ValueError(f"counts must have len(edges) + 1 = {edges.size + 1} entries "
                         f"(under/overflow at the ends), got {counts.shape}")
    total = counts.sum()
    if total <= 0:
        raise ValueError("the histogram is empty")
    inner = counts[1:-1]
    nz = np.flatnonzero(inner)
    under, over = counts[0] / total, counts[-1] / total
    if nz.size == 0:
        return edges[[0, -1]], np.zeros(1), under, over
    lo, hi = nz[0], nz[-1] + 1
    inner = inner[lo:hi]
    e = edges[lo:hi + 1]
    group = max(1, math.ceil(inner.size / n_bins))
    pad = (-inner.size) % group
    if pad:
        step = e[-1] - e[-2]
        inner = np.concatenate([inner, np.zeros(pad)])
        e = np.concatenate([e, e[-1] + step * np.arange(1, pad + 1)])
    merged = inner.reshape(-1, group).sum(axis=1)
    new_edges = e[::group]
    if new_edges.size == merged.size:
        new_edges = np.append(new_edges, e[-1])
    density = merged / (total * np.diff(new_edges))
    return new_edges, density, under, over


def _normal_pdf(x, mean, sd):
    return np.exp(-0.5 * ((x - mean) / sd) ** 2) / (sd * math.sqrt(2 * math.pi))


@_styled
def plot_histogram(edges, counts, *, output: str, seed: Sequence[float] | None = None,
                   predicted: Sequence[float] | None = None,
                   linear: Sequence[float] | None = None,
                   p_within: Mapping[str, float] | None = None, n_bins: int = 48,
                   ax: Axes | None = None) -> Axes:
    """Distribution of one output from its (pooled) histogram.

    edges (nb + 1,), counts (nb + 2,) with under/overflow at the ends; seed: the seed's
    measured (mean, sd), drawn as a band and a point with an error bar; predicted:
    errorlab's (mean, sd) as a point with an error bar; linear: the linearised (mean,
    sd), drawn as N(mean, sd) for signed outputs; p_within {threshold: P(|e| <= t)}
    as dotted lines.
    """
    ax = _axes(ax, 2.2)
    unit = OUTPUT_UNITS.get(output, "")
    e, dens, under, over = rebin_histogram(edges, counts, n_bins)
    span = e[-1] - e[0]
    scale = max(1.0, float(np.max(np.abs(e))))
    constant = span <= 1e-9 * scale or not np.any(dens > 0)
    peak = 1.0
    if constant:
        centre = 0.5 * (e[0] + e[-1])
        ax.text(0.5, 0.45, f"constant: {centre:.3g} {unit}\n(no source acts on it)",
                transform=ax.transAxes, ha="center", va="center", color="0.3")
        ax.set_yticks([])
    else:
        peak = float(dens.max())
        ax.stairs(dens, e, fill=True, color=SKY, alpha=0.45, lw=0, label="Monte Carlo")
        ax.stairs(dens, e, color=BLUE, lw=0.7)
        if linear is not None and output in SIGNED and linear[1] and linear[1] > 0:
            m, s = float(linear[0]), float(linear[1])
            x = np.linspace(min(e[0], m - 4 * s), max(e[-1], m + 4 * s), 301)
            ax.plot(x, _normal_pdf(x, m, s), color=BLACK, ls="--", lw=0.8,
                    label="linearised N(μ, σ)")
    x_lo, x_hi = (e[0], e[-1]) if not constant else (np.inf, -np.inf)
    if predicted is not None and predicted[0] is not None:
        m, s = float(predicted[0]), float(predicted[1] or 0.0)
        ax.errorbar([m], [1.15 * peak], xerr=[s], fmt="o", color=BLUE, ms=3.5, capsize=2,
                    elinewidth=0.9, label="errorlab mean ± SD")
        x_lo, x_hi = min(x_lo, m - s), max(x_hi, m + s)
    if seed is not None and seed[0] is not None:
        m, s = float(seed[0]), float(seed[1] or 0.0)
        ax.axvspan(m - s, m + s, color=VERMILLION, alpha=0.10, lw=0)
        ax.errorbar([m], [1.32 * peak], xerr=[s], fmt="s", color=VERMILLION, ms=3.5,
                    capsize=2, elinewidth=0.9, label="seed measured mean ± SD")
        x_lo, x_hi = min(x_lo, m - s), max(x_hi, m + s)
    lines = []
    for t, p in (p_within or {}).items():
        if p is None or constant:
            continue
        t = float(t)
        ax.axvline(t, color="0.35", ls=":", lw=0.8)
        lines.append(f"P(≤ {t:g} {unit}) = {p:.0%}")
        x_hi = max(x_hi, t)
    if under + over > 0:
        lines.append(f"{under + over:.2%} beyond range")
    if np.isfinite(x_lo) and x_hi > x_lo:
        pad = 0.04 * (x_hi - x_lo)
        ax.set_xlim(x_lo - pad, x_hi + pad)
    if not constant:
        # Room above the histogram for the mean +- SD bars and the notes.
        ax.set_ylim(0, (1.45 + 0.22 * len(lines) * bool(p_within)) * peak)
        ax.set_ylabel(f"density (1/{unit})")
    if lines:
        ax.text(0.98, 0.99, "\n".join(lines), transform=ax.transAxes, ha="right", va="top",
                fontsize=7, color="0.2", linespacing=1.25)
    ax.set_xlabel(output_label(output))
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.yaxis.set_major_locator(MaxNLocator(4))
    return ax


def _legend_from(fig: Figure, axes, ncol: int = 2, loc: str = "outside upper center"):
    handles, labels = {}, []
    for a in axes:
        for h, lab in zip(*a.get_legend_handles_labels(), strict=True):
            if lab not in handles and not lab.startswith("_"):
                handles[lab] = h
                labels.append(lab)
    if handles:
        fig.legend([handles[k] for k in labels], labels, loc=loc, ncol=ncol,
                   columnspacing=1.0, handletextpad=0.5)


@_styled
def distributions_figure(edges, counts, outputs: Mapping, comparison: Mapping | None = None,
                         names: Sequence[str] = ("theta2_deg", "theta4_deg", "depth_mm",
                                                 "tip_error_mm")) -> Figure:
    """2 x 2 panels of plot_histogram for theta2, theta4, Z and the tip error.

    edges (K, nb + 1) and counts (K, nb + 2) in OUTPUTS order (MonteCarloResult's
    pooled_edges / pooled_counts); outputs: summary["outputs"].
    """
    rows = (comparison or {}).get("rows", {})
    fig = new_figure(COLUMN_WIDTH_IN, 3.5)
    axs = fig.subplots(2, 2).ravel()
    for ax, name in zip(axs, names, strict=False):
        k = OUTPUTS.index(name)
        o = outputs.get(name, {})
        row = rows.get(name)
        lin = o.get("linear")
        plot_histogram(edges[k], counts[k], output=name,
                       seed=(row["seed_mean"], row["seed_sd"]) if row else None,
                       predicted=(o.get("mean"), o.get("sd")) if "mean" in o else None,
                       linear=(lin["mean"], lin["sd"]) if lin else None,
                       p_within=o.get("p_within") if name not in SIGNED else None, ax=ax)
    for ax in axs[len(names):]:
        ax.set_axis_off()
    _legend_from(fig, axs)
    return fig


# ---------------------------------------------------------------------------------------
# Linearised contributions


@_styled
def plot_tornado(contributions: Mapping[str, float], *, output: str, top: int = 10,
                 total: float | None = None, ax: Axes | None = None) -> Axes:
    """Horizontal bars of |J| sigma per source (largest on top) for one output.

    contributions {source: sd contribution in the output's unit}; total: the output's
    linearised SD, quoted in the panel.
    """
    items = sorted(((k, float(v)) for k, v in contributions.items()
                    if v is not None and float(v) > 0), key=lambda kv: -kv[1])
    if items:  # below 1e-9 of the largest is floating-point noise, not a sensitivity
        items = [kv for kv in items if kv[1] > NOISE * items[0][1]]
    shown = items[:top]
    ax = _axes(ax, 0.45 + 0.14 * max(len(shown), 2))
    unit = OUTPUT_UNITS.get(output, "")
    if not shown:
        ax.text(0.5, 0.5, "no source acts on this output", transform=ax.transAxes,
                ha="center", va="center", color="0.3")
        ax.set_yticks([])
    else:
        y = np.arange(len(shown))[::-1]
        vals = [v for _, v in shown]
        ax.barh(y, vals, height=0.7, color=BLUE)
        ax.set_yticks(y, [k for k, _ in shown])
        vmax = max(vals)
        for yi, v in zip(y, vals, strict=True):
            ax.text(v + 0.01 * vmax, yi, f"{v:.2g}", va="center", ha="left", fontsize=7)
        ax.set_xlim(0, 1.18 * vmax)
        ax.set_ylim(-0.6, len(shown) - 0.4)
    note = []
    if total is not None:
        note.append(f"linear SD {total:.3g} {unit}")
    if len(items) > len(shown):
        note.append(f"{len(items) - len(shown)} smaller not shown")
    # The note sits on its own line under the title (the left title's second line is
    # empty), so the two never overlap however long the source names are.
    ax.set_title(output_label(output, unit=False) + ("\n" if note else ""), loc="left")
    if note:
        ax.set_title("; ".join(note), loc="right", fontsize=7, color="0.3")
    ax.set_xlabel(f"SD contribution |J|σ ({unit})")
    ax.xaxis.set_major_locator(MaxNLocator(5))
    return ax


@_styled
def tornado_figure(outputs: Mapping, names: Sequence[str] = ("theta2_deg", "theta4_deg",
                                                             "depth_mm", "tip_error_mm"),
                   top: int = 10) -> Figure:
    """plot_tornado stacked for theta2, theta4, Z and the tip error (summary outputs'
    sensitivities[source]["sd_contribution"], the RMS over targets)."""
    data = []
    for name in names:
        o = outputs.get(name, {})
        sens = o.get("sensitivities", {})
        c = {k: v.get("sd_contribution") for k, v in sens.items()}
        vals = [float(v) for v in c.values() if v]
        n = sum(1 for v in vals if v > NOISE * max(vals)) if vals else 0
        data.append((name, c, (o.get("linear") or {}).get("sd"), min(max(n, 1), top)))
    heights = [0.62 + 0.13 * n for *_, n in data]
    fig = new_figure(COLUMN_WIDTH_IN, sum(heights) + 0.1)
    axs = fig.subplots(len(data), 1, height_ratios=heights)
    for ax, (name, c, total, _) in zip(np.atleast_1d(axs), data, strict=True):
        plot_tornado(c, output=name, total=total, top=top, ax=ax)
    return fig


# ---------------------------------------------------------------------------------------
# Convergence of the mean


@_styled
def plot_convergence(rows: Sequence[Mapping], *, output: str, ax: Axes | None = None) -> Axes:
    """Error of the mean vs the number of samples (log-log), one line per sampler, with
    an N^(-1/2) reference through the first random point. rows: summary["convergence"]
    ({sampler, samples, rmse_<output>})."""
    ax = _axes(ax, 2.2)
    key = f"rmse_{output}"
    unit = OUTPUT_UNITS.get(output, "")
    samplers = list(dict.fromkeys(r["sampler"] for r in rows))
    drew = False
    ref_line = None
    for i, s in enumerate(samplers):
        pts = sorted((r["samples"], r.get(key)) for r in rows if r["sampler"] == s)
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
        ns = sorted({int(r["samples"]) for r in rows})
        ax.set_xticks(ns, [f"{n:g}" for n in ns], rotation=45)
        ax.minorticks_off()
        ax.yaxis.set_major_formatter(mpl.ticker.FuncFormatter(_power_of_ten))
        ax.yaxis.set_minor_locator(mpl.ticker.LogLocator(subs="auto"))
        ax.yaxis.set_minor_formatter(mpl.ticker.NullFormatter())
    else:
        ax.text(0.5, 0.5, "error of the mean is zero\n(constant output)",
                transform=ax.transAxes, ha="center", va="center", color="0.3")
    ax.set_xlabel("samples N")
    ax.set_ylabel(f"RMS error of mean ({unit})")
    ax.set_title(output_label(output, unit=False), loc="left")
    return ax


@_styled
def convergence_figure(rows: Sequence[Mapping], names: Sequence[str] = (
        "theta2_deg", "theta4_deg", "depth_mm", "tip_error_mm")) -> Figure:
    fig = new_figure(COLUMN_WIDTH_IN, 3.6)
    axs = fig.subplots(2, 2).ravel()
    for ax, name in zip(axs, names, strict=False):
        plot_convergence(rows, output=name, ax=ax)
    for ax in axs[len(names):]:
        ax.set_axis_off()
    _legend_from(fig, axs, ncol=4)
    return fig


# ---------------------------------------------------------------------------------------
# One-at-a-time sweeps (the seed's Fig. errorsourse)

JOINT_COLOUR = {"theta2_deg": BLUE, "theta4_deg": VERMILLION, "depth_mm": GREEN}
JOINT_SEED_NAME = {"theta2_deg": "t2 (θ₂)", "theta4_deg": "t4 (θ₄)",
                   "depth_mm": "Z"}


def _target_label(theta, phi) -> str:
    return f"({theta:g}°, {phi:g}°)"


@_styled
def plot_sweep(table, fits, source: str, *, outputs: Sequence[str] = ("theta2_deg",
                                                                       "theta4_deg"),
               ax: Axes | None = None) -> Axes:
    """Input error vs joint error for one swept source: the computed points and the
    least-squares lines, one colour per joint (t2, t4 as the seed labels them, or Z)
    and one line style per target.

    table: the long sweep table (source, value, target, theta_deg, phi_deg, outputs...);
    fits: the fit table (source, target, output, slope, intercept, ...).
    """
    ax = _axes(ax, 2.0)
    sub = table[table["source"] == source]
    fsub = fits[fits["source"] == source] if fits is not None else None
    targets = list(dict.fromkeys(sub["target"]))
    x_all = sub["value"].to_numpy(dtype=float)
    xs = np.linspace(x_all.min(), x_all.max(), 2) if x_all.size else np.zeros(2)
    for j, t in enumerate(targets):
        g = sub[sub["target"] == t].sort_values("value")
        for out in outputs:
            c = JOINT_COLOUR.get(out, CYCLE[j % len(CYCLE)])
            ax.plot(g["value"], g[out], ls="none", marker=MARKERS[j % len(MARKERS)], ms=2.2,
                    mfc="none", mew=0.6, color=c)
            f = None
            if fsub is not None:
                f = fsub[(fsub["target"] == t) & (fsub["output"] == out)]
            if f is not None and len(f):
                ax.plot(xs, f["slope"].iloc[0] * xs + f["intercept"].iloc[0], color=c,
                        ls=LINESTYLES[j % len(LINESTYLES)], lw=0.9)
    ax.axhline(0, color="0.8", lw=0.5, zorder=0)
    ys = sub[list(outputs)].to_numpy(dtype=float) if len(sub) else np.zeros(1)
    if np.nanmax(np.abs(ys)) < FLAT:  # rounding noise only: do not magnify it
        ax.set_ylim(-1, 1)
        ax.text(0.5, 0.8, "no effect (|error| < 1e-9)", transform=ax.transAxes,
                ha="center", va="center", fontsize=7, color="0.3")
    ax.set_title(source_label(source, _seed_number(source)), loc="left")
    ax.set_xlabel(f"input error ({_source_unit(source)})")
    units = {OUTPUT_UNITS.get(o, "") for o in outputs}
    what = "joint error" if set(outputs) <= {"theta2_deg", "theta4_deg"} else (
        "Z error" if tuple(outputs) == ("depth_mm",) else "error")
    ax.set_ylabel(f"{what} ({'/'.join(sorted(units))})")
    ax.xaxis.set_major_locator(MaxNLocator(5))
    ax.yaxis.set_major_locator(MaxNLocator(5))
    return ax


def sweep_legend_handles(table, outputs: Sequence[str]):
    handles = [Line2D([], [], color=JOINT_COLOUR.get(o, BLACK), lw=1.2,
                      label=JOINT_SEED_NAME.get(o, o)) for o in outputs]
    tg = table.drop_duplicates("target")[["target", "theta_deg", "phi_deg"]]
    for j, (_, r) in enumerate(tg.iterrows()):
        handles.append(Line2D([], [], color="0.2", ls=LINESTYLES[j % len(LINESTYLES)],
                              marker=MARKERS[j % len(MARKERS)], ms=2.5, mfc="none",
                              label="target " + _target_label(r["theta_deg"], r["phi_deg"])))
    return handles


@_styled
def sweep_figure(table, fits, sources: Sequence[str] | None = None,
                 outputs: Sequence[str] = ("theta2_deg", "theta4_deg")) -> Figure:
    """One plot_sweep panel per source in a 2-column grid; the legend (joints by
    colour, targets by line style) fills the free cell or sits below."""
    sources = list(sources or dict.fromkeys(table["source"]))
    n = len(sources)
    ncol = 2 if n > 1 else 1
    nrow = math.ceil((n + 1) / ncol) if ncol > 1 else 1
    fig = new_figure(COLUMN_WIDTH_IN, 0.3 + 1.45 * nrow)
    axs = np.atleast_1d(fig.subplots(nrow, ncol)).ravel()
    for ax, s in zip(axs, sources, strict=False):
        plot_sweep(table, fits, s, outputs=outputs, ax=ax)
    for i, ax in enumerate(axs):
        if i % ncol and i < n:
            ax.set_ylabel("")
    free = axs[n:]
    for ax in free:
        ax.set_axis_off()
    handles = sweep_legend_handles(table, outputs)
    if len(free):
        free[0].legend(handles=handles, loc="center", handlelength=2.6, borderaxespad=0)
    else:
        fig.legend(handles=handles, loc="outside lower center", ncol=3, handlelength=2.6)
    return fig


# ---------------------------------------------------------------------------------------
# Sobol' indices


def select_sobol_sources(indices: Mapping[str, Mapping], min_total: float = 0.005,
                         top: int = 10) -> tuple[list[str], int]:
    """Sources with total index > min_total, largest first, at most ``top`` (the top
    ``top`` if none passes); returns (names, number left out)."""
    ranked = sorted(indices, key=lambda s: -(indices[s].get("total") or 0.0))
    keep = [s for s in ranked if (indices[s].get("total") or 0.0) > min_total][:top]
    if not keep:
        keep = ranked[:top]
    return keep, len(ranked) - len(keep)


@_styled
def plot_sobol(indices: Mapping[str, Mapping], *, output: str, min_total: float = 0.005,
               top: int = 10, ax: Axes | None = None) -> Axes:
    """First-order and total Sobol' indices with their bootstrap intervals, one pair of
    bars per source (sources as in select_sobol_sources).

    indices: {source: {first, first_ci [lo, hi], total, total_ci}}.
    """
    keep, left = select_sobol_sources(indices, min_total, top)
    ax = _axes(ax, 0.5 + 0.2 * max(len(keep), 2))
    y = np.arange(len(keep))[::-1].astype(float)
    h = 0.38
    hi_all = 1.0
    lo_all = 0.0
    for off, key, colour, label in ((h / 2, "first", SKY, "first-order index"),
                                    (-h / 2, "total", BLUE, "total index")):
        vals = np.array([indices[s].get(key) or 0.0 for s in keep], dtype=float)
        ci = np.array([indices[s].get(f"{key}_ci") or [np.nan, np.nan] for s in keep],
                      dtype=float).reshape(-1, 2)
        err = np.vstack([np.clip(vals - ci[:, 0], 0, None), np.clip(ci[:, 1] - vals, 0, None)])
        err = np.nan_to_num(err)
        ax.barh(y + off, vals, height=h, color=colour, label=label,
                xerr=err if len(keep) else None,
                error_kw={"elinewidth": 0.7, "capsize": 1.5, "ecolor": "0.2"})
        if len(keep):
            hi_all = max(hi_all, float(np.nanmax(vals + err[1])))
            lo_all = min(lo_all, float(np.nanmin(vals - err[0])))
    ax.set_yticks(y, keep)
    ax.set_xlim(min(-0.05, lo_all - 0.02), max(1.05, hi_all + 0.02))
    ax.axvline(0, color="0.5", lw=0.5)
    ax.set_xlabel("Sobol' index (fraction of variance)")
    ax.set_title(output_label(output, unit=False) + ("\n" if left else ""), loc="left")
    if left:
        ax.set_title(f"{left} more with total ≤ {min_total:g}", loc="right", fontsize=7,
                     color="0.3")
    if len(keep):
        ax.set_ylim(-0.6, len(keep) - 0.4)
    return ax


@_styled
def sobol_figure(indices: Mapping[str, Mapping], names: Sequence[str] | None = None,
                 min_total: float = 0.005, top: int = 10) -> Figure:
    names = [n for n in (names or indices) if n in indices]
    counts = [max(len(select_sobol_sources(indices[n], min_total, top)[0]), 1) for n in names]
    heights = [0.55 + 0.2 * c for c in counts]
    fig = new_figure(COLUMN_WIDTH_IN, sum(heights) + 0.3)
    axs = np.atleast_1d(fig.subplots(len(names), 1, height_ratios=heights))
    for ax, n in zip(axs, names, strict=True):
        plot_sobol(indices[n], output=n, min_total=min_total, top=top, ax=ax)
    _legend_from(fig, axs[:1], ncol=2)
    return fig


# ---------------------------------------------------------------------------------------
# Tolerances


def _finite(x) -> float | None:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


@_styled
def plot_tolerance_curves(curves: Mapping, current_sd: Mapping[str, float], *,
                          ax: Axes | None = None) -> Axes:
    """Allowed SD of each source (alone) vs the spec limit, normalised by the source's
    current SD, so that sources of different units share one axis and the line at 1
    reads directly: below it the source must be made more precise than it is now.

    curves: {"output", "probability", "limits": [...], "sources": {source: [allowed sd
    per limit]}, "unit": {source: unit}}; current_sd {source: current SD}. Sources
    without a current SD, or whose allowed SD is unbounded at every limit, are left out.
    """
    ax = _axes(ax, 4.0)
    limits = np.asarray(curves.get("limits", []), dtype=float)
    out = curves.get("output", "")
    ratios = {}
    for i, (s, vals) in enumerate(curves.get("sources", {}).items()):
        cur = _finite(current_sd.get(s))
        if not cur or cur <= 0:
            continue
        r = np.array([(_finite(v) if _finite(v) is not None else np.nan) for v in vals]) / cur
        if np.any(np.isfinite(r) & (r > 0)):
            ratios[s] = (i, r)
    order = sorted(ratios, key=lambda s: np.nanmin(ratios[s][1]))
    for j, s in enumerate(order):
        _, r = ratios[s]
        ok = np.isfinite(r) & (r > 0)
        ax.plot(limits[ok], r[ok], color=CYCLE[j % len(CYCLE)],
                ls=LINESTYLES[(j // len(CYCLE)) % len(LINESTYLES)],
                marker=MARKERS[j % len(MARKERS)], ms=2.5, label=s)
    ax.axhline(1.0, color="0.3", lw=0.8, ls="--", label="allowed = current SD")
    vals = np.concatenate([r[np.isfinite(r) & (r > 0)] for _, r in ratios.values()]) \
        if ratios else np.array([1.0])
    if vals.max() / max(vals.min(), 1e-300) > 10:
        ax.set_yscale("log")
        _plain_log_ticks(ax.yaxis, min(vals.min(), 1.0), max(vals.max(), 1.0))
    if limits.size > 1 and limits.min() > 0 and limits.max() / limits.min() > 4:
        ax.set_xscale("log")
        _plain_log_ticks(ax.xaxis, limits.min(), limits.max())
    parts = [o.strip() for o in str(out).split(" and ") if o.strip()]
    names = " and ".join(f"|{output_label(o, unit=False)}|" for o in parts)
    unit = "/".join(dict.fromkeys(OUTPUT_UNITS.get(o, "?") for o in parts))
    ax.set_xlabel(f"spec limit on {names} ({unit})")
    ax.set_ylabel("allowed SD / current SD")
    p = curves.get("probability")
    if p is not None:
        ax.set_title(f"each source alone, P(within limit) ≥ {p:g}", loc="left")
    if order:
        ax.legend(**_below(ax, 0.36), ncol=2, handlelength=2.4, columnspacing=1.0)
    return ax


def _below(ax: Axes, inches: float) -> dict:
    """Legend keywords placing it centred ``inches`` below the bottom of the axes."""
    offset = mpl.transforms.ScaledTranslation(0, -inches, ax.figure.dpi_scale_trans)
    return {"loc": "upper center", "bbox_to_anchor": (0.5, 0.0),
            "bbox_transform": ax.transAxes + offset}


_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def _power_of_ten(v, _pos=None) -> str:
    """10⁻³ in plain Unicode (no mathtext: PDFs then embed a single font)."""
    if v <= 0:
        return ""
    k = math.log10(v)
    if abs(k - round(k)) > 1e-9:
        return f"{v:g}"
    return "10" + str(int(round(k))).translate(_SUPERSCRIPT)


def _plain_log_ticks(axis, lo: float, hi: float):
    """Ticks 1, 2, 5 x 10^k between lo and hi, written as plain numbers."""
    ks = range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
    ticks = [m * 10.0**k for k in ks for m in (1, 2, 5) if lo / 1.5 <= m * 10.0**k <= hi * 1.5]
    if len(ticks) > 7:
        ticks = [t for t in ticks if round(t / 10 ** math.floor(math.log10(t))) in (1, 5)]
    if len(ticks) > 7:
        ticks = [t for t in ticks if round(t / 10 ** math.floor(math.log10(t))) == 1]
    axis.set_major_locator(mpl.ticker.FixedLocator(ticks))
    axis.set_major_formatter(mpl.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(mpl.ticker.NullFormatter())


@_styled
def plot_allocation(specs: Sequence[Mapping], *, ax: Axes | None = None) -> Axes:
    """Factor current SD / allocated SD per source for each spec (log scale, one bar
    per spec and source); beyond the line at 1 the source must be made more precise.

    specs: summary["tolerance"]["specs"] ({label, allocation: {source: {current_sd,
    mc_sd, linear_sd, factor, ...}}}).
    """
    sources = list(dict.fromkeys(s for sp in specs for s in sp.get("allocation", {})))

    def factor(a):
        f = _finite(a.get("factor"))
        if f is None:
            cur = _finite(a.get("current_sd"))
            alloc = _finite(a.get("mc_sd")) or _finite(a.get("linear_sd"))
            f = cur / alloc if cur and alloc else None
        return f

    worst = {s: max([factor(sp["allocation"][s]) or 0.0 for sp in specs
                     if s in sp.get("allocation", {})] or [0.0]) for s in sources}
    sources.sort(key=lambda s: -worst[s])
    n_spec = max(len(specs), 1)
    ax = _axes(ax, 0.6 + 0.12 * n_spec * max(len(sources), 2))
    y = np.arange(len(sources))[::-1].astype(float)
    h = 0.8 / n_spec
    vals_all = []
    for k, sp in enumerate(specs):
        alloc = sp.get("allocation", {})
        vals = np.array([factor(alloc[s]) if s in alloc and factor(alloc[s]) else np.nan
                         for s in sources], dtype=float)
        vals_all.extend(v for v in vals if np.isfinite(v) and v > 0)
        off = (n_spec - 1) / 2 * h - k * h
        if n_spec == 1:
            colours = [VERMILLION if v > 1 else BLUE for v in np.nan_to_num(vals)]
        else:
            colours = CYCLE[k % len(CYCLE)]
        # Bars grow from the line at 1: right of it the source must improve by the factor.
        v = np.where(np.isfinite(vals) & (vals > 0), vals, 1.0)
        ax.barh(y + off, v - 1.0, height=h * 0.9, left=1.0, color=colours,
                label=sp.get("label", f"spec {k + 1}"))
    ax.set_xscale("log")
    if vals_all:
        lo, hi = min(vals_all + [1.0]), max(vals_all + [1.0])
        ax.set_xlim(lo / 1.6, hi * 1.6)
        _plain_log_ticks(ax.xaxis, lo / 1.6, hi * 1.6)
    ax.axvline(1.0, color=BLACK, lw=0.9)
    ax.set_yticks(y, sources)
    if len(sources):
        ax.set_ylim(-0.6, len(sources) - 0.4)
    ax.set_xlabel("current SD / allocated SD")
    ax.text(1.0, 1.0, "  must improve →", transform=ax.get_xaxis_transform(), ha="left",
            va="bottom", fontsize=7, color=VERMILLION)
    ax.text(1.0, 1.0, "← has margin  ", transform=ax.get_xaxis_transform(), ha="right",
            va="bottom", fontsize=7, color=BLUE)
    below = _below(ax, 0.32)
    if n_spec > 1:
        ax.legend(**below)
    else:
        ax.legend(handles=[Patch(color=VERMILLION, label="must improve (> 1)"),
                           Patch(color=BLUE, label="meets now (≤ 1)")], **below)
    return ax


# ---------------------------------------------------------------------------------------
# Fundus maps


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


@_styled
def plot_fundus_map(table, column: str, *, label: str, cmap: str = "viridis",
                    vmin: float | None = None, vmax: float | None = None,
                    boundaries: bool = True, ax: Axes | None = None) -> Axes:
    """A fundus map of ``column`` in a polar projection: angle = the clock angle phi (0
    at 12 o'clock, top; 90 deg at 3 o'clock, right; clockwise), radius = 180 - theta
    (deg from the posterior pole). With ``boundaries`` the visible-accessible region
    (``reachable``) and the tilt limit (``tilt_limited``) are drawn as contours.

    table: columns theta_deg, phi_deg, column (and reachable, tilt_limited).
    """
    ax = _axes(ax, 3.2, polar=True)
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
        ax.legend(handles=handles, **_below(ax, 0.3), ncol=1)
    return ax

