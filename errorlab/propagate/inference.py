"""Calibration parameters, their priors, and the posterior by NUTS (NumPyro).

A parameter changes the sources of every experiment it is used in:

- ``scale``: a factor on the SD of a group of sources (each keeps its distribution's
  shape; a draw moves away from the source's expectation by the factor);
- ``sd``: the SD of one source, in the source's unit;
- ``mean``: the mean (a bias) of one source, in its unit (e.g. the instrument
  attachment's depth offset).

The posterior is p(params | data) ∝ prior(params) x the product over the fitted
experiments of ``summary_likelihood.experiment_loglik`` (the reported mean and SD of
each output). NUTS runs ``chains`` chains one after the other, in one compiled
program, from an explicit seed; R-hat (split Gelman-Rubin) and the effective sample
size come from ``numpyro.diagnostics``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..model.scene import PERTURBATION_FIELDS
from .summary_likelihood import LinearExperiment, experiment_loglik

PARAMETER_KINDS = ("scale", "sd", "mean")
PRIORS = {  # prior -> its two keys
    "normal": ("mean", "sd"),
    "lognormal": ("median", "sd_log"),
    "halfnormal": ("sd",),
    "uniform": ("low", "high"),
}
RHAT_LIMIT = 1.01
FIELD = {n: i for i, n in enumerate(PERTURBATION_FIELDS)}


class Prior(NamedTuple):
    kind: str  # a key of PRIORS
    a: float  # mean, median, sd (halfnormal) or low
    b: float = 0.0  # sd, sd_log or high

    def numpyro(self):
        import numpyro.distributions as dist

        return {"normal": lambda: dist.Normal(self.a, self.b),
                "lognormal": lambda: dist.LogNormal(math.log(self.a), self.b),
                "halfnormal": lambda: dist.HalfNormal(self.a),
                "uniform": lambda: dist.Uniform(self.a, self.b)}[self.kind]()

    def scipy(self):
        from scipy import stats

        return {"normal": lambda: stats.norm(self.a, self.b),
                "lognormal": lambda: stats.lognorm(self.b, scale=self.a),
                "halfnormal": lambda: stats.halfnorm(scale=self.a),
                "uniform": lambda: stats.uniform(self.a, self.b - self.a)}[self.kind]()

    def describe(self) -> str:
        keys = PRIORS[self.kind]
        return f"{self.kind}(" + ", ".join(
            f"{k}={v:g}" for k, v in zip(keys, (self.a, self.b), strict=False)) + ")"


class Parameter(NamedTuple):
    name: str
    kind: str  # a PARAMETER_KINDS entry
    sources: tuple  # source names it acts on (one for sd and mean)
    prior: Prior
    unit: str  # the source's unit (sd, mean) or "1" (scale)


class Posterior(NamedTuple):
    names: tuple
    samples: np.ndarray  # (chains, draws, P)
    rhat: np.ndarray  # (P,)
    ess: np.ndarray  # (P,)
    divergences: int


def source_moments(parameters, values, base_sd, base_mean):
    """(sd (F,), mean (F,)) of every source with the parameters at ``values`` (P,); the
    rest keep the experiment's own ``base_sd`` and ``base_mean``."""
    sd, mu = jnp.asarray(base_sd), jnp.asarray(base_mean)
    for i, p in enumerate(parameters):  # a handful of parameters, not samples
        hit = np.isin(np.arange(len(PERTURBATION_FIELDS)), [FIELD[n] for n in p.sources])
        if p.kind == "scale":
            sd = jnp.where(hit, sd * values[i], sd)
        elif p.kind == "sd":
            sd = jnp.where(hit, values[i], sd)
        else:
            mu = jnp.where(hit, values[i], mu)
    return sd, mu


class FittedExperiment(NamedTuple):
    design: LinearExperiment
    base_sd: np.ndarray  # (F,)
    base_mean: np.ndarray  # (F,)
    measured_mean: np.ndarray  # (K,)
    measured_sd: np.ndarray  # (K,)


def log_likelihood(parameters, values, fitted, measured=None) -> jnp.ndarray:
    """Sum over the fitted experiments of their summary log likelihoods; ``measured``
    ([(mean (K,), sd (K,)) per experiment]) replaces the experiments' own data."""
    total = 0.0
    for i, f in enumerate(fitted):
        xm, xs = (f.measured_mean, f.measured_sd) if measured is None else measured[i]
        sd, mu = source_moments(parameters, values, f.base_sd, f.base_mean)
        total = total + experiment_loglik(f.design, sd, mu, xm, xs)
    return total


