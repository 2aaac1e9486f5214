"""Study kind ``calibration``: infer the uncertain magnitudes of the error budget from
the seed's measured means and SDs, and predict the held-out experiments.

Each experiment the study describes (its own ``[sources]`` for
``calibration.experiment``, a ``[variants.NAME]`` for each other) is linearised at its
sources' expectations and laid out as it was run (trials x targets, every source
drawn at its scope). The likelihood of the fitted experiments' reported mean and SD
per output is ``propagate.summary_likelihood``; the parameters and NUTS are
``propagate.inference``. The posterior predictive of every fitted and held-out
experiment simulates it through the full (non-linear) model, one experiment per
posterior draw, and places the measured mean and SD in it (as ``[compare]`` does).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import heap
from ..errors import InputError
from ..model.scene import PERTURBATION_FIELDS
from ..outputs import OUTPUT_NAMES
from ..propagate.chunks import model_rows
from ..propagate.experiment import (
    experiment_statistics,
    perturbations_from_normal,
    scoped_normals,
)
from ..propagate.inference import (
    RHAT_LIMIT,
    FittedExperiment,
    Posterior,
    run_nuts,
    source_moments,
    thinned,
)
from ..propagate.linear import linearise, source_covariance
from ..propagate.summary_likelihood import linear_experiment, point_moments, statistic_moments
from ..report import sections
from ..seed import MEASURED
from ..study import BYTES_PER_ROW, Study
from ..traced import cached, constants_digest
from . import common
from .calibration_tables import CALIBRATION, PARAMETER, Setting, parse
from .interface import Analysis, Cost, register


class ParameterSummary(NamedTuple):
    kind: str
    sources: list
    unit: str
    prior: str
    prior_mean: float
    prior_sd: float
    prior_interval: list
    posterior_mean: float
    posterior_sd: float
    posterior_interval: list
    rhat: float
    ess: float
    contraction: float  # 1 - posterior SD / prior SD, on contraction_scale
    contraction_scale: str  # "log" for a log-normal prior (its SD is its tail's), else "linear"


class CalibrationSummary(NamedTuple):
    fit: list
    predict: list
    outputs: list
    nuts: dict
    converged: bool
    convergence: str  # one sentence computed from R-hat and the divergences
    divergences: int
    interval: float
    parameters: dict  # {name: ParameterSummary}


class Result(NamedTuple):
    posterior: Posterior
    summary: CalibrationSummary
    comparisons: list  # [Comparison]: the posterior predictive of each experiment


class PointStats(NamedTuple):
    mean: float
    sd: float


# --- the experiments --------------------------------------------------------------------------

def fitted_experiment(study: Study, setting: Setting, outputs: list) -> FittedExperiment:
    """The linearised design of one experiment and its measured mean and SD."""
    problem = common.problem_of(study, setting.sources)
    lin = linearise(problem)
    k = [OUTPUT_NAMES.index(o) for o in outputs]
    scopes = [setting.sources[n].scope if n in setting.sources else "trial"
              for n in PERTURBATION_FIELDS]
    m = MEASURED[setting.experiment]
    design = linear_experiment(lin.mean[:, k], lin.jacobian[:, k, :], scopes, m.trials,
                               lin.x0)
    sd, _ = source_covariance(problem)
    check_spread(study, setting, design, sd, outputs)
    return FittedExperiment(design, sd, problem.nominal_vector(),
                            np.array([getattr(m, o)[0] for o in outputs]),
                            np.array([getattr(m, o)[1] for o in outputs]))


# deg or mm: a spread below this is the linearisation's rounding (1e-17 to 1e-33 where
# no source moves an output), not a source's effect
SPREAD_NOISE = 1e-9


def check_spread(study: Study, setting: Setting, design, base_sd, outputs: list) -> None:
    """Refuse a fitted output that no source can spread (its measured SD would have
    zero likelihood at every parameter value): found from the linearisation, so after
    parsing but before any sampling, and nothing is written. A spread below
    SPREAD_NOISE counts as none."""
    parameters = study.config.parameters

    def moments(base_sd):
        sd = source_moments(parameters, jnp.ones(len(parameters)), base_sd,
                            jnp.zeros_like(base_sd))[0]
        return statistic_moments(*point_moments(design, sd, jnp.zeros_like(sd)))

    # one program kept on disk (``traced``; op by op, these were some 40 small ones),
    # named by what it holds as constants
    moments = cached(moments, f"spread-{constants_digest(repr(parameters), design)}")
    mom = moments(jax.device_put(np.asarray(base_sd, dtype=float)))
    q_mean, mean_var = np.asarray(mom.q_mean), np.asarray(mom.mean_var)  # read once, here
    for k, o in enumerate(outputs):
        if not (float(q_mean[k]) > SPREAD_NOISE**2 and float(mean_var[k]) > SPREAD_NOISE**2):
            raise InputError(
                f"{study.path}: calibration.outputs = {o!r} is not allowed (allowed: an "
                f"output some random source of experiment {setting.experiment} moves; "
                "none does, so its measured SD has zero likelihood: leave it out or add a "
                "source that moves it)")


def posterior_predictive(study: Study, setting: Setting, values: np.ndarray, seed: int):
    """(ExperimentDraws, per-point stats): one simulated experiment per posterior draw
    (``values`` (S, P)), through the full model; each source's draw moves away from its
    expectation by the draw's scale, plus the draw's shift of its mean."""
    cfg = study.config
    problem = common.problem_of(study, setting.sources)
    trials = MEASURED[setting.experiment].trials
    t = study.n_targets
    s = values.shape[0]
    z = scoped_normals(problem.random_names, {n: v.scope for n, v in setting.sources.items()},
                       s, trials, t, np.random.default_rng(seed))
    xb = perturbations_from_normal(problem, z.reshape(-1, z.shape[-1]))
    base_sd, _ = source_covariance(problem)
    base_mean = problem.nominal_vector()
    moments = cached(jax.vmap(lambda v: source_moments(cfg.parameters, v, base_sd, base_mean)),
                     "predictive_moments-"
                     f"{constants_digest(repr(cfg.parameters), base_sd, base_mean)}")
    sd, mu = moments(jax.device_put(values))
    scale = np.where(base_sd > 0, np.asarray(sd) / np.where(base_sd > 0, base_sd, 1.0), 1.0)
    shift = np.asarray(mu) - base_mean
    x = base_mean + scale[:, None, :] * (xb.reshape(s, trials * t, -1) - base_mean) \
        + shift[:, None, :]
    draws = experiment_statistics(problem, x.reshape(-1, x.shape[-1]), s, trials,
                                  study.analysis["chunk_size"])
    n = trials * t
    # Per point, pooled over the draws: the law of total variance over the experiments.
    var = np.mean(draws.sd**2, axis=0) * (n - 1) / n + np.var(draws.mean, axis=0)
    points = {o: PointStats(float(np.mean(draws.mean[:, k])), float(np.sqrt(var[k])))
              for k, o in enumerate(OUTPUT_NAMES)}
    return draws, points


# --- run ----------------------------------------------------------------------------------------

def run(study: Study, progress: bool = False) -> Result:
    cfg = study.config
    fitted = [fitted_experiment(study, cfg.settings[e], cfg.outputs) for e in cfg.fit]
    post = run_nuts(cfg.parameters, fitted, **cfg.nuts)
    heap.between_parts()  # the fit's Jacobians and NUTS are done (errorlab.heap)
    values = thinned(post, cfg.predictive_draws)
    comparisons = []
    for i, e in enumerate(cfg.fit + cfg.predict):
        setting = cfg.settings[e]
        draws, points = posterior_predictive(study, setting, values,
                                             cfg.nuts["seed"] + 7919 * (1 + i))
        cmp = common.comparison(e, points, setting.name, draws, cfg.interval)
        role = ("fitted (in sample)" if e in cfg.fit else "held out (out of sample)")
        comparisons.append(cmp._replace(note=f"Posterior predictive, {role}: " + cmp.note))
    return Result(post, calibration_summary(study, post), comparisons)


def calibration_summary(study: Study, post: Posterior) -> CalibrationSummary:
    cfg = study.config
    lo_q, hi_q = (1 - cfg.interval) / 2, (1 + cfg.interval) / 2
    flat = post.samples.reshape(-1, post.samples.shape[-1])
    params = {}
    for i, p in enumerate(cfg.parameters):
        prior = p.prior.scipy()
        x = flat[:, i]
        prior_sd, post_sd = float(prior.std()), float(np.std(x, ddof=1))
        params[p.name] = ParameterSummary(
            p.kind, list(p.sources), p.unit, p.prior.describe(), float(prior.mean()),
            prior_sd, [float(prior.ppf(lo_q)), float(prior.ppf(hi_q))], float(np.mean(x)),
            post_sd, [float(v) for v in np.quantile(x, [lo_q, hi_q])], float(post.rhat[i]),
            float(post.ess[i]), *contraction(p.prior, x, prior_sd, post_sd))
    return CalibrationSummary(cfg.fit, cfg.predict, cfg.outputs, dict(cfg.nuts),
                              *convergence_verdict(post), cfg.interval, params)


def contraction(prior, draws: np.ndarray, prior_sd: float, post_sd: float) -> tuple:
    """(1 - posterior SD / prior SD, scale). A log-normal prior's SD is set by its far
    tail (sd_log 1.5 gives a prior SD of 9 for a median of 1), so for it both SDs are
    taken of the log: the prior's is sd_log."""
    if prior.kind == "lognormal":
        return 1.0 - float(np.std(np.log(draws), ddof=1)) / prior.b, "log"
    return 1.0 - post_sd / prior_sd, "linear"


