"""Tolerance requirements: the search behind the tolerance kind.

A spec bounds one or more error outputs jointly, e.g. "tip_error_mm <= 0.5 mm with
probability >= 95 %" or "|theta2_error_deg| <= 1 and |theta4_error_deg| <= 1 at 95 %".
The spec must hold at every target of the study (the worst target decides).

Every tolerance is a spread of a source's distribution about its centre: a scale s
applied as x = centre + s (x0 - centre) to draws x0 of the study's distribution
(for a normal, sd -> s sd; for a uniform, the half-width -> s half-width). So the
same base draws serve every candidate tolerance (common random numbers: one compiled
model, monotone estimates).

1. Linear model. With J from ``linearise``, an output is y = y0 + J (x - x0) and the
   tip error |d0 + J_d (x - x0)|. P(spec) under the linear model is exact for one
   signed output (a normal with SD sqrt(J Sigma J^T)); for norms and joint specs it is
   estimated on 20 000 fixed Gaussian surrogate draws. Sources are treated as normal
   with their SD (an approximation for uniform ones). The largest scale that meets the
   spec is found by bisection (``single_source_sd``).
2. Allocation across all sources (``allocate``): equal contribution (sigma_i
   proportional to 1 / sqrt(a_i), with a_i = sum over targets and outputs of
   (J_i / limit)^2, so every source adds the same share of the root-sum-square) or
   weighted by a cost c_i per source (the cost of a tolerance taken as c_i / sigma_i;
   minimising sum c_i / sigma_i at fixed sum a_i sigma_i^2 gives sigma_i proportional to
   (c_i / a_i)^(1/3)); then one common scale by bisection on the linear model.
3. Monte Carlo check: the full model on the allocated tolerances; the common scale is
   corrected by bisection on Monte Carlo estimates (target probability p + 2 standard
   errors), and a final verification run with fresh draws reports P(spec) with its
   Wilson 95 % interval (``verify``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..model.scene import PERTURBATION_FIELDS
from ..outputs import BY_NAME, OUTPUT_NAMES, index
from ..propagate.linear import NORMS, source_covariance
from ..propagate.montecarlo import perturbation_samples
from ..propagate.problem import Problem


class Spec(NamedTuple):
    outputs: tuple[str, ...]
    limits: tuple[float, ...]
    probability: float

    @property
    def label(self) -> str:
        parts = [f"|{o}| <= {lim:g} {BY_NAME[o].unit}" if o not in NORMS
                 else f"{o} <= {lim:g} {BY_NAME[o].unit}"
                 for o, lim in zip(self.outputs, self.limits, strict=True)]
        return " and ".join(parts) + f" with probability >= {self.probability:.0%}"


def spec_columns(specs) -> tuple[int, ...]:
    """The outputs the specs bound, as sorted indices into OUTPUT_NAMES."""
    return tuple(sorted({index(o) for sp in specs for o in sp.outputs}))


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k / n (95 % for z = 1.96)."""
    p = k / n
    d = 1 + z**2 / n
    c = (p + z**2 / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / d
    return float(c - h), float(c + h)


class Evaluator:
    """Full-model and linear-model P(spec) as functions of per-source scales."""

    def __init__(self, problem: Problem, n: int, seed: int, lin, chunk: int, specs=()):
        self.problem = problem
        # The worst-target pass counts of every spec of the study (``specs``) for each
        # set of scales run on the study's draws: the searches of several specs (their
        # conditional searches and the sources they block) run the same scales again
        # (tolerance_budget: 215 of 558 runs), and a run's counts do not change.
        self.specs = tuple(specs)
        self._counts: dict = {}
        # The outputs the specs bound: the full model's runs compute those alone
        # (``Problem.evaluate_columns``). Without specs (a caller's own use): all.
        self.columns = spec_columns(self.specs) or tuple(range(len(OUTPUT_NAMES)))
        self.chunk = chunk
        self.names = problem.random_names
        self.cols = np.array([PERTURBATION_FIELDS.index(n) for n in self.names])
        self.centre = np.array([problem.distributions[n].expectation for n in self.names])
        self.x0 = perturbation_samples(problem, n, seed, chunk_size=chunk)
        self.lin = lin
        # Gaussian surrogate draws of the sources' deviations, in units of their SD.
        rng = np.random.default_rng(seed + 7919)
        g = rng.standard_normal((max(n, 20_000), len(PERTURBATION_FIELDS)))
        if problem.correlation is not None:
            sd, cov = source_covariance(problem)
            corr = cov / np.where(np.outer(sd, sd) > 0, np.outer(sd, sd), 1.0)
            np.fill_diagonal(corr, 1.0)
            g = g @ np.linalg.cholesky(corr).T
        self.g = g
        self.base_sd = np.array([problem.distributions[n].sd_equivalent for n in self.names])
        self.full_sd = np.zeros(len(PERTURBATION_FIELDS))
        self.full_sd[self.cols] = self.base_sd
        self._dev = None  # x0's deviations from the centres (``_x``)
        self._sorted: dict = {}  # field -> its surrogate draws, sorted
        self._all_columns = np.array_equal(self.cols, np.arange(len(PERTURBATION_FIELDS)))

    def _x(self, scales, x0):
        """x0 with the sources' deviations from their centres scaled: centre + scales
        (x0 - centre). The deviations of the study's own draws are computed once (the
        search scales them hundreds of times; the copy and the column gather were a
        sixth of a verification run)."""
        if x0 is self.x0:
            if self._dev is None:
                self._dev = x0[:, self.cols] - self.centre
            dev = self._dev
        else:
            dev = x0[:, self.cols] - self.centre
        scaled = self.centre + scales * dev
        if self._all_columns:  # every field a random source: nothing to copy
            return scaled
        x = x0.copy()
        x[:, self.cols] = scaled
        return x

    def outputs(self, scales, x0=None) -> np.ndarray:
        """(n, T, len(columns)) outputs of the full model at ``columns`` with the
        sources' spreads scaled."""
        x0 = self.x0 if x0 is None else x0
        return self.problem.evaluate_columns(self._x(np.asarray(scales), x0), self.chunk,
                                             self.columns)

    def mc_pass(self, spec: Spec, scales, x0=None):
        """(worst-target pass count, n) from the full model (on the study's draws, or on
        ``x0``), run once per set of scales and draws."""
        x0 = self.x0 if x0 is None else x0
        # keyed by the draws' identity too: the verifications' fresh draws (each spec's
        # current budget is one run of them for all specs); the draws are kept
        key = (id(x0), np.asarray(scales, dtype=float).tobytes())
        counts = self._counts.get(key)
        if counts is None or spec not in counts[1]:
            outs = self.outputs(scales, x0)
            counts = (x0, {sp: pass_count(sp, outs, self.columns)
                           for sp in (*self.specs, spec)})
            self._counts[key] = counts
        return counts[1][spec]

    def linear_probability(self, spec: Spec, scales) -> float:
        """Worst-target P(spec) under the linear model with SDs base_sd * scales."""
        lin = self.lin
        sd = np.zeros(len(PERTURBATION_FIELDS))
        sd[self.cols] = self.base_sd * np.asarray(scales)
        if len(spec.outputs) == 1 and spec.outputs[0] not in NORMS:
            # one signed output: y ~ N(y0, J Sigma J^T) exactly under the linear model.
            # ndtr is scipy.stats.norm.cdf's own function, without scipy.stats' import
            # (0.5-0.9 s of a warm run that needs nothing else of it).
            from scipy.special import ndtr

            _, cov0 = source_covariance(self.problem)
            base = np.where(self.full_sd > 0, self.full_sd, 1.0)
            corr = cov0 / np.outer(base, base)
            cov = corr * np.outer(sd, sd)
            j = lin.jacobian[:, index(spec.outputs[0]), :]
            s = np.sqrt(np.einsum("ti,ij,tj->t", j, cov, j))
            mu, lim = lin.mean[:, index(spec.outputs[0])], spec.limits[0]
            with np.errstate(divide="ignore", invalid="ignore"):
                p = np.where(s > 0, ndtr((lim - mu) / s) - ndtr((-lim - mu) / s),
                             (np.abs(mu) <= lim).astype(float))
            return float(p.min())
        # Only the sources with a spread enter the products: the others would add exact
        # zeros.
        nz = np.flatnonzero(sd)
        if len(nz) == 1:  # a one-source search (most calls): intervals of one draw
            return self._one_source_probability(spec, int(nz[0]), float(sd[nz[0]]))
        return self._surrogate_probability(spec, sd, nz)

    def _surrogate_probability(self, spec: Spec, sd, nz) -> float:
        """Worst-target share of the surrogate draws of the sources ``nz`` (SDs ``sd``)
        whose linear-model outputs meet the spec."""
        lin = self.lin
        dx = self.g[:, nz] * sd[nz]  # (n, m)
        ok = np.ones((dx.shape[0], lin.jacobian.shape[0]), dtype=bool)
        for o, lim in zip(spec.outputs, spec.limits, strict=True):
            k = index(o)
            if o in NORMS:
                jv = lin.vector_jacobian[NORMS.index(o)][:, :, nz]  # (T, 3, m)
                t = jv.shape[0]
                d = (dx @ jv.reshape(t * 3, -1).T).reshape(-1, t, 3)  # BLAS, not einsum
                d += lin.vector_nominal[NORMS.index(o)][None]
                # the squared norm as np.sum(d * d, axis=-1) adds it, without a reduction
                # over an axis of 3 (the slow part of the call)
                ok &= d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1] + d[..., 2] * d[..., 2] \
                    <= lim * lim
            else:
                y = lin.mean[None, :, k] + dx @ lin.jacobian[:, k, nz].T
                ok &= np.abs(y) <= lim
        return float((np.count_nonzero(ok, axis=0) / ok.shape[0]).min())

    def _one_source_probability(self, spec: Spec, f: int, sd: float) -> float:
        """``linear_probability`` with one source (field f, SD sd) spread: every output
        is then affine in its one surrogate draw g, y = b + g a, so the spec holds for g
        in an interval per target (|y| <= L, or |b + g a|^2 <= L^2 for a norm: a
        quadratic in g). P is the share of the sorted draws inside it, found by bisection
        of the sorted column, instead of the outputs of every draw. It differs from
        evaluating them only for a draw within rounding of an interval's end
        (tests/test_analyses.py checks the two against each other)."""
        lin = self.lin
        t = lin.jacobian.shape[0]
        lo, hi = np.full(t, -np.inf), np.full(t, np.inf)
        for o, lim in zip(spec.outputs, spec.limits, strict=True):
            if o in NORMS:
                a = sd * lin.vector_jacobian[NORMS.index(o)][:, :, f]  # (T, 3)
                b = lin.vector_nominal[NORMS.index(o)]
                l, h = _quadratic_interval(np.sum(a * a, axis=1), np.sum(a * b, axis=1),
                                           np.sum(b * b, axis=1) - lim * lim)
            else:
                k = index(o)
                l, h = _affine_interval(sd * lin.jacobian[:, k, f], lin.mean[:, k], lim)
            lo, hi = np.maximum(lo, l), np.minimum(hi, h)
        g = self._sorted_draws(f)
        inside = np.searchsorted(g, hi, side="right") - np.searchsorted(g, lo, side="left")
        return float((np.where(lo <= hi, inside, 0) / len(g)).min())

    def _sorted_draws(self, f: int) -> np.ndarray:
        """The surrogate draws of field f, sorted (once per field)."""
        if f not in self._sorted:
            self._sorted[f] = np.sort(self.g[:, f])
        return self._sorted[f]


