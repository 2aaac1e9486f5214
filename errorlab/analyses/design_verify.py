"""Verification of a design: the baseline and the optimum by plain Monte Carlo on fresh
draws, with the scenario's own (by default the seed's discrete) planner.

Both designs are evaluated on the SAME fresh draws, so the comparison is paired: sample i
gives each design's pooled result y_i (for P(spec): the weighted fraction of the cases and
targets that meet the spec under perturbation i) and the difference d_i = y_opt,i -
y_base,i. The paired interval, mean(d) +- 1.96 sd(d) / sqrt(N), is the sharper test: the
draws that make both designs fail (or succeed) cancel in d_i, so its variance is that of
the changes only, and it is valid because the N perturbations are independent whatever
the two designs do with them. The unpaired interval (the two estimates as if from
independent runs) is reported beside it to show how much the pairing gains.

The normal interval needs many discordant draws (d_i != 0): with few, it covers the true
difference less often than 95 % (tests/test_design.py: 4 changed draws in 2000, all for
the better, give an interval above zero). The verdict "better" or "worse" therefore also
needs a test that holds for few discordant draws to give a two-sided p below 0.05: the
exact sign test where y_i is 0 or 1 (one target: McNemar's exact test, how many d_i = +1
among the d_i != 0, binomial with p = 1/2 under "no difference"), else (pooled fractions,
where a count of signs would test the median, not the mean) the sign-flip randomisation
test of mean(d).

P of one design: with one case and one target y_i is 0 or 1 and the Wilson score
interval of k = sum y_i in N applies directly. Pooled over several targets with common
draws, the y_i are fractions; the interval is Wilson's with the effective sample size
N_eff = P (1 - P) / Var(mean y) (Kish's design effect), which is N in the binary case.

A quantile or mean + k SD objective has no binomial form: its intervals (each design's,
and the paired difference's) are percentile intervals of a paired bootstrap that
resamples the perturbations.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..propagate.smooth import weighted_quantile
from .allocation import wilson

Z95 = 1.959964
ALPHA = 0.05  # the sign test's two-sided level
SIGN_FLIPS = 2000
BOOTSTRAP = {"quantile": 100, "mean_sd": 400}


class Estimate(NamedTuple):
    """A verified objective (P, a quantile or mean + k SD) with its 95 % interval."""

    value: float
    ci_low: float
    ci_high: float
    samples: int
    n_effective: float | None  # Wilson's effective sample size (P only)
    interval: str  # how the interval was made


class Difference(NamedTuple):
    """optimum minus baseline, paired on common draws."""

    estimate: float
    ci_low: float
    ci_high: float
    method: str
    unpaired_ci_low: float | None
    unpaired_ci_high: float | None
    improves: bool  # the interval excludes zero on the better side and the sign test agrees
    verdict: str  # "better" / "worse" / "not significant"
    discordant_better: int | None = None  # draws where the optimum did better (sign test)
    discordant_worse: int | None = None
    sign_test_p: float | None = None  # two-sided exact sign test of the discordant draws


def spec_pass(outputs: np.ndarray, limits) -> np.ndarray:
    """(N, C, T) whether every output meets |y| <= limit; outputs (N, C, T, K)."""
    return np.all(np.abs(outputs) <= np.asarray(limits, dtype=float), axis=-1)


def pooled(per_case: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(N,) the weighted pool over cases and targets of (N, C, T) values."""
    return np.einsum("nct,ct->n", per_case.astype(float), weights)


def proportion(per_sample: np.ndarray) -> Estimate:
    """P = mean of per-sample pooled indicators, with Wilson's interval (effective N)."""
    n = len(per_sample)
    p = float(np.mean(per_sample))
    var = float(np.var(per_sample))
    binary = bool(np.all((per_sample == 0) | (per_sample == 1)))
    n_eff = float(n) if binary or var == 0 else n * p * (1 - p) / var
    low, high = wilson(p * n_eff, n_eff)
    return Estimate(p, max(0.0, low), min(1.0, high), n, n_eff,
                    "Wilson" if binary else "Wilson, effective sample size")


