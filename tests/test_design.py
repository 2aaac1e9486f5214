"""The design kind (issue 15): the smoothed objective's gradient against finite
differences, the optimiser on problems whose optimum is known analytically, the smoothing
bias against its stated bound, the verification's intervals, and a run from a study file
to summary.json and the report."""

from __future__ import annotations

import json
import math
import tomllib
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, stats

from errorlab.analyses import common
from errorlab.analyses import design_verify as V
from errorlab.analyses.design import design_problem, headline
from errorlab.analyses.design_config import region_grid
from errorlab.cli import main
from errorlab.propagate.descent import Settings, descend
from errorlab.propagate.optimise import Objective, StageDraws, Variable
from errorlab.propagate.smooth import (
    BOUND_WINDOW,
    bias_bound,
    smooth_indicator,
    smoothed_all,
    spec_margin,
    window_density,
)
from errorlab.study import parse_study

SMALL = """
[study]
kind = "design"
[scenario]
targets_deg = [[165, 90]]
centre_deg = [180, 0]
[sources]
trocar_roll_deg = "default"
instrument_offset_x_mm = "default"
joint_offset_theta2_deg = "default"
eye_tilt_x_deg = "default"
[analysis]
seed = 3
[design]
samples = 256
verify_samples = 2048
iterations = 20
learning_rate = 0.1
temperatures = [0.2, 0.05]
[design.variables]
trocars.ring_radius_mm = [8.3, 9.0]
trocars.offsets_deg = [[-40, -11], [-10, 10], [11, 40]]
planner.theta_ini_deg = [15, 31]
[design.objective]
measure = "probability"
outputs = ["tip_error_mm", "theta2_error_deg"]
limits = [0.5, 0.4]
[design.constraints]
outside_working_angle = 0.0
"""


@pytest.fixture(scope="module")
def small():
    """The small study's problem on its own side, and the draws of its first stage."""
    study = parse_study(tomllib.loads(SMALL), "small.toml")
    problem = design_problem(study, int(study.scenario.layout.side),
                             common.problem_of(study).draws)
    return problem, problem.stage_draws(0)


# --- the gradient -----------------------------------------------------------------------------

@pytest.mark.parametrize("temperature", [0.2, 0.05])
def test_gradient_matches_finite_differences_of_the_smoothed_objective(small, temperature):
    """Forward-mode autodiff of the smoothed objective and of the constraint's penalty
    (smooth planner, common random numbers) against central differences of the same
    functions on the same draws, in every design variable."""
    problem, draws = small
    u0 = np.asarray(problem.start, dtype=float)
    jac, aux = problem.gradient(jnp.asarray(u0), draws.x, temperature, 1.0)
    assert float(aux["penalty"]) > 0  # the constraint is active: its gradient is tested too
    h = 1e-5
    for j in range(len(u0)):
        up, down = u0.copy(), u0.copy()
        up[j] += h
        down[j] -= h
        _, a_up = problem.gradient(jnp.asarray(up), draws.x, temperature, 1.0)
        _, a_down = problem.gradient(jnp.asarray(down), draws.x, temperature, 1.0)
        for row in ("objective", "penalty"):
            fd = (float(a_up[row]) - float(a_down[row])) / (2 * h)
            ad = float(jac["score" if row == "objective" else "penalty"][j])
            # rounding of the differences: 1e-16 of the value over the step
            noise = 1e-10 * max(1.0, abs(float(aux[row])))
            assert ad == pytest.approx(fd, rel=1e-5, abs=noise), (problem.variables[j].name,
                                                                  row, ad, fd)
    # the samples' shares average to the gradient (their spread is its standard error)
    assert np.allclose(np.mean(np.asarray(jac["influence"]), axis=0), jac["score"],
                       rtol=1e-10, atol=1e-14)
    # not a vacuous comparison: the trocar ring and the main trocar move the objective
    assert np.count_nonzero(np.abs(np.asarray(jac["score"])) > 1e-6) >= 2