def _affine_interval(a, b, lim):
    """Per entry, the interval of g with |b + g a| <= lim ((-inf, inf) or empty (inf,
    -inf) where a = 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        e1, e2 = (-lim - b) / a, (lim - b) / a
    flat = a == 0
    inside = np.abs(b) <= lim
    lo = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(e1, e2))
    hi = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(e1, e2))
    return lo, hi


def _quadratic_interval(a2, ab, c):
    """Per entry, the interval of g with a2 g^2 + 2 ab g + c <= 0 for a2 >= 0 (empty as
    (inf, -inf)); the roots in the form that does not cancel."""
    disc = ab * ab - a2 * c
    root = np.sqrt(np.maximum(disc, 0.0))
    q = -(ab + np.where(ab >= 0, root, -root))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = q / a2
        r2 = np.where(q == 0, r1, c / q)  # q = 0: the double root g = 0
    flat = a2 == 0  # then ab = 0 too: all draws pass, or none
    lo = np.where(flat, np.where(c <= 0, -np.inf, np.inf), np.minimum(r1, r2))
    hi = np.where(flat, np.where(c <= 0, np.inf, -np.inf), np.maximum(r1, r2))
    none = ~flat & (disc < 0)
    return np.where(none, np.inf, lo), np.where(none, -np.inf, hi)


def pass_count(spec: Spec, outs: np.ndarray, columns=None) -> tuple[int, int]:
    """(worst-target count of samples that meet the spec, n) of outputs (n, T, K), or of
    the outputs at ``columns`` (indices into OUTPUT_NAMES) alone."""
    at = {c: j for j, c in enumerate(columns)} if columns is not None else None
    ok = np.ones(outs.shape[:2], dtype=bool)
    for o, lim in zip(spec.outputs, spec.limits, strict=True):
        ok &= np.abs(outs[:, :, index(o) if at is None else at[index(o)]]) <= lim
    return int(ok.sum(axis=0).min()), outs.shape[0]


def meets(spec: Spec, k: int, n: int) -> bool:
    """Whether k passes of n meet the spec with a margin of 2 standard errors."""
    p = spec.probability
    return k / n >= p + 2 * np.sqrt(p * (1 - p) / n)


def bisect(pred, start: float = 1.0, iters: int = 40, rtol: float = 1e-4,
            factor: float = 4.0) -> float:
    """Largest s > 0 with pred(s) True, for pred decreasing in s (geometric bisection).

    Returns inf when pred holds at 1e6 * start (the source does not bound the spec) and
    0 when it fails at 1e-9 * start (nothing meets it).
    """
    if pred(start):
        lo, hi = start, factor * start
        while pred(hi):
            lo, hi = hi, factor * hi
            if hi > 1e6 * start:
                return float("inf")
    else:
        lo, hi = start / factor, start
        while not pred(lo):
            lo, hi = lo / factor, lo
            if lo < 1e-9 * start:
                return 0.0
    for _ in range(iters):
        mid = float(np.sqrt(lo * hi))
        if pred(mid):
            lo = mid
        else:
            hi = mid
        if hi / lo - 1.0 < rtol:
            break
    return lo


def allocation_weights(lin, spec: Spec, names, cols, costs, method: str) -> np.ndarray:
    """Relative SDs of the allocation (before the common scale)."""
    a = np.zeros(len(names))
    for o, lim in zip(spec.outputs, spec.limits, strict=True):
        if o in NORMS:
            jv = lin.vector_jacobian[NORMS.index(o)][:, :, cols]  # (T, 3, m)
            a += np.sum(jv**2, axis=(0, 1)) / lim**2
        else:
            j = lin.jacobian[:, index(o), :][:, cols]
            a += np.sum(j**2, axis=0) / lim**2
    # A source whose J is rounding noise (|J| ~ 1e-16, e.g. an eye tilt the detector
    # reports) does not act: it is not allocated (its weight would be ~1e15).
    a = np.where(a > 1e-18 * max(float(np.max(a)), 1e-300), a, np.nan)
    w = 1.0 / np.sqrt(a) if method == "equal" else (np.asarray(costs) / a) ** (1.0 / 3.0)
    return np.where(np.isfinite(w), w, np.inf)




class SourceTolerance(NamedTuple):
    """The largest SD of one source alone that meets a spec (the others at zero)."""

    linear_sd: float
    mc_sd: float
    current_sd: float
    unit: str


class Allocated(NamedTuple):
    """A source's share of an allocation across all sources."""

    linear_sd: float
    mc_sd: float
    current_sd: float
    factor: float  # current SD / allocated SD: > 1 means it must improve by that factor
    meets: bool
    cost: float
    unit: str
    floor: float  # the smallest SD it can be made (0: none stated)
    at_floor: bool  # the allocation holds it at its floor