def paired_difference(optimum: np.ndarray, baseline: np.ndarray, maximise: bool) -> Difference:
    """Paired normal interval of mean(optimum - baseline), and the unpaired one."""
    n = len(optimum)
    d = optimum - baseline
    mean = float(np.mean(d))
    se = float(np.std(d, ddof=1) / np.sqrt(n)) if n > 1 else float("inf")
    se_u = float(np.sqrt(np.var(optimum, ddof=1) / n + np.var(baseline, ddof=1) / n))
    up, down = int(np.sum(d > 0)), int(np.sum(d < 0))
    p, test = symmetry_test(d)
    r = _difference(mean, mean - Z95 * se, mean + Z95 * se, f"paired on the common draws, "
                    f"with the {test}", mean - Z95 * se_u, mean + Z95 * se_u, maximise)
    if p >= ALPHA:
        r = r._replace(improves=False, verdict="not significant")
    return r._replace(discordant_better=up if maximise else down,
                      discordant_worse=down if maximise else up, sign_test_p=p)


def symmetry_test(d: np.ndarray, flips: int = SIGN_FLIPS, seed: int = 0) -> tuple[float, str]:
    """(two-sided p, name) of "no difference" from paired differences d_i: the exact sign
    test where every d_i is -1, 0 or 1 (McNemar's exact test), else the sign-flip
    randomisation test of mean(d) (under the null each d_i is as likely as -d_i)."""
    nonzero = d[d != 0]
    if nonzero.size == 0:
        return 1.0, "exact sign test"
    if np.all(np.abs(nonzero) == 1):
        # scipy.stats costs 0.7-1 s to import: only where its test is used
        from scipy.stats import binomtest

        return float(binomtest(int(np.sum(nonzero > 0)), nonzero.size).pvalue), \
            "exact sign test"
    rng = np.random.default_rng(seed)
    observed = abs(float(np.sum(nonzero)))
    count = 0
    for start in range(0, flips, 256):  # blocks of sign vectors, bounded memory
        signs = rng.choice((-1.0, 1.0), size=(min(256, flips - start), nonzero.size))
        count += int(np.sum(np.abs(signs @ nonzero) >= observed * (1 - 1e-12)))
    return (1 + count) / (1 + flips), f"sign-flip randomisation test ({flips} flips)"


def _difference(est, low, high, method, ulow, uhigh, maximise) -> Difference:
    better = low > 0 if maximise else high < 0
    worse = high < 0 if maximise else low > 0
    verdict = "better" if better else "worse" if worse else "not significant"
    return Difference(est, low, high, method, ulow, uhigh, better, verdict)


def objective_value(values: np.ndarray, weights: np.ndarray, measure: str, level: float,
                    k: float) -> float:
    """A quantile or mean + k SD of |y| pooled over (N, C, T) values with weights (C, T)."""
    w = np.broadcast_to(weights[None], values.shape)
    a = np.abs(values)
    if measure == "quantile":
        return weighted_quantile(a, w, level)
    w = w / np.sum(w)
    mean = float(np.sum(w * a))
    return mean + k * float(np.sqrt(np.sum(w * (a - mean) ** 2)))


def bootstrap_pair(base: np.ndarray, opt: np.ndarray, weights: np.ndarray, measure: str,
                   level: float, k: float, seed: int) -> tuple[Estimate, Estimate, Difference]:
    """Each design's objective and the paired difference, with percentile intervals of a
    bootstrap over the perturbations (the same resample for both designs)."""
    n = len(base)
    rng = np.random.default_rng(seed)
    b0 = objective_value(base, weights, measure, level, k)
    o0 = objective_value(opt, weights, measure, level, k)
    reps = []
    for _ in range(BOOTSTRAP[measure]):
        i = rng.integers(0, n, n)
        reps.append((objective_value(base[i], weights, measure, level, k),
                     objective_value(opt[i], weights, measure, level, k)))
    reps = np.asarray(reps)
    diff = reps[:, 1] - reps[:, 0]
    how = f"paired bootstrap on the common draws ({BOOTSTRAP[measure]} resamples, percentile)"

    def est(v, col):
        lo, hi = np.percentile(reps[:, col], [2.5, 97.5])
        return Estimate(v, float(lo), float(hi), n, None, how)

    lo, hi = np.percentile(diff, [2.5, 97.5])
    return est(b0, 0), est(o0, 1), _difference(o0 - b0, float(lo), float(hi), how, None, None,
                                               maximise=False)


def per_point(outputs: np.ndarray, weights: np.ndarray, measure: str, limits, level: float,
              k: float) -> np.ndarray:
    """(C, T) the objective at each case and target: P(spec), or the quantile or
    mean + k SD of |y| over the samples."""
    if measure == "probability":
        return spec_pass(outputs, limits).mean(axis=0)
    a = np.abs(outputs[..., 0])
    if measure == "quantile":
        return np.quantile(a, level, axis=0, method="inverted_cdf")
    return a.mean(axis=0) + k * a.std(axis=0)