def test_check_names_the_design_programs_shapes(small):
    """``errorlab check``'s compiled shapes are those of the problem a run builds: the
    stage's draws, the cases x targets, the design variables and the discrete chunk."""
    problem, draws = small
    study = parse_study(tomllib.loads(SMALL), "small.toml")
    shapes = study.analysis_kind.estimate(study).shapes
    cases, targets = np.shape(problem.cases.weights)
    grid = f"{cases} case(s) x {targets} target(s)"
    for part in (f"gradient in the {len(problem.variables)} design variables",
                 f"on {draws.x.shape[0]:,} draws x {grid}",
                 f"on chunks of {problem.chunk:,} draws x {grid}"):
        assert part in shapes, (part, shapes)


def test_the_design_programs_are_named_by_their_constants(small):
    """The gradient and discrete programs hold the scenario, the cases, the variables
    and the objective as constants, and are kept on disk under a hash of them: another
    value of any of them is another program."""
    import dataclasses

    problem, _ = small
    base = problem._constants_digest
    assert base == dataclasses.replace(problem)._constants_digest  # the same constants
    sc = problem.scenario
    others = [
        dataclasses.replace(problem, scenario=dataclasses.replace(
            sc, layout=dataclasses.replace(sc.layout, ring_radius_mm=sc.layout.ring_radius_mm
                                           + 0.1))),
        dataclasses.replace(problem, cases=problem.cases._replace(
            weights=problem.cases.weights * 0.5)),
        dataclasses.replace(problem, variables=problem.variables[:-1]),
        dataclasses.replace(problem, objective=problem.objective._replace(
            limits=tuple(2 * v for v in problem.objective.limits))),
    ]
    assert len({base, *(p._constants_digest for p in others)}) == 5


# --- the smoothing bias -----------------------------------------------------------------------

def _abs_normal_cdf(x, mu, s):
    if x <= 0:
        return 0.0
    return stats.norm.cdf((x - mu) / s) - stats.norm.cdf((-x - mu) / s)


def _abs_normal_pdf(x, mu, s):
    return stats.norm.pdf((x - mu) / s) / s + stats.norm.pdf((-x - mu) / s) / s


@pytest.mark.parametrize("mu, s, limit, t", [(0.0, 0.6, 1.0, 0.05), (0.3, 0.5, 1.0, 0.2),
                                             (0.8, 0.3, 1.0, 0.1), (-0.2, 1.5, 0.5, 0.05)])
def test_smoothed_probability_is_the_logistic_blur_and_its_bias_is_within_the_bound(
        mu, s, limit, t):
    """For y ~ N(mu, s) (|y| has a closed-form CDF F): E sigmoid((L - |y|) / (t L)) equals
    E F(L - tau e) with e standard logistic (the module's identity), and its distance to
    P = F(L) is within the first-order bound with the true largest density near L; the
    second-order term (pi^2/6) tau^2 f'(L) is the bias for small tau."""
    tau = t * limit
    blurred = integrate.quad(lambda y: float(smooth_indicator(spec_margin(y, limit), t))
                             * stats.norm.pdf(y, mu, s), -np.inf, np.inf, limit=200)[0]
    logistic = integrate.quad(lambda e: _abs_normal_cdf(limit - tau * e, mu, s)
                              * stats.logistic.pdf(e), -60, 60, limit=400)[0]
    assert blurred == pytest.approx(logistic, abs=1e-9)
    exact = _abs_normal_cdf(limit, mu, s)
    grid = np.linspace(max(0.0, limit - BOUND_WINDOW * tau), limit + BOUND_WINDOW * tau, 4001)
    f_max = float(np.max(_abs_normal_pdf(grid, mu, s)))
    assert abs(blurred - exact) <= bias_bound(f_max, tau)
    if t <= 0.05:
        eps = 1e-5
        slope = (_abs_normal_pdf(limit + eps, mu, s) - _abs_normal_pdf(limit - eps, mu, s)) / (
            2 * eps)
        assert blurred - exact == pytest.approx(math.pi**2 / 6 * tau**2 * slope, rel=0.1,
                                                abs=2e-5)