def nuts_sampler(parameters, fitted, *, chains: int, warmup: int, samples: int):
    """A function (seed, measured) -> Posterior: NUTS over the parameters for the
    fitted experiments' designs, the data an argument, so that refitting other data of
    the same shape reuses one compilation (the coverage test).

    The chains run one after the other inside one compiled program (a ``lax.map`` over
    the chains' keys: NumPyro's ``chain_method`` hook), and that program's trace is kept
    on disk (``errorlab.traced``), so that a later run neither traces nor compiles it.
    NumPyro's own "sequential" method initialises each chain op by op and lowers its
    loop once per chain, each chain's copy kept loaded: for the seed's calibration
    (4 chains, warm cache) its NUTS took 5.9 s, against 1.4 s this way. The draws
    differ from that method's in rounding, then by Monte Carlo error, as any change of
    the log density's arithmetic makes them. The same seed gives the same draws, from
    the kept program or without a cache (tests/test_calibration.py)."""
    import numpyro
    from numpyro.infer import MCMC, NUTS

    from .. import traced

    def model(measured):
        values = jnp.stack([numpyro.sample(p.name, p.prior.numpyro()) for p in parameters])
        numpyro.factor("summary_likelihood",
                       log_likelihood(parameters, values, fitted, measured))

    def one_after_another(chain):
        return lambda keys: jax.lax.map(chain, keys)

    def run(seed, measured):
        key = jax.random.PRNGKey(seed)  # in the program: made eagerly, it was programs too
        mcmc = MCMC(NUTS(model), num_warmup=warmup, num_samples=samples, num_chains=chains,
                    chain_method=one_after_another, progress_bar=False, jit_model_args=True)
        mcmc.run(key, measured, extra_fields=("diverging",))
        got = mcmc.get_samples(group_by_chain=True)
        draws = jnp.stack([got[p.name] for p in parameters], axis=-1)
        return draws, mcmc.get_extra_fields(group_by_chain=True)["diverging"]

    # the program's constants (priors, designs) are not its arguments: they name it, as
    # does NumPyro's version (its sampler is in the program; errorlab's key has JAX's)
    program = traced.cached(run, f"nuts-{_closure_digest(parameters, fitted)}-"
                                 f"{chains}x{warmup}+{samples}-numpyro{numpyro.__version__}")

    def sample(seed: int, measured) -> Posterior:
        from numpyro.diagnostics import effective_sample_size, split_gelman_rubin

        # put on the device, not converted (jnp.asarray would lower a program first)
        measured = [(jax.device_put(np.asarray(m, float)), jax.device_put(np.asarray(s, float)))
                    for m, s in measured]
        draws, diverging = program(jax.device_put(np.int64(seed)), measured)
        draws = np.asarray(draws)
        rhat = np.array([float(split_gelman_rubin(draws[..., i]))
                         for i in range(len(parameters))])
        ess = np.array([float(effective_sample_size(draws[..., i]))
                        for i in range(len(parameters))])
        return Posterior(tuple(p.name for p in parameters), draws, rhat, ess,
                         int(np.sum(np.asarray(diverging))))

    return sample


def _closure_digest(parameters, fitted) -> str:
    """A hash of what the NUTS program holds as constants: the parameters (names,
    kinds, sources, priors) and each fitted experiment's design and base moments (not
    its data: those are the program's argument)."""
    from .. import traced

    return traced.constants_digest(repr(tuple(parameters)),
                                   *[(f.design, f.base_sd, f.base_mean) for f in fitted])


def run_nuts(parameters, fitted, *, seed: int, chains: int, warmup: int,
             samples: int) -> Posterior:
    """NUTS over the parameters given the fitted experiments' measured data."""
    sample = nuts_sampler(parameters, fitted, chains=chains, warmup=warmup, samples=samples)
    return sample(seed, [(f.measured_mean, f.measured_sd) for f in fitted])


def thinned(posterior: Posterior, draws: int) -> np.ndarray:
    """(draws, P) posterior values evenly spaced over all chains (deterministic)."""
    flat = posterior.samples.reshape(-1, posterior.samples.shape[-1])
    idx = np.linspace(0, flat.shape[0] - 1, min(draws, flat.shape[0])).round().astype(int)
    return flat[idx]