def convergence_verdict(post: Posterior) -> tuple:
    """(converged, sentence, divergences): converged only when every R-hat <= 1.01."""
    bad = [f"{n} ({r:.3f})" for n, r in zip(post.names, post.rhat, strict=True)
           if not r <= RHAT_LIMIT]
    worst = float(np.max(post.rhat))
    div = (f"; {post.divergences} divergent transitions" if post.divergences
           else "; no divergent transitions")
    if bad:
        return (False, f"NOT converged: R-hat > {RHAT_LIMIT} for " + ", ".join(bad)
                + div + "; the posterior summaries below are not to be relied on",
                post.divergences)
    return (True, f"converged: R-hat <= {RHAT_LIMIT} for every parameter (largest "
                  f"{worst:.4f}; smallest ESS {float(np.min(post.ess)):.0f})" + div,
            post.divergences)


def estimate(study: Study) -> Cost:
    cfg = study.config
    t = study.n_targets
    evaluations = sum(cfg.predictive_draws * MEASURED[e].trials * t * t
                      for e in cfg.fit + cfg.predict)
    memory = study.analysis["chunk_size"] * t * BYTES_PER_ROW
    nuts = cfg.nuts
    shapes = (f"for each of the {len(cfg.fit)} fitted experiment(s) the model and its "
              f"Jacobian ({len(PERTURBATION_FIELDS)} forward-mode tangents) at one point x "
              f"{t} targets; NUTS over the {len(cfg.parameters)} parameter(s) on the "
              f"linearised experiments ({nuts['chains']} chain(s) x ({nuts['warmup']:,} "
              f"warm-up + {nuts['samples']:,}) steps, one program); the model for chunks of "
              f"{model_rows(study.analysis['chunk_size']):,} rows x {t} targets (the posterior "
              f"predictive: {cfg.predictive_draws:,} simulated runs of each of the "
              f"{len(cfg.fit) + len(cfg.predict)} experiment(s))")
    return Cost(evaluations, memory, time_key="calibration.predictive_draws", shapes=shapes)