def test_bias_at_the_final_temperature_is_within_the_stated_bound(small):
    """On the small study's draws at its final temperature: smoothed minus hard P (the
    same draws, smooth planner) within the bound the report states, with f_max from the
    draws' histogram near each limit (the bounds of the two outputs add)."""
    problem, draws = small
    t = 0.05
    _, aux = problem.gradient(jnp.asarray(problem.start), draws.x, t, 1.0)
    density = np.atleast_2d(np.asarray(aux["density"]))
    bound = sum(bias_bound(float(row.max()), t * lim)
                for row, lim in zip(density, problem.objective.limits, strict=True))
    measured = float(aux["objective"]) - float(aux["hard"])
    assert measured == pytest.approx(float(aux["bias"]), abs=1e-12)
    assert abs(measured) <= bound
    assert bound < 0.5  # the bound says something at this temperature


def test_window_density_of_a_known_distribution():
    """f_max of the bound from a histogram: a uniform sample on [0, 2] has density 1/2."""
    x = np.random.default_rng(0).uniform(0.0, 2.0, 400_000)
    f_max, f_min = window_density(x, np.ones_like(x), 1.0, 0.05)
    assert f_max == pytest.approx(0.5, rel=0.05)
    assert f_min == pytest.approx(0.5, rel=0.05)


# --- the optimiser ------------------------------------------------------------------------------

class ShiftProblem:
    """A design problem with a known optimum: y = x + d - mu, x ~ N(0, 1) (the stage's
    common draws), objective P(|y| <= 1), maximised at d = mu (the density of y is
    symmetric and unimodal about d - mu). It offers what ``descend`` uses of a
    ``DesignProblem``; the smoothing is the design kind's own."""

    def __init__(self, mu: float, low: float, high: float, start: float, n: int = 4096):
        self.mu, self.n = mu, n
        self.variables = (Variable("d_mm", "mm", low, high, start),)
        self.objective = Objective("probability", ("tip_error_mm",), (1.0,), 0.0, 0.0, (),
                                   1.0)
        self.lows, self.spans = np.array([low]), np.array([high - low])
        self.start = (np.array([start]) - self.lows) / self.spans
        self.gradient = jax.jit(jax.jacfwd(self._value, has_aux=True))

    def values(self, u):
        return self.lows + np.asarray(u) * self.spans

    def stage_draws(self, stage: int) -> StageDraws:
        return StageDraws(jax.random.normal(jax.random.PRNGKey(stage), (self.n,),
                                            dtype=jnp.float64), stage)

    def _value(self, u, x, temperature, scale):
        d = self.lows[0] + u[0] * self.spans[0]
        soft, hard = smoothed_all(spec_margin(x + d - self.mu, 1.0)[:, None], temperature)
        zero = jnp.zeros(0)
        rows = dict(score=jnp.mean(soft), influence=soft, penalty=jnp.zeros(()), rates=zero,
                    influence_rates=jnp.zeros((self.n, 0)))
        aux = dict(objective=jnp.mean(soft), hard=jnp.mean(hard), penalty=jnp.zeros(()),
                   rates=zero, hard_rates=zero, penalty_slope=zero)
        return rows, aux


SETTINGS = Settings(learning_rate=0.08, iterations=15, temperatures=(0.2, 0.1, 0.05))


def test_optimiser_finds_the_analytic_optimum():
    """From d = 0.5 in [0, 4], projected Adam over three temperature stages ends at
    d = mu = 2.7 within the draws' resolution (4096 draws: the sample optimum moves by
    about 1/sqrt(4096) of the unit SD; 0.1 allows for the hold rule's 2 standard errors)."""
    problem = ShiftProblem(mu=2.7, low=0.0, high=4.0, start=0.5)
    d = descend(problem, SETTINGS)
    final = problem.values(d.u)[0]
    assert final == pytest.approx(2.7, abs=0.1)
    objective = [s.objective for s in d.path]
    assert objective[-1] > objective[0] + 0.1  # P(|N(-2.2, 1)| <= 1) = 0.11 -> 0.68
    assert all(0.0 <= s.values[0] <= 4.0 for s in d.path)


