"""Monte Carlo distributions: histograms of the outputs with the predicted and measured
mean +- SD."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ...outputs import MAIN, index
from .style import (
    BLACK,
    BLUE,
    FULL_WIDTH_IN,
    SKY,
    VERMILLION,
    axes_for,
    is_signed,
    legend_from,
    new_figure,
    output_label,
    output_unit,
    styled,
)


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


@styled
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
    ax = axes_for(ax, 2.2)
    unit = output_unit(output)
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
        if linear is not None and is_signed(output) and linear[1] and linear[1] > 0:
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


@styled
def distributions_figure(edges, counts, outputs: Mapping, comparison=None,
                         names: Sequence[str] = MAIN) -> Figure:
    """One row of plot_histogram panels for the θ2, θ4, Z and tip errors, at the
    report's full width.

    edges (K, nb + 1) and counts (K, nb + 2) in the outputs' order (MonteCarloResult's
    pooled_edges / pooled_counts); outputs: {name: OutputStats} (its mean, sd, linear,
    p_within); comparison: a ``Comparison`` with the seed's measured rows, or None.
    """
    rows = comparison.rows if comparison is not None else {}
    fig = new_figure(FULL_WIDTH_IN, 2.3)
    axs = np.atleast_1d(fig.subplots(1, max(len(names), 1))).ravel()
    for ax, name in zip(axs, names, strict=False):
        k = index(name)
        o = outputs[name]
        row = rows.get(name)
        plot_histogram(edges[k], counts[k], output=name,
                       seed=(row.seed_mean, row.seed_sd) if row is not None else None,
                       predicted=(o.mean, o.sd),
                       linear=(o.linear.mean, o.linear.sd) if o.linear is not None else None,
                       p_within=o.p_within if not is_signed(name) else None, ax=ax)
    for ax in axs[len(names):]:
        ax.set_axis_off()
    legend_from(fig, axs)
    return fig