# --- summary, report ----------------------------------------------------------------------------

def summary(study: Study, r: Result) -> dict:
    return {"calibration": r.summary,
            "predictive": [c._replace(predictive=None) for c in r.comparisons]}


def tables(study: Study, r: Result) -> dict:
    import pandas as pd

    flat = r.posterior.samples
    rows = {"chain": np.repeat(np.arange(flat.shape[0]), flat.shape[1]),
            "draw": np.tile(np.arange(flat.shape[1]), flat.shape[0])}
    for i, n in enumerate(r.posterior.names):
        rows[n] = flat[..., i].reshape(-1)
    return {"posterior": pd.DataFrame(rows)}


def report(page, study: Study, r: Result) -> None:
    from . import calibration_report

    calibration_report.report(page, study, r)
    sections.validation(page, r.comparisons, {})


def run_rows(study: Study, r: Result) -> list:
    n = r.summary.nuts
    return [("NUTS", f"{n['chains']} chains x ({n['warmup']} warm-up + {n['samples']})",
             "steps"), ("seed", n["seed"], ""),
            ("predictive draws", study.config.predictive_draws, "experiments")]


def lines(study: Study, r: Result) -> list:
    s = r.summary
    out = [f"  {s.convergence}"]
    for name, p in s.parameters.items():
        out.append(f"  {name:<28} prior {p.prior_mean:.3g} posterior {p.posterior_mean:.3g} "
                   f"[{p.posterior_interval[0]:.3g}, {p.posterior_interval[1]:.3g}] "
                   f"R-hat {p.rhat:.3f} contraction {p.contraction:.2f}")
    for c in r.comparisons:
        out.append(f"  {c.experiment}: {c.verdict}")
    return out


ANALYSIS = register(Analysis(
    kind="calibration",
    summary_line="posterior of error magnitudes fitted to the seed's measured means and "
                 "SDs (NUTS), with out-of-sample predictive checks",
    tables={"calibration": CALIBRATION, "parameters": {"NAME": PARAMETER}},
    shared=frozenset({"sources", "variants"}),
    analysis_keys=frozenset({"chunk_size"}),
    parse=parse, estimate=estimate, run=run, summary=summary, tables_of=tables,
    report=report, run_rows=run_rows, lines=lines))