def test_optimiser_stops_at_the_bound_beyond_which_the_optimum_lies():
    """The optimum d = 5 outside the bounds [0, 4]: the projection keeps every iterate in
    the box and the design ends exactly on the high bound."""
    problem = ShiftProblem(mu=5.0, low=0.0, high=4.0, start=1.0)
    d = descend(problem, SETTINGS)
    assert problem.values(d.u)[0] == 4.0
    assert all(0.0 <= s.values[0] <= 4.0 for s in d.path)


MAIN_TROCAR = SMALL.split("[design]")[0].replace("[[165, 90]]", "[[150, 120]]") + """\
[design]
samples = 1024
[design.variables]
trocars.offsets_deg = [[-40, -11], [-10, 10], [11, 40]]
[design.objective]
measure = "probability"
outputs = ["theta2_error_deg"]
limits = [0.3]
"""


@pytest.mark.slow
def test_optimiser_does_not_chase_the_noise_of_its_draws():
    """On the model: P(|theta2 error| <= 0.3 deg) for a target at (150, 120) deg against
    the main trocar's clock offset. On 1024 draws the smoothed objective has an interior
    maximum (offset +4 deg, 0.295 against 0.288 at the baseline 0 deg), but its gradient
    at the baseline is within 2 standard errors of zero, and on 4096 draws the slope
    there is negative: the maximum of the 1024 is their noise. The optimiser holds the
    variable (and the outer trocars, which this target never uses) at the baseline."""
    from errorlab.propagate.descent import ascent_with_se

    def gradient(samples, u1):
        study = parse_study(tomllib.loads(MAIN_TROCAR.replace("samples = 1024",
                                                              f"samples = {samples}")), "m.toml")
        problem = design_problem(study, 3, common.problem_of(study).draws)
        u = np.asarray(problem.start, dtype=float)
        u[1] = u1
        jac, aux = problem.gradient(jnp.asarray(u), problem.stage_draws(0).x, 0.2, 1.0)
        g, se = ascent_with_se(problem, {k: np.asarray(v) for k, v in jac.items()},
                               {k: np.asarray(v) for k, v in aux.items()})
        return problem, g[1], se[1], float(aux["objective"])

    problem, g, se, at_start = gradient(1024, 0.5)
    _, _, _, at_peak = gradient(1024, 0.7)
    assert at_peak > at_start + 0.005 and 0 < g < 2 * se
    assert gradient(4096, 0.5)[1] < 0
    d = descend(problem, Settings(learning_rate=0.05, iterations=60, temperatures=(0.2,)))
    assert np.array_equal(d.u, problem.start)
    assert all(all(step.held) for step in d.path)


# --- the verification ------------------------------------------------------------------------

