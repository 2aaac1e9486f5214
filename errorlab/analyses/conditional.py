"""Tolerances with the other sources held at their current values.

The question a researcher asks is often "what SD of this source keeps the tip within
0.5 mm at 90 %, with everything else as it is?". ``conditional_sd`` answers it for a
group of sources (one, or several scaled together by one factor): the largest common
scale s of their spreads (each at least at its floor) for which the full model meets the
spec on the study's common random numbers with a margin of 2 standard errors
(``allocation.mc_meets``), found by bisection and verified on fresh draws (Wilson
interval). When even the group at its floors (0 without one) fails, no SD suffices; the
sources that block it are then named: the others, largest first-order contribution
(sum over targets and outputs of (J_i sigma_i / limit)^2, ``allocation.
allocation_weights``) first, are set to their floors one at a time until the spec can be
met, with P(spec) after each.

``probability_curves``: P(spec) against each source's SD (as a multiple of its current
SD), the others held, from the same draws (so every curve passes through the current
budget's P at 1).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .allocation import (
    Search,
    Spec,
    Verification,
    allocation_weights,
    bisect,
    mc_meets,
    meets,
    verify,
    wilson,
)

CURVE_SCALES = (0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0)


class Blocking(NamedTuple):
    source: str
    probability: float  # P(spec) with it and the sources before it at their floors


class Conditional(NamedTuple):
    """The largest SD of a group of sources with the others at their current SDs."""

    spec: str
    sources: list
    current_sd: dict  # {source: SD}
    floor: dict  # {source: floor}
    scale: float  # allowed SD / current SD, common to the group (inf: cannot break it)
    allowed_sd: dict  # {source: SD} (0 where none suffices)
    feasible: bool  # some SD of the group (at least its floors) meets the spec
    probability_at_floor: float  # P(spec) with the group at its floors, others current
    ci_at_floor: list
    blocking: list  # [Blocking]: only when no SD suffices
    blocked_even_at_floors: bool  # every other source at its floor still fails
    verification: Verification | None  # at the allowed SDs, on fresh draws
    answer: str  # one sentence


def _indices(search: Search, group) -> np.ndarray:
    return np.array([search.names.index(n) for n in group])


def _contribution(search: Search, spec: Spec) -> np.ndarray:
    """First-order share of every source in the spec's outputs: sum (J sigma / limit)^2."""
    ev = search.ev
    w = allocation_weights(ev.lin, spec, search.names, ev.cols, search.costs, "equal")
    a = np.where(np.isfinite(w) & (w > 0), 1.0 / np.where(np.isfinite(w), w, 1.0) ** 2, 0.0)
    return a * ev.base_sd**2


def _blocking(search: Search, spec: Spec, idx, floors) -> tuple[list, bool]:
    order = [i for i in np.argsort(-_contribution(search, spec)) if i not in set(idx)]
    scales = np.ones(len(search.names))
    scales[idx] = floors[idx]
    out = []
    for i in order:
        scales[i] = floors[i]
        k, n = search.ev.mc_pass(spec, scales)
        out.append(Blocking(search.names[i], k / n))
        if meets(spec, k, n):  # the same run's counts (mc_meets would run it again)
            return out, False
    return out, True


def _answer(c: Conditional, probability: float, label: str) -> str:
    who = " and ".join(c.sources)
    one = len(c.sources) == 1
    if not c.feasible:
        names = ", ".join(b.source for b in c.blocking)
        at = "at its floor" if any(c.floor.values()) else ("at zero" if one else "all at zero")
        text = (f"{label}: no SD of {who} is enough with the other sources at their current "
                f"SDs; P = {c.probability_at_floor:.1%} even with {who} {at}. Blocking: "
                f"{names}")
        if c.blocked_even_at_floors:
            return text + " (the spec fails even with every source at its floor)."
        p = c.blocking[-1].probability
        return text + (f" (with these also at their floors, 0 where none is stated, "
                       f"P = {p:.1%}).")
    if not np.isfinite(c.scale):
        return f"{label}: {who} cannot break the spec alone (any SD, the others held)."
    sds = ", ".join(f"{n} <= {c.allowed_sd[n]:.3g}" for n in c.sources)
    v = c.verification
    return (f"{label}: with the other sources at their current SDs, {sds} ({c.scale:.2g} x the "
            f"current SD{'' if one else 's'}); verified at {v.probability:.1%} "
            f"[{v.ci_low:.1%}, {v.ci_high:.1%}] (spec {probability:.0%}).")


def conditional_sd(search: Search, spec: Spec, group, x_fresh) -> Conditional:
    """The largest SD of ``group`` (names) with the others at their current SDs."""
    ev = search.ev
    idx = _indices(search, group)
    floors = search.floor_scales
    m = len(search.names)

    def scales(s):
        x = np.ones(m)
        x[idx] = np.maximum(s, floors[idx])
        return x

    k0, n0 = ev.mc_pass(spec, scales(0.0))
    feasible = meets(spec, k0, n0)  # the same run's counts
    scale, blocking, hopeless, verification = 0.0, [], False, None
    if feasible:
        scale = bisect(lambda s: mc_meets(ev, spec, scales(s)), iters=30, rtol=1e-3,
                       factor=2.0)
        if np.isfinite(scale):
            verification = verify(search, spec, scales(scale), x_fresh)
    else:
        blocking, hopeless = _blocking(search, spec, idx, floors)
    current = {n: float(ev.base_sd[i]) for n, i in zip(group, idx, strict=True)}
    allowed = {n: float(max(scale, floors[i]) * ev.base_sd[i]) if feasible else 0.0
               for n, i in zip(group, idx, strict=True)}
    c = Conditional(spec.label, list(group), current,
                    {n: float(search.floors[i]) for n, i in zip(group, idx, strict=True)},
                    float(scale), allowed, bool(feasible), k0 / n0, list(wilson(k0, n0)),
                    blocking, hopeless, verification, "")
    return c._replace(answer=_answer(c, spec.probability, spec.label))


class ProbabilityCurves(NamedTuple):
    """P(spec) against the SD of each source (a multiple of its current SD), the others
    held at their current SDs, on the study's common random numbers."""

    scales: list  # SD / current SD
    samples: int
    current_sd: dict  # {source: SD}
    unit: dict  # {source: unit}
    floor: dict  # {source: floor}
    specs: list  # [{"label", "probability"}]
    probability: dict  # {spec label: {source: [P per scale]}}


def probability_curves(search: Search, specs, scales=CURVE_SCALES) -> ProbabilityCurves:
    """``ProbabilityCurves`` of every source for every spec (one model evaluation per
    source and scale serves all specs)."""
    ev = search.ev
    m = len(search.names)
    prob = {sp.label: {} for sp in specs}
    for i, name in enumerate(search.names):
        rows = {sp.label: [] for sp in specs}
        for s in scales:
            x = np.ones(m)
            x[i] = s
            for sp in specs:  # one run per scales: the counts of every spec (mc_pass)
                k, n = ev.mc_pass(sp, x)
                rows[sp.label].append(k / n)
        for sp in specs:
            prob[sp.label][name] = rows[sp.label]
    return ProbabilityCurves(list(scales), int(ev.x0.shape[0]),
                             {n: float(v) for n, v in zip(search.names, ev.base_sd, strict=True)},
                             dict(search.units),
                             {n: float(f) for n, f in zip(search.names, search.floors,
                                                          strict=True)},
                             [{"label": sp.label, "probability": sp.probability}
                              for sp in specs], prob)
