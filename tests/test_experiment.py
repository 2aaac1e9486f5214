"""The experiment simulated as run (propagate.experiment) against the analytic sampling
distributions of a linear-Gaussian case, and the scopes.

theta2_error_deg = joint_offset_theta2_deg exactly (1 deg/deg: the executed joint is off
by the offset and nothing else changes), so with that source alone an experiment of
n = trials x targets points is a sample of N(0, sigma^2) when the source is drawn per
target: mean ~ N(0, sigma^2 / n) and (n - 1) s^2 / sigma^2 ~ chi^2(n - 1). Drawn once
per session, all n points are equal: mean ~ N(0, sigma^2) and s = 0."""

import numpy as np
import pytest
from scipy import stats

from errorlab.model.scene import PERTURBATION_FIELDS
from errorlab.model.workflow import make_scenario
from errorlab.outputs import OUTPUT_NAMES
from errorlab.propagate.experiment import predictive_check, simulate_experiment
from errorlab.propagate.montecarlo import run_montecarlo
from errorlab.propagate.problem import Problem
from errorlab.sources import normal

SIGMA = 0.7
K = OUTPUT_NAMES.index("theta2_error_deg")
# The model program of one block's rows, for every experiment here: the one
# test_the_experiment_runs_the_monte_carlo_s_compiled_model and tests/test_propagation.py's
# block-sized runs (the same scenario) use, compiled once rather than once more at the
# default 16 384 rows. The statistics do not depend on it.
CHUNK = 1024


@pytest.fixture(scope="module")
def problem():
    sc = make_scenario([[170, 0], [170, 90], [170, 180], [170, 270]], [180, 0])
    return Problem(sc, {"joint_offset_theta2_deg": normal(SIGMA)})


def test_per_target_scope_gives_the_textbook_sampling_distributions(problem):
    d = simulate_experiment(problem, {"joint_offset_theta2_deg": "target"}, trials=4,
                            replications=3000, seed=1, chunk_size=CHUNK)
    n = 16
    # KS tests at the 1e-3 level: a correct simulator fails one of the two with
    # probability about 2e-3
    assert stats.kstest(d.mean[:, K], stats.norm(0, SIGMA / np.sqrt(n)).cdf).pvalue > 1e-3
    q = (n - 1) * d.sd[:, K] ** 2 / SIGMA**2
    assert stats.kstest(q, stats.chi2(n - 1).cdf).pvalue > 1e-3


def test_session_scope_makes_the_points_equal(problem):
    d = simulate_experiment(problem, {"joint_offset_theta2_deg": "session"}, trials=4,
                            replications=3000, seed=2, chunk_size=CHUNK)
    np.testing.assert_allclose(d.sd[:, K], 0.0, atol=1e-9)
    assert stats.kstest(d.mean[:, K], stats.norm(0, SIGMA).cdf).pvalue > 1e-3


def test_trial_scope_is_between(problem):
    """Per trial (the same value at the 4 targets of a trial): the mean of 16 points is
    the mean of 4 independent values, N(0, sigma^2 / 4), and E[s^2] = sigma^2 (n - 4) /
    (n - 1) x 4 / 4 ... exactly: s^2 = (4 / 15) sum_i (x_i - xbar)^2, E = (4 / 15) 3
    sigma^2 = 0.8 sigma^2."""
    d = simulate_experiment(problem, {"joint_offset_theta2_deg": "trial"}, trials=4,
                            replications=3000, seed=3, chunk_size=CHUNK)
    assert stats.kstest(d.mean[:, K], stats.norm(0, SIGMA / 2).cdf).pvalue > 1e-3
    # the mean of 3000 draws of s^2 has a relative SE of about sqrt(2/3)/sqrt(3000) = 1.5 %
    assert np.mean(d.sd[:, K] ** 2) == pytest.approx(0.8 * SIGMA**2, rel=0.06)


def test_same_seed_same_numbers(problem):
    a = simulate_experiment(problem, {"joint_offset_theta2_deg": "target"}, 4, 200, seed=5,
                            chunk_size=CHUNK)
    b = simulate_experiment(problem, {"joint_offset_theta2_deg": "target"}, 4, 200, seed=5,
                            chunk_size=CHUNK)
    np.testing.assert_array_equal(a.mean, b.mean)


def test_predictive_check():
    draws = np.arange(1000.0)
    c = predictive_check(draws, 10.0, 0.9)
    assert c.verdict == "below" and c.p_below == pytest.approx(0.011)
    assert c.p_two_sided == pytest.approx(0.022)
    assert predictive_check(draws, 500.0, 0.9).verdict == "inside"
    assert predictive_check(draws, 2000.0, 0.9).p_two_sided == 0.0


def test_the_experiment_runs_the_monte_carlo_s_compiled_model(problem, compiled_programs):
    """One model program per study: the experiment's rows reach the model in the Monte
    Carlo chunks' shape and call signature, so nothing is compiled (or loaded from the
    cache) for them. JAX logs every compilation, cache loads included, under
    ``jax_log_compiles``."""
    run_montecarlo(problem, 1024, seed=1, chunk_size=CHUNK)
    with compiled_programs() as found:
        simulate_experiment(problem, {"joint_offset_theta2_deg": "target"}, trials=4,
                            replications=16, seed=5, chunk_size=CHUNK)  # 256 rows
    model = [m for m in found if f"float64[{CHUNK},{len(PERTURBATION_FIELDS)}]" in m]
    assert not model, model[0][:200]