class Verification(NamedTuple):
    samples: int
    probability: float
    ci_low: float
    ci_high: float
    meets: bool


class CurrentBudget(NamedTuple):
    probability: float  # P(spec) with every source at its current SD
    ci: list
    meets: bool


class SpecResult(NamedTuple):
    label: str
    outputs: list
    limits: list
    probability: float
    allocation_method: str
    single_source: dict  # {source: SourceTolerance}
    allocation: dict  # {source: Allocated}
    linear_scale: float
    mc_scale: float
    verification: Verification
    current: CurrentBudget
    feasible: bool  # the allocation can meet the spec (False: not even at the floors)
    conditional: list  # [conditional.Conditional]: one per group of tolerance.conditional


class Search(NamedTuple):
    """What every step of the search shares."""

    ev: Evaluator
    names: tuple
    costs: list
    units: dict
    floors: np.ndarray  # per source, the smallest SD it can be made (0: none)

    @property
    def floor_scales(self) -> np.ndarray:
        return np.asarray(self.floors, dtype=float) / self.ev.base_sd


def mc_meets(ev: Evaluator, spec: Spec, scales) -> bool:
    """Whether the full model meets the spec with a margin of 2 standard errors."""
    return meets(spec, *ev.mc_pass(spec, scales))


def single_source_sd(search: Search, spec: Spec, i: int) -> SourceTolerance:
    """The largest SD of source i alone (others at zero): linear model, then Monte Carlo."""
    ev, m = search.ev, len(search.names)

    def lin_ok(s):
        e = np.zeros(m)
        e[i] = s
        return ev.linear_probability(spec, e) >= spec.probability

    s_lin = bisect(lin_ok)
    if np.isfinite(s_lin) and s_lin > 0:
        def mc_ok(c):
            e = np.zeros(m)
            e[i] = c * s_lin
            return mc_meets(ev, spec, e)
        c = bisect(mc_ok, iters=8, rtol=1e-2, factor=1.25)
        s_mc = c * s_lin if np.isfinite(c) else float("inf")
    else:
        s_mc = s_lin
    nm = search.names[i]
    return SourceTolerance(s_lin * ev.base_sd[i], s_mc * ev.base_sd[i], ev.base_sd[i],
                           search.units[nm])


