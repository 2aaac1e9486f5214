"""The calibration kind: its likelihood against scipy.stats and against sampling, its
gradient against finite differences, recovery of known parameters, the coverage of its
intervals over repeated synthetic data (slow), the R-hat refusal, and a small study run
end to end."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import CALIBRATION_STUDY as SMALL
from scipy import stats

from errorlab.analyses.calibration import convergence_verdict
from errorlab.model.scene import PERTURBATION_FIELDS
from errorlab.propagate.inference import (
    FittedExperiment,
    Parameter,
    Posterior,
    Prior,
    _closure_digest,
    log_likelihood,
    nuts_sampler,
    run_nuts,
    source_moments,
)
from errorlab.propagate.summary_likelihood import (
    linear_experiment,
    point_moments,
    statistic_moments,
    summary_loglik,
)

F = len(PERTURBATION_FIELDS)
FIELD = {n: i for i, n in enumerate(PERTURBATION_FIELDS)}


def design(rng, trials, targets, scopes, outputs=1, spread=0.0):
    """A linear experiment over ``scopes`` ({field index: scope}) with J drawn at random
    (the same at every target unless ``spread``); the other fields do not act."""
    j = np.zeros((targets, outputs, F))
    for i in scopes:
        j[:, :, i] = rng.normal(1.0, 0.3, (1, outputs)) + spread * rng.normal(
            size=(targets, outputs))
    scope = ["trial"] * F
    for i, s in scopes.items():
        scope[i] = s
    return linear_experiment(np.zeros((targets, outputs)), j, scope, trials, np.zeros(F))


def test_iid_likelihood_is_the_gaussian_mean_and_chi2_of_scipy():
    """Every source per target and the same J at every target: the points are iid
    N(mu, sigma^2), and the likelihood is x̄ ~ N(mu, sigma^2/n) times the density of
    s^2 from (n-1)s^2/sigma^2 ~ chi2(n-1)."""
    rng = np.random.default_rng(0)
    idx = {FIELD["joint_offset_theta2_deg"]: "target", FIELD["instrument_offset_x_mm"]: "target"}
    exp = design(rng, trials=4, targets=4, scopes=idx)
    n = 16

    @jax.jit  # compiled, as the sampler evaluates it (op by op: about 50 programs)
    def loglik(sd, mu, xbar, s):
        return summary_loglik(statistic_moments(*point_moments(exp, sd, mu)), xbar, s, n)

    for _ in range(5):
        sd = np.zeros(F)
        mu = np.zeros(F)
        for i in idx:
            sd[i] = rng.uniform(0.2, 2.0)
            mu[i] = rng.normal()
        xbar, s = rng.normal(), rng.uniform(0.3, 3.0)
        got = float(loglik(sd, mu, xbar, s)[0])
        jrow = exp.jacobian[0, 0]
        mean = float(jrow @ mu)
        var = float(np.sum((jrow * sd) ** 2))
        q = (n - 1) * s**2
        want = (stats.norm.logpdf(xbar, mean, np.sqrt(var / n))
                + stats.chi2.logpdf(q / var, n - 1) + np.log((n - 1) / var))
        assert got == pytest.approx(want, rel=1e-10, abs=1e-10)


@pytest.mark.parametrize("scopes", [("session", "trial", "target")])
def test_statistic_moments_match_sampling(scopes):
    """With sources at every scope and J varying by target, the exact moments of x̄ and
    q = (n-1) s^2 agree with 200 000 sampled Gaussian experiments."""
    rng = np.random.default_rng(1)
    idx = dict(zip([FIELD["robot_alignment_z_deg"], FIELD["instrument_offset_x_mm"],
                    FIELD["joint_offset_theta2_deg"]], scopes, strict=True))
    exp = design(rng, trials=4, targets=4, scopes=idx, spread=0.5)
    sd = np.zeros(F)
    mu = np.zeros(F)
    for i in idx:
        sd[i], mu[i] = rng.uniform(0.5, 1.5), rng.normal()
    m, sigma = point_moments(exp, sd, mu)
    mom = statistic_moments(m, sigma)
    y = rng.multivariate_normal(np.asarray(m[0]), np.asarray(sigma[0]), size=200_000)
    q = y.var(axis=1, ddof=1) * (y.shape[1] - 1)
    assert float(mom.mean[0]) == pytest.approx(y.mean(axis=1).mean(), abs=0.01)
    assert float(mom.mean_var[0]) == pytest.approx(y.mean(axis=1).var(), rel=0.02)
    assert float(mom.q_mean[0]) == pytest.approx(q.mean(), rel=0.01)
    assert float(mom.q_var[0]) == pytest.approx(q.var(), rel=0.03)
    # A session source with the same J at every target moves every point alike: it adds
    # to Var x̄ and nothing to E q; where J differs by target it adds to both.
    only_session = np.where(np.arange(F) == FIELD["robot_alignment_z_deg"], sd, 0.0)
    ms = statistic_moments(*point_moments(exp, only_session, np.zeros(F)))
    assert float(ms.q_mean[0]) > 0.01 and float(ms.mean_var[0]) > 0
    flat = design(rng, trials=4, targets=4, scopes=idx)
    ms = statistic_moments(*point_moments(flat, only_session, np.zeros(F)))
    assert float(ms.q_mean[0]) == pytest.approx(0.0, abs=1e-12)
    assert float(ms.mean_var[0]) > 0.1


PARAMS = [
    Parameter("kin_scale", "scale", ("joint_offset_theta2_deg", "joint_offset_theta4_deg"),
              Prior("lognormal", 1.0, 1.0), "1"),
    Parameter("align_sd_deg", "sd", ("robot_alignment_z_deg",), Prior("halfnormal", 2.0), "deg"),
    Parameter("attach_mean_mm", "mean", ("instrument_attachment_mm",), Prior("normal", 0.0, 1.0),
              "mm"),
]
SCOPES = {"joint_offset_theta2_deg": "target", "joint_offset_theta4_deg": "target",
          "robot_alignment_z_deg": "session", "instrument_attachment_mm": "session"}


def fitted_design(rng, trials, targets=4, outputs=3):
    j = np.zeros((targets, outputs, F))
    for n in SCOPES:
        j[:, :, FIELD[n]] = rng.normal(0.0, 1.0, (1, outputs)) + 0.1 * rng.normal(
            size=(targets, outputs))
    scope = ["trial"] * F
    for n, s in SCOPES.items():
        scope[FIELD[n]] = s
    base_sd = np.zeros(F)
    for n in SCOPES:
        base_sd[FIELD[n]] = 0.5
    return linear_experiment(np.zeros((targets, outputs)), j, scope, trials, np.zeros(F)), \
        base_sd


def simulate_summary(rng, exp, base_sd, values):
    """The reported mean and SD of one experiment drawn from the Gaussian linear model
    with the parameters at ``values``: every source drawn at its scope."""
    sd, mu = source_moments(PARAMS, jnp.asarray(values), base_sd, np.zeros(F))
    m, sigma = point_moments(exp, sd, mu)
    y = np.stack([rng.multivariate_normal(np.asarray(m[k]), np.asarray(sigma[k]))
                  for k in range(m.shape[0])])
    return y.mean(axis=1), y.std(axis=1, ddof=1)


def test_likelihood_gradient_matches_finite_differences():
    rng = np.random.default_rng(2)
    exp, base_sd = fitted_design(rng, trials=4)
    xm, xs = simulate_summary(rng, exp, base_sd, [2.0, 1.0, 0.5])
    fitted = [FittedExperiment(exp, base_sd, np.zeros(F), xm, xs)]

    # compiled, as the sampler evaluates it (op by op: about 130 programs of their own)
    f = jax.jit(lambda v: log_likelihood(PARAMS, v, fitted))
    grad = jax.jit(jax.grad(f))

    for v in ([2.0, 1.0, 0.5], [0.7, 2.5, -0.3]):
        v = jnp.asarray(v)
        g = np.asarray(grad(v))
        h = 1e-6
        fd = [(float(f(v + h * e)) - float(f(v - h * e))) / (2 * h) for e in np.eye(3)]
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-7)


def posterior_interval(post, level=0.9):
    flat = post.samples.reshape(-1, post.samples.shape[-1])
    return np.quantile(flat, [(1 - level) / 2, (1 + level) / 2], axis=0)


@pytest.mark.slow
def test_recovers_known_parameters_from_data_the_model_simulated():
    """Four experiments of 12 trials x 4 targets drawn from the model at known values:
    the 90 % intervals of the scale and the mean hold the truth, and the data pin them
    down (contraction of the SD against the prior). The session SD, seen through three
    session draws only, is only loosely constrained: that is what the data can say."""
    rng = np.random.default_rng(3)
    truth = np.array([3.0, 1.5, 0.8])
    fitted = []
    for _ in range(4):
        exp, base_sd = fitted_design(rng, trials=12)
        xm, xs = simulate_summary(rng, exp, base_sd, truth)
        fitted.append(FittedExperiment(exp, base_sd, np.zeros(F), xm, xs))
    post = run_nuts(PARAMS, fitted, seed=0, chains=2, warmup=300, samples=500)
    lo, hi = posterior_interval(post)
    assert np.all(post.rhat < 1.01), post.rhat
    assert lo[0] <= truth[0] <= hi[0] and lo[2] <= truth[2] <= hi[2], (lo, hi)
    flat = post.samples.reshape(-1, 3)
    prior_sd = [p.prior.scipy().std() for p in PARAMS]
    contraction = 1 - flat.std(axis=0) / prior_sd
    assert contraction[0] > 0.9 and contraction[2] > 0.5, contraction


@pytest.mark.slow  # two NUTS compilations, ~11 s with a cold cache
def test_nuts_draws_from_the_kept_program_equal_the_plain_jit(tmp_path, monkeypatch):
    """The NUTS program written to disk and read back (a later run) gives the draws of
    the same program without a cache, bit for bit."""
    from errorlab import traced

    rng = np.random.default_rng(5)
    exp, base_sd = fitted_design(rng, trials=4)
    xm, xs = simulate_summary(rng, exp, base_sd, np.array([1.0, 1.0, 0.2]))
    fitted = [FittedExperiment(exp, base_sd, np.zeros(F), xm, xs)]
    settings = dict(chains=2, warmup=60, samples=40)
    monkeypatch.setattr(traced, "_folder", lambda: None)
    plain = nuts_sampler(PARAMS, fitted, **settings)(3, [(xm, xs)])
    monkeypatch.setattr(traced, "_folder", lambda: tmp_path)
    written = nuts_sampler(PARAMS, fitted, **settings)(3, [(xm, xs)])
    read = nuts_sampler(PARAMS, fitted, **settings)(3, [(xm, xs)])
    assert len(list(tmp_path.glob("nuts-*.bin"))) == 1
    for post in (written, read):
        np.testing.assert_array_equal(post.samples, plain.samples)
        assert post.divergences == plain.divergences
    assert plain.samples.shape == (2, 40, 3)
    assert not np.array_equal(plain.samples[0], plain.samples[1])  # two chains, two keys


def test_the_nuts_program_is_named_by_its_constants():
    """The NUTS program holds the priors and designs as constants: another prior or
    another design is another program; other data (an argument) is the same one."""
    rng = np.random.default_rng(5)
    exp, base_sd = fitted_design(rng, trials=4)
    xm, xs = simulate_summary(rng, exp, base_sd, np.array([1.0, 1.0, 0.2]))
    fitted = [FittedExperiment(exp, base_sd, np.zeros(F), xm, xs)]
    other_prior = [PARAMS[0]._replace(prior=Prior("lognormal", 1.0, 0.5)), *PARAMS[1:]]
    other_design = [fitted[0]._replace(base_sd=base_sd * 2)]
    names = {_closure_digest(p, f) for p, f in
             [(PARAMS, fitted), (other_prior, fitted), (PARAMS, other_design)]}
    assert len(names) == 3
    assert _closure_digest(list(PARAMS), [fitted[0]._replace(measured_mean=xm + 1)]) == \
        _closure_digest(PARAMS, fitted)  # the data are an argument, not a constant


@pytest.mark.slow
def test_interval_coverage_over_repeated_synthetic_data():
    """Truths drawn from the prior, one seed-sized experiment (4 trials x 4 targets)
    simulated at each, fitted: each parameter's 90 % interval holds its truth in a
    number of the 40 data sets within the central 99.8 % of Binomial(40, 0.9)."""
    rng = np.random.default_rng(4)
    exp, base_sd = fitted_design(rng, trials=4)
    reps = 40
    hits = np.zeros(3, int)
    fitted = [FittedExperiment(exp, base_sd, np.zeros(F), np.zeros(3), np.ones(3))]
    sample = nuts_sampler(PARAMS, fitted, chains=2, warmup=200, samples=400)
    for r in range(reps):
        truth = np.array([p.prior.scipy().rvs(random_state=rng) for p in PARAMS])
        post = sample(r, [simulate_summary(rng, exp, base_sd, truth)])
        lo, hi = posterior_interval(post)
        hits += (lo <= truth) & (truth <= hi)
    low, high = stats.binom.ppf([0.001, 0.999], reps, 0.9)
    print(f"90 % intervals holding the truth, per parameter: {hits} of {reps}")
    assert np.all((hits >= low) & (hits <= high)), (hits, low, high)


def test_convergence_is_refused_above_the_rhat_limit():
    samples = np.zeros((2, 10, 2))
    ok = Posterior(("a", "b"), samples, np.array([1.001, 1.009]), np.array([900.0, 800.0]), 0)
    bad = ok._replace(rhat=np.array([1.001, 1.05]), divergences=3)
    assert convergence_verdict(ok)[0] is True
    converged, text, div = convergence_verdict(bad)
    assert converged is False and "NOT converged" in text and "b (1.050)" in text
    assert div == 3 and "3 divergent" in text




@pytest.mark.slow  # ~30 s on a loaded machine: the model compiles for this scenario
def test_a_small_calibration_study_runs_end_to_end(tmp_path):
    from errorlab.cli import main

    path = tmp_path / "cal.toml"
    path.write_text(SMALL)
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    cal = summary["calibration"]
    assert cal["fit"] == ["function5"] and cal["predict"] == ["whole_workflow"]
    assert isinstance(cal["converged"], bool)
    import pandas as pd

    draws = pd.read_csv(tmp_path / "out" / "posterior.csv")
    for name, p in cal["parameters"].items():
        sd = draws[name].std(ddof=1)
        assert p["posterior_mean"] == pytest.approx(draws[name].mean())
        if p["contraction_scale"] == "log":
            sd, prior_sd = np.log(draws[name]).std(ddof=1), 1.0  # the prior's sd_log
        else:
            prior_sd = p["prior_sd"]
        assert p["contraction"] == pytest.approx(1 - sd / prior_sd)
        assert p["prior_interval"][0] < p["prior_mean"] < p["prior_interval"][1]
    roles = [c["note"].split(":")[0] for c in summary["predictive"]]
    assert roles == ["Posterior predictive, fitted (in sample)",
                     "Posterior predictive, held out (out of sample)"]
    assert (tmp_path / "out" / "figures" / "calibration_posteriors.png").exists()


def test_an_output_no_source_moves_is_refused_before_sampling(tmp_path, capsys):
    """With the depth fitted and no source of the study moving it, the run stops with
    one line naming the key and the output, exit 2, nothing written."""
    from errorlab.cli import main

    path = tmp_path / "cal.toml"
    path.write_text(SMALL.replace('outputs = ["theta2_error_deg", "theta4_error_deg"]\n', ""))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "calibration.outputs = 'depth_error_mm'" in err[0], err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("prior", [Prior("halfnormal", 2.0), Prior("lognormal", 1.0, 1.5),
                                   Prior("normal", 0.0, 1.0)])
def test_the_prior_line_spans_the_posterior_figure_s_axis(prior):
    """The marginal panel's prior is drawn over the whole x axis (the prior's central
    mass and the posterior's range), also where the posterior reaches beyond that mass."""
    from types import SimpleNamespace

    from errorlab.analyses.calibration_report import marginal_panel
    from errorlab.report import figures as Fig

    draws = prior.scipy().rvs(size=4000, random_state=1) * 3.0  # wider than the prior
    p = Parameter("a", "sd", ("robot_alignment_z_deg",), prior, "deg")
    r = SimpleNamespace(posterior=SimpleNamespace(samples=draws.reshape(2, -1, 1)),
                        summary=SimpleNamespace(parameters={"a": SimpleNamespace(
                            posterior_interval=list(np.quantile(draws, [0.05, 0.95])))}))
    panel = marginal_panel(None, r, 0, p)
    ax = Fig.plot_marginal(panel["draws"], panel["prior_x"], panel["prior_density"],
                           panel["interval"], label="a", log=panel["log"])
    line = next(ln for ln in ax.get_lines() if ln.get_label() == "prior")
    x = line.get_xdata()
    assert (x.min(), x.max()) == pytest.approx(ax.get_xlim(), rel=1e-12)
    assert x.max() > prior.scipy().ppf(0.975)  # beyond the prior's central mass
