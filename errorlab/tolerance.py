"""Tolerance requirements: how tight must each error source be to meet a spec?

A spec bounds one or more error outputs jointly, e.g. "tip_error_mm <= 0.5 mm with
probability >= 95 %" or "|theta2_deg| <= 1 and |theta4_deg| <= 1 at 95 %". The spec
must hold at every target of the study (the worst target decides).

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
   spec is found by bisection.
2. Allocation across all sources: equal contribution (sigma_i proportional to
   1 / sqrt(a_i), with a_i = sum over targets and outputs of (J_i / limit)^2, so every
   source adds the same share of the root-sum-square) or weighted by a cost c_i per
   source (the cost of a tolerance taken as c_i / sigma_i; minimising sum c_i / sigma_i
   at fixed sum a_i sigma_i^2 gives sigma_i proportional to (c_i / a_i)^(1/3)); then
   one common scale by bisection on the linear model.
3. Monte Carlo check: the full model on the allocated tolerances; the common scale is
   corrected by bisection on Monte Carlo estimates (target probability p + 2 standard
   errors), and a final verification run with fresh draws reports P(spec) with its
   Wilson 95 % interval.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pandas as pd

from .model.scene import PERTURBATION_FIELDS
from .propagate.linear import NORMS, linearise
from .propagate.montecarlo import perturbation_samples
from .propagate.problem import OUTPUT_UNITS, OUTPUTS, Problem
from .sources import REGISTRY


@dataclasses.dataclass(frozen=True)
class Spec:
    outputs: tuple[str, ...]
    limits: tuple[float, ...]
    probability: float

    @property
    def label(self) -> str:
        parts = [f"|{o}| <= {lim:g} {OUTPUT_UNITS[o]}" if o not in NORMS
                 else f"{o} <= {lim:g} {OUTPUT_UNITS[o]}"
                 for o, lim in zip(self.outputs, self.limits, strict=True)]
        return " and ".join(parts) + f" with probability >= {self.probability:.0%}"


def specs_from_study(tol: dict) -> list[Spec]:
    outputs = tuple(tol["outputs"] or [tol["output"]])
    for o in outputs:
        if o not in OUTPUTS:
            raise ValueError(f"tolerance output {o!r} is not allowed (allowed: "
                             f"{', '.join(OUTPUTS)})")
    if tol.get("specs"):
        out = []
        for s in tol["specs"]:
            if not (isinstance(s, list) and len(s) == 2 and s[0] > 0 and 0 < s[1] < 1):
                raise ValueError(f"tolerance.specs entry {s!r} is not allowed (allowed: "
                                 "[limit > 0, probability in (0, 1)])")
            out.append(Spec(outputs, tuple([float(s[0])] * len(outputs)), float(s[1])))
        return out
    limits = tuple(float(v) for v in (tol["limits"] or [tol["limit"]] * len(outputs)))
    if len(limits) != len(outputs) or min(limits) <= 0:
        raise ValueError(f"tolerance.limits = {list(limits)} is not allowed (allowed: one "
                         f"limit > 0 per output of {list(outputs)})")
    return [Spec(outputs, limits, float(tol["probability"]))]


def wilson(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    p = k / n
    d = 1 + z**2 / n
    c = (p + z**2 / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / d
    return float(c - h), float(c + h)


class _Evaluator:
    """Full-model and linear-model P(spec) as functions of per-source scales."""

    def __init__(self, problem: Problem, n: int, seed: int, lin, chunk: int):
        self.problem = problem
        self.chunk = chunk
        self.names = problem.random_names
        self.cols = np.array([PERTURBATION_FIELDS.index(n) for n in self.names])
        self.centre = np.array([problem.distributions[n].expectation for n in self.names])
        self.x0 = perturbation_samples(problem, n, seed)
        self.lin = lin
        # Gaussian surrogate draws of the sources' deviations, in units of their SD.
        rng = np.random.default_rng(seed + 7919)
        g = rng.standard_normal((max(n, 20_000), len(PERTURBATION_FIELDS)))
        if problem.correlation is not None:
            from .propagate.linear import source_covariance

            sd, cov = source_covariance(problem)
            corr = cov / np.where(np.outer(sd, sd) > 0, np.outer(sd, sd), 1.0)
            np.fill_diagonal(corr, 1.0)
            g = g @ np.linalg.cholesky(corr).T
        self.g = g
        self.base_sd = np.array([problem.distributions[n].sd_equivalent for n in self.names])
        self.full_sd = np.zeros(len(PERTURBATION_FIELDS))
        self.full_sd[self.cols] = self.base_sd

    def _x(self, scales, x0):
        x = np.array(x0)
        x[:, self.cols] = self.centre + scales * (x0[:, self.cols] - self.centre)
        return x

    def mc_pass(self, spec: Spec, scales, x0=None):
        """(worst-target pass count, n) from the full model."""
        x0 = self.x0 if x0 is None else x0
        outs = self.problem.evaluate_rows(self._x(np.asarray(scales), x0), self.chunk).outputs
        ok = np.ones(outs.shape[:2], dtype=bool)
        for o, lim in zip(spec.outputs, spec.limits, strict=True):
            ok &= np.abs(outs[:, :, OUTPUTS.index(o)]) <= lim
        k = ok.sum(axis=0)
        return int(k.min()), outs.shape[0]

    def linear_probability(self, spec: Spec, scales) -> float:
        """Worst-target P(spec) under the linear model with SDs base_sd * scales."""
        lin = self.lin
        sd = np.zeros(len(PERTURBATION_FIELDS))
        sd[self.cols] = self.base_sd * np.asarray(scales)
        if len(spec.outputs) == 1 and spec.outputs[0] not in NORMS:
            # one signed output: y ~ N(y0, J Sigma J^T) exactly under the linear model
            from scipy.stats import norm

            from .propagate.linear import source_covariance

            _, cov0 = source_covariance(self.problem)
            base = np.where(self.full_sd > 0, self.full_sd, 1.0)
            corr = cov0 / np.outer(base, base)
            cov = corr * np.outer(sd, sd)
            j = lin.jacobian[:, OUTPUTS.index(spec.outputs[0]), :]
            s = np.sqrt(np.einsum("ti,ij,tj->t", j, cov, j))
            mu, lim = lin.mean[:, OUTPUTS.index(spec.outputs[0])], spec.limits[0]
            with np.errstate(divide="ignore", invalid="ignore"):
                p = np.where(s > 0, norm.cdf((lim - mu) / s) - norm.cdf((-lim - mu) / s),
                             (np.abs(mu) <= lim).astype(float))
            return float(p.min())
        dx = self.g * sd  # (n, 21)
        ok = np.ones((dx.shape[0], lin.jacobian.shape[0]), dtype=bool)
        for o, lim in zip(spec.outputs, spec.limits, strict=True):
            k = OUTPUTS.index(o)
            if o in NORMS:
                jv = lin.vector_jacobian[NORMS.index(o)]  # (T, 3, 21)
                t = jv.shape[0]
                d = (dx @ jv.reshape(t * 3, -1).T).reshape(-1, t, 3)  # BLAS, not einsum
                d += lin.vector_nominal[NORMS.index(o)][None]
                ok &= np.sum(d * d, axis=-1) <= lim * lim
            else:
                y = lin.mean[None, :, k] + dx @ lin.jacobian[:, k, :].T
                ok &= np.abs(y) <= lim
        return float(ok.mean(axis=0).min())


def _bisect(pred, start: float = 1.0, iters: int = 40, rtol: float = 1e-4,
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
            j = lin.jacobian[:, OUTPUTS.index(o), :][:, cols]
            a += np.sum(j**2, axis=0) / lim**2
    a = np.where(a > 0, a, np.nan)
    w = 1.0 / np.sqrt(a) if method == "equal" else (np.asarray(costs) / a) ** (1.0 / 3.0)
    return np.where(np.isfinite(w), w, np.inf)


def run_tolerance(study, problem: Problem, lin=None, progress: bool = False) -> dict:
    tol = study.tolerance
    specs = specs_from_study(tol)
    lin = lin if lin is not None else linearise(problem)
    n = int(tol["verify_samples"])
    seed = int(study.analysis["seed"])
    from .propagate.montecarlo import BLOCK

    chunk = -(-int(study.analysis["chunk_size"]) // BLOCK) * BLOCK
    ev = _Evaluator(problem, n, seed, lin, chunk)
    names, m = ev.names, len(ev.names)
    costs = [study.sources[nm].cost for nm in names]
    units = {nm: REGISTRY[nm].unit for nm in names}
    out_specs, rows_alloc, rows_single, headline = [], [], [], []

    for spec in specs:
        target_p = spec.probability

        def mc_meets(scales, p=target_p, spec=spec):
            k, nn = ev.mc_pass(spec, scales)
            return k / nn >= p + 2 * np.sqrt(p * (1 - p) / nn)

        single = {}
        for i, nm in enumerate(names):
            e = np.zeros(m)

            def lin_ok(s, i=i, e=e, spec=spec):
                e2 = e.copy()
                e2[i] = s
                return ev.linear_probability(spec, e2) >= spec.probability

            s_lin = _bisect(lin_ok)
            if np.isfinite(s_lin) and s_lin > 0:
                def mc_ok(c, i=i, s_lin=s_lin):
                    e2 = np.zeros(m)
                    e2[i] = c * s_lin
                    return mc_meets(e2)
                c = _bisect(mc_ok, iters=8, rtol=1e-2, factor=1.25)
                s_mc = c * s_lin if np.isfinite(c) else float("inf")
            else:
                s_mc = s_lin
            single[nm] = {"linear_sd": s_lin * ev.base_sd[i], "mc_sd": s_mc * ev.base_sd[i],
                          "current_sd": ev.base_sd[i], "unit": units[nm]}
            rows_single.append({"spec": spec.label, "source": nm, "unit": units[nm],
                                **single[nm]})

        w = allocation_weights(lin, spec, names, ev.cols, costs, tol["allocation"])
        finite = np.isfinite(w)
        rel = np.where(finite, w, 0.0) / ev.base_sd  # scales per unit of common factor

        def lin_common(s, rel=rel, spec=spec):
            return ev.linear_probability(spec, s * rel) >= spec.probability

        s_lin = _bisect(lin_common)
        scales_lin = s_lin * rel

        def mc_common(c, scales_lin=scales_lin):
            return mc_meets(c * scales_lin)

        c = _bisect(mc_common, iters=10, rtol=5e-3, factor=1.25)
        scales_mc = c * scales_lin
        x_fresh = perturbation_samples(problem, n, seed + 1_000_003)
        k, nn = ev.mc_pass(spec, scales_mc, x0=x_fresh)
        lo, hi = wilson(k, nn)
        verification = {"samples": nn, "probability": k / nn, "ci_low": lo, "ci_high": hi,
                        "meets": bool(k / nn >= spec.probability)}
        alloc = {}
        for i, nm in enumerate(names):
            lin_sd = scales_lin[i] * ev.base_sd[i] if finite[i] else float("inf")
            mc_sd = scales_mc[i] * ev.base_sd[i] if finite[i] else float("inf")
            factor = ev.base_sd[i] / mc_sd if mc_sd > 0 else float("inf")
            alloc[nm] = {"linear_sd": lin_sd, "mc_sd": mc_sd, "current_sd": ev.base_sd[i],
                         "factor": factor, "meets": bool(factor <= 1.0),
                         "cost": costs[i], "unit": units[nm]}
            rows_alloc.append({"spec": spec.label, "source": nm, "unit": units[nm],
                               **alloc[nm]})
        k0, n0 = ev.mc_pass(spec, np.ones(m), x0=x_fresh)
        current = {"probability": k0 / n0, "ci": list(wilson(k0, n0)),
                   "meets": bool(k0 / n0 >= spec.probability)}
        must = [nm for nm in names if not alloc[nm]["meets"]]
        headline.append(
            f"{spec.label}: current budget gives {k0 / n0:.1%} "
            f"({'meets' if current['meets'] else 'fails'}); allocation verified at "
            f"{k / nn:.1%} [{lo:.1%}, {hi:.1%}]; must improve: "
            + (", ".join(f"{nm} x{alloc[nm]['factor']:.2g}" for nm in must) or "none"))
        out_specs.append({"label": spec.label, "outputs": list(spec.outputs),
                          "limits": list(spec.limits), "probability": spec.probability,
                          "allocation_method": tol["allocation"],
                          "single_source": single, "allocation": alloc,
                          "linear_scale": s_lin, "mc_scale": c,
                          "verification": verification, "current": current})

    # Tolerance curves: allowed SD of each source alone vs the limit (linear model).
    base = specs[0]
    limits = list(np.round(np.geomspace(0.25, 4.0, 9) * base.limits[0], 6))
    curves = {}
    for i, nm in enumerate(names):
        vals = []
        for lim in limits:
            sp = Spec(base.outputs, tuple([lim] * len(base.outputs)), base.probability)

            def ok(s, i=i, sp=sp):
                e = np.zeros(m)
                e[i] = s
                return ev.linear_probability(sp, e) >= sp.probability

            vals.append(_bisect(ok, rtol=1e-3) * ev.base_sd[i])
        curves[nm] = vals
    summary = {"specs": out_specs, "headline": headline,
               "curves": {"output": " and ".join(base.outputs), "probability": base.probability,
                          "limits": limits, "sources": curves, "unit": units}}
    return {"summary": summary,
            "tables": {"tolerance_allocation": pd.DataFrame(rows_alloc),
                       "tolerance_single": pd.DataFrame(rows_single)}}