def allocate(search: Search, spec: Spec, method: str) -> tuple:
    """(scales_lin, scales_mc, s_lin, c, finite, fixed): the allocation's per-source
    scales on the linear model and after the Monte Carlo correction, the common scale,
    the correction, which sources are bounded and which are held at their floors.

    Floors: a source whose share would fall below its floor is held there and the
    common scale of the others is solved again (repeated until none falls below); the
    Monte Carlo correction scales the free sources only. Without floors this is one
    bisection on the linear model and one on Monte Carlo. A source the linear model
    sees no effect of (``finite`` False) is not allocated: it stays at its current SD
    (it may still act beyond first order, e.g. through a trocar switch, which the Monte
    Carlo steps then see)."""
    ev, p = search.ev, spec.probability
    w = allocation_weights(ev.lin, spec, search.names, ev.cols, search.costs, method)
    finite = np.isfinite(w)
    rel = np.where(finite, w, 0.0) / ev.base_sd  # scales per unit of common factor
    fl = search.floor_scales
    fixed = np.zeros(len(rel), dtype=bool)
    for _ in range(len(rel) + 1):
        def lin_scales(s, fixed=fixed):
            return np.where(fixed, fl, np.where(finite, s * rel, 1.0))
        s_lin = bisect(lambda s, f=lin_scales: ev.linear_probability(spec, f(s)) >= p)
        low = ~fixed & finite & (s_lin * rel < fl)
        if not low.any():
            break
        fixed = fixed | low
    scales_lin = lin_scales(s_lin)
    for _ in range(len(rel) + 1):
        def mc_scales(c, fixed=fixed):
            return np.where(fixed, fl, np.where(finite, c * scales_lin, 1.0))
        c = bisect(lambda c, f=mc_scales: mc_meets(ev, spec, f(c)), iters=10, rtol=5e-3,
                   factor=1.25)
        low = ~fixed & finite & (c * scales_lin < fl)
        if not low.any():
            break
        fixed = fixed | low
    return scales_lin, mc_scales(c), s_lin, c, finite, fixed