def _wilson_textbook(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson (1927): (p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n)."""
    p = k / n
    centre = p + z * z / (2 * n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (centre - half) / (1 + z * z / n), (centre + half) / (1 + z * z / n)


def test_one_target_gives_the_plain_wilson_interval():
    hits = np.zeros(1000)
    hits[:437] = 1.0
    e = V.proportion(hits)
    low, high = _wilson_textbook(437, 1000)
    assert (e.value, e.n_effective, e.interval) == (0.437, 1000, "Wilson")
    assert (e.ci_low, e.ci_high) == (pytest.approx(low, abs=1e-12), pytest.approx(high,
                                                                                 abs=1e-12))


def test_effective_sample_size_of_pooled_targets():
    """Targets that always agree pool to N; independent ones to about N T."""
    rng = np.random.default_rng(1)
    one = (rng.random((20000, 1, 1)) < 0.4)
    w4 = np.full((1, 4), 0.25)
    same = V.proportion(V.pooled(np.repeat(one, 4, axis=2), w4))
    assert same.n_effective == pytest.approx(20000, rel=1e-9)
    independent = V.proportion(V.pooled(rng.random((20000, 1, 4)) < 0.4, w4))
    assert independent.n_effective == pytest.approx(80000, rel=0.05)


def test_paired_difference_verdicts():
    """The same design: difference 0, not significant; a design that fixes 3 % of the
    failures: better; one that breaks 3 % of the successes: worse; 0.2 % of 2000 draws
    changed for the better (4 draws) are not enough: the normal interval alone is above
    zero, the exact sign test (p = 2 / 2^4 = 0.125) is not."""
    rng = np.random.default_rng(2)
    base = (rng.random(2000) < 0.5).astype(float)
    same = V.paired_difference(base, base, True)
    assert (same.estimate, same.improves, same.verdict) == (0.0, False, "not significant")
    flips = rng.random(2000)
    better = np.where((base == 0) & (flips < 0.06), 1.0, base)
    assert V.paired_difference(better, base, True).verdict == "better"
    worse = np.where((base == 1) & (flips < 0.06), 0.0, base)
    assert V.paired_difference(worse, base, True).verdict == "worse"
    few = base.copy()
    few[np.flatnonzero(base == 0)[:4]] = 1.0
    r = V.paired_difference(few, base, True)
    assert r.ci_low > 0  # what the normal interval alone would call an improvement
    assert (r.discordant_better, r.discordant_worse) == (4, 0)
    assert r.sign_test_p == pytest.approx(0.125, abs=1e-12)
    assert r.verdict == "not significant" and not r.improves


def test_pooled_differences_are_tested_on_their_mean_not_their_signs():
    """Pooled over targets, a design can gain more where it gains than it loses where it
    loses: as many draws better as worse, mean +0.002. The sign-flip test of the mean
    finds it; a count of signs would not."""
    rng = np.random.default_rng(5)
    u = rng.random(40000)
    d = np.where(u < 0.1, 0.04, np.where(u < 0.2, -0.02, 0.0))
    base = np.full(40000, 0.5)
    r = V.paired_difference(base + d, base, True)
    assert abs(r.discordant_better - r.discordant_worse) < 300
    assert r.sign_test_p < 0.001 and r.verdict == "better"
    assert "sign-flip" in r.method


def test_the_sign_flip_test_needs_no_scipy_stats(monkeypatch):
    """Only the exact sign test uses scipy.stats (0.7-1 s to import; the shipped design
    study runs the sign-flip test): with it unimportable, the sign-flip test of pooled
    differences still runs; the exact test is what asks for it."""
    import sys

    monkeypatch.setitem(sys.modules, "scipy.stats", None)  # any import of it now fails
    p, test = V.symmetry_test(np.array([0.04, -0.02, 0.03, 0.05, -0.01]), flips=64)
    assert "sign-flip" in test and 0 < p <= 1
    with pytest.raises(ImportError):
        V.symmetry_test(np.array([1.0, -1.0, 1.0]))


@pytest.mark.slow
def test_sign_flip_test_holds_its_level():
    """Under "no difference" (d_i symmetric about 0) the test rejects at 0.05 about 5 % of
    the time (400 replications, 3 binomial SD)."""
    rng = np.random.default_rng(6)
    rejected = sum(V.symmetry_test(rng.choice((-0.04, 0.0, 0.0, 0.04), 300) * rng.random(300),
                                   flips=500, seed=i)[0] < 0.05 for i in range(400))
    assert abs(rejected / 400 - 0.05) <= 3 * math.sqrt(0.05 * 0.95 / 400)


@pytest.mark.slow
def test_paired_difference_interval_covers_the_true_difference():
    """Coverage over 1000 replications of 2000 paired draws (P = 0.5; the optimum fixes
    10 % of the failures and breaks 6 % of the successes, about 160 discordant draws):
    the true difference 0.5 (0.10 - 0.06) = 0.02 is covered 95 % of the time within the
    binomial spread (3 SD). With few discordant draws it is not (the verdicts test)."""
    rng = np.random.default_rng(3)
    covered = 0
    for _ in range(1000):
        base = (rng.random(2000) < 0.5).astype(float)
        flips = rng.random(2000)
        opt = np.where(base == 0, (flips < 0.10).astype(float), (flips >= 0.06).astype(float))
        r = V.paired_difference(opt, base, True)
        covered += r.ci_low <= 0.02 <= r.ci_high
    assert abs(covered / 1000 - 0.95) <= 3 * math.sqrt(0.95 * 0.05 / 1000)


def test_region_weights_are_the_areas_of_the_cap():
    """Area weighting: the pole's cell is the cap within half a step of the pole, each
    ring the band between the half steps, split equally over phi, as fractions of the cap
    within the region's edge; they sum to 1."""
    region = {"pole_angle_max_deg": 30.0, "pole_angle_step_deg": 10.0, "phi_step_deg": 45.0,
              "weighting": "area"}
    cases = region_grid(region)
    w = cases.weights[:, 0]
    cap = 1 - math.cos(math.radians(30))
    assert w.sum() == pytest.approx(1.0, abs=1e-12)
    assert w[0] == pytest.approx((1 - math.cos(math.radians(5))) / cap, rel=1e-12)
    ring = (math.cos(math.radians(15)) - math.cos(math.radians(25))) / cap / 8
    assert w[9] == pytest.approx(ring, rel=1e-12)  # the 20 deg ring's first point
    assert cases.centres_deg[9].tolist() == [160.0, 0.0]
    assert len(w) == 1 + 3 * 8


# --- a run from a study file ------------------------------------------------------------------

INERT = SMALL.split("[design.variables]")[0].replace("samples = 256", "samples = 128") + """\
[design.variables]
planner.tilt_limit_deg = [5, 30]
[design.objective]
measure = "probability"
outputs = ["tip_error_mm"]
limits = [0.5]
"""


def test_headline_follows_the_verdict():
    """The one sentence of the report and of `errorlab run` says what the verification
    found, from its numbers: better, not significant, worse."""
    rng = np.random.default_rng(4)
    b = (rng.random(40000) < 0.42).astype(float)
    flips = rng.random(40000)
    cases = ((np.where((b == 0) & (flips < 0.02), 1.0, b), "significantly better"),
             (b, "does NOT beat the baseline significantly"),
             (np.where((b == 1) & (flips < 0.02), 0.0, b), "significantly WORSE"))
    for opt, text in cases:
        summary = types.SimpleNamespace(
            objective={"label": "P(tip_error_mm <= 1 mm)", "measure": "probability",
                       "unit": ""}, baseline=V.proportion(b), optimum=V.proportion(opt),
            difference=V.paired_difference(opt, b, True))
        line = headline(summary)
        assert text in line, line
        assert line.startswith(f"P(tip_error_mm <= 1 mm): baseline {100 * b.mean():.1f} %")


@pytest.fixture(scope="module")
def inert_run(tmp_path_factory):
    """A study whose one design variable, the eye-tilt limit, never binds for this
    target: the optimum is the baseline, and the verification must say it does not beat
    it."""
    root = tmp_path_factory.mktemp("design")
    path = root / "inert.toml"
    path.write_text(INERT)
    assert main(["run", str(path), "--out", str(root / "out")]) == 0
    return root / "out", json.loads((root / "out" / "summary.json").read_text())


@pytest.mark.slow
def test_a_design_that_does_not_beat_the_baseline_is_reported_as_such(inert_run):
    out, summary = inert_run
    d = summary["design"]
    assert d["variables"]["planner.tilt_limit_deg"]["optimum"] == 10.0  # the baseline
    assert d["flags"]["tilt_limited"] == {"baseline": 0.0, "optimum": 0.0}
    assert d["difference"]["estimate"] == 0.0
    assert d["difference"]["verdict"] == "not significant"
    assert "does NOT beat the baseline significantly" in d["headline"]
    assert d["headline"] in (out / "index.md").read_text()


@pytest.mark.slow
def test_summary_design_block(inert_run):
    """The issue's block: the variables (start, optimum, bounds, units), the objective's
    path, baseline and optimum P with Wilson intervals that contain them."""
    out, summary = inert_run
    d = summary["design"]
    v = d["variables"]["planner.tilt_limit_deg"]
    assert (v["low"], v["high"], v["start"], v["unit"]) == (5.0, 30.0, 10.0, "deg")
    assert len(d["path"]) >= 2 and {"objective", "hard", "values", "temperature"} <= set(
        d["path"][0])
    for key in ("baseline", "optimum"):
        e = d[key]
        assert e["interval"] == "Wilson" and e["samples"] == 2048
        assert e["ci_low"] < e["value"] < e["ci_high"]
        low, high = _wilson_textbook(round(e["value"] * 2048), 2048)
        assert (e["ci_low"], e["ci_high"]) == (pytest.approx(low), pytest.approx(high))
    for name in ("design_objective", "design_variables", "design_map"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 1000


@pytest.mark.slow
def test_shipped_study_states_whether_its_improvement_is_significant(tmp_path):
    """The shipped study (about a minute): the headline's verdict is the one its own
    paired interval and sign test give, and the bias is within its bound."""
    assert main(["run", "studies/design_trocar_ring.toml", "--out", str(tmp_path / "o")]) == 0
    d = json.loads((tmp_path / "o" / "summary.json").read_text())["design"]
    dif = d["difference"]
    significant = dif["ci_low"] > 0 and dif["sign_test_p"] < 0.05
    assert dif["improves"] == significant
    assert ("significantly better" in d["headline"]) == significant
    assert d["bias"]["within_bound"] and abs(d["bias"]["measured"]) <= d["bias"]["bound"]


# --- the other measures, and the flags' margins -----------------------------------------------

OTHER_MEASURES = {
    "quantile": 'measure = "quantile"\noutputs = ["tip_error_mm"]\nlevel = 0.9\n',
    "mean_sd": 'measure = "mean_sd"\noutputs = ["theta2_error_deg"]\nk = 2.0\n',
}


@pytest.mark.slow
@pytest.mark.parametrize("measure", sorted(OTHER_MEASURES))
def test_gradient_of_the_other_measures_matches_finite_differences(measure):
    """A smoothed quantile (implicit function theorem) and mean + k SD (delta method):
    autodiff against central differences of the same objective on the same draws, and
    the samples' shares (influence_gradients) average to the gradient."""
    from errorlab.propagate.optimise import influence_gradients

    text = SMALL.split("[design.objective]")[0] + "[design.objective]\n" + \
        OTHER_MEASURES[measure]
    if measure == "mean_sd":  # nothing to smooth: the kind refuses temperatures
        text = text.replace("temperatures = [0.2, 0.05]\n", "")
    study = parse_study(tomllib.loads(text), "m.toml")
    problem = design_problem(study, int(study.scenario.layout.side),
                             common.problem_of(study).draws)
    x = problem.stage_draws(0).x
    t, scale = (0.05, 1.0) if measure == "quantile" else (0.0, 1.0)
    u0 = np.asarray(problem.start, dtype=float)
    jac, aux = problem.gradient(jnp.asarray(u0), x, t, scale)
    h = 1e-5
    for j in range(len(u0)):
        up, down = u0.copy(), u0.copy()
        up[j] += h
        down[j] -= h
        fd = -(float(problem.gradient(jnp.asarray(up), x, t, scale)[1]["objective"])
               - float(problem.gradient(jnp.asarray(down), x, t, scale)[1]["objective"])) / (
            2 * h)
        assert float(jac["score"][j]) == pytest.approx(fd, rel=1e-4, abs=1e-9)
    shares, _ = influence_gradients(problem.objective, {k: np.asarray(v) for k, v in
                                                        jac.items()},
                                    {k: np.asarray(v) for k, v in aux.items()})
    assert np.allclose(shares.mean(axis=0), jac["score"], rtol=1e-6, atol=1e-12)
    assert np.max(np.abs(np.asarray(jac["score"]))) > 1e-6


@pytest.mark.slow
def test_a_flag_is_raised_exactly_when_one_of_its_margins_is_negative():
    """The margins that smooth the constrained flags, against the model's own flags, on
    perturbations large enough to raise them."""
    from errorlab.model.scene import PERTURBATION_FIELDS, perturbation_from_vector
    from errorlab.model.workflow import make_scenario, simulate
    from errorlab.outputs import FLAG_NAMES
    from errorlab.propagate.margins import MARGIN_COUNT, MARGIN_FLAGS, flag_margins
    from errorlab.propagate.problem import trial_arrays
    from errorlab.sources import REGISTRY

    scenario = make_scenario([[150, 90], [140, 270], [175, 0]], [180.0, 0.0])
    nominal = simulate(scenario).plan.trocar_index
    names = list(PERTURBATION_FIELDS)

    def sd(name):  # three times each source's default SD (a source not named stays 0)
        spec = REGISTRY[name].default if name in REGISTRY else None
        return 3.0 * spec.sd if spec is not None and spec.kind == "normal" else 0.0

    scales = np.array([sd(n) for n in names])

    def one(v):
        p = perturbation_from_vector(v)
        trial = simulate(scenario, p)
        return trial_arrays(trial, nominal)[1], flag_margins(scenario, p, trial, MARGIN_FLAGS)

    v = np.random.default_rng(7).standard_normal((400, len(names))) * scales
    flags, margins = jax.jit(jax.vmap(one))(jnp.asarray(v))
    flags, margins = np.asarray(flags), np.asarray(margins)
    col = 0
    for flag in MARGIN_FLAGS:
        m = margins[..., col:col + MARGIN_COUNT[flag]]
        col += MARGIN_COUNT[flag]
        raised = flags[..., FLAG_NAMES.index(flag)].astype(bool)
        assert np.array_equal(raised, np.any(m < 0, axis=-1)), flag


@pytest.mark.slow
def test_both_sides_and_a_constraint_run_end_to_end(tmp_path):
    """The discrete variable (the side) and a constraint: each side is optimised, the one
    kept is the better on the discrete planner (constraints met first), and the verified
    constraint rate is reported with its Wilson interval."""
    text = SMALL.replace("samples = 256", "samples = 128").replace(
        "planner.theta_ini_deg = [15, 31]\n", "planner.theta_ini_deg = [15, 31]\nside = [3, 9]\n"
    ).replace("outside_working_angle = 0.0", "outside_working_angle = 0.5")
    path = tmp_path / "sides.toml"
    path.write_text(text)
    assert main(["run", str(path), "--out", str(tmp_path / "o")]) == 0
    d = json.loads((tmp_path / "o" / "summary.json").read_text())["design"]
    sides = {s["side"]: s for s in d["sides"]}
    assert set(sides) == {3, 9}
    others = [s for s in sides.values() if s["side"] != d["chosen_side"]]
    met = {s["side"]: s["hard_rates"][0] <= 0.5 for s in sides.values()}
    if met[d["chosen_side"]] == met[others[0]["side"]]:
        assert sides[d["chosen_side"]]["hard_objective"] >= others[0]["hard_objective"]
    else:
        assert met[d["chosen_side"]]
    c = d["constraints"]["outside_working_angle"]
    assert c["max_rate"] == 0.5 and c["meets"] == (c["optimum"]["value"] <= 0.5)
    assert c["optimum"]["ci_low"] <= c["optimum"]["value"] <= c["optimum"]["ci_high"]