def verify(search: Search, spec: Spec, scales, x_fresh) -> Verification:
    """P(spec) of the full model on fresh draws, with its Wilson interval."""
    k, n = search.ev.mc_pass(spec, scales, x0=x_fresh)
    lo, hi = wilson(k, n)
    return Verification(n, k / n, lo, hi, bool(k / n >= spec.probability))


def allocation_table(search: Search, scales_lin, scales_mc, finite, fixed) -> dict:
    """{source: Allocated} of an allocation."""
    ev, out = search.ev, {}
    for i, nm in enumerate(search.names):
        lin_sd = scales_lin[i] * ev.base_sd[i] if finite[i] else float("inf")
        mc_sd = scales_mc[i] * ev.base_sd[i] if finite[i] else float("inf")
        factor = ev.base_sd[i] / mc_sd if mc_sd > 0 else float("inf")
        out[nm] = Allocated(lin_sd, mc_sd, ev.base_sd[i], factor, bool(factor <= 1.0),
                            search.costs[i], search.units[nm], float(search.floors[i]),
                            bool(fixed[i]))
    return out


def solve_spec(search: Search, spec: Spec, method: str, x_fresh,
               conditional=()) -> SpecResult:
    """Everything the tolerance kind reports for one spec (``conditional``: the groups
    of sources whose largest SD is searched with the others held, ``conditional``)."""
    from .conditional import conditional_sd

    m = len(search.names)
    single = {nm: single_source_sd(search, spec, i) for i, nm in enumerate(search.names)}
    scales_lin, scales_mc, s_lin, c, finite, fixed = allocate(search, spec, method)
    verification = verify(search, spec, scales_mc, x_fresh)
    alloc = allocation_table(search, scales_lin, scales_mc, finite, fixed)
    k0, n0 = search.ev.mc_pass(spec, np.ones(m), x0=x_fresh)
    current = CurrentBudget(k0 / n0, list(wilson(k0, n0)), bool(k0 / n0 >= spec.probability))
    feasible = bool(s_lin > 0 and c > 0)  # bisect gives 0 where nothing meets the spec
    cond = [conditional_sd(search, spec, group, x_fresh) for group in conditional]
    return SpecResult(spec.label, list(spec.outputs), list(spec.limits), spec.probability,
                      method, single, alloc, s_lin, c, verification, current,
                      feasible, cond)


def headline(r: SpecResult) -> str:
    must = [nm for nm, a in r.allocation.items() if not a.meets]
    v = r.verification
    floored = [nm for nm, a in r.allocation.items() if a.at_floor]
    text = (f"{r.label}: current budget gives {r.current.probability:.1%} "
            f"({'meets' if r.current.meets else 'fails'}); ")
    if not r.feasible:
        return text + ("no allocation meets it with these floors: with every source at its "
                       f"floor (0 without one), P = {v.probability:.1%} [{v.ci_low:.1%}, "
                       f"{v.ci_high:.1%}]")
    text += (f"allocation verified at {v.probability:.1%} [{v.ci_low:.1%}, {v.ci_high:.1%}]; "
             "must improve: "
             + (", ".join(f"{nm} x{r.allocation[nm].factor:.2g}" for nm in must) or "none"))
    if floored:
        text += "; held at their floors: " + ", ".join(floored)
    return text
