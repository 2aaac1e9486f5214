"""Monte Carlo, QMC and linear propagation: reproducibility, agreement where the
model is smooth and small-error, disagreement where it must differ."""

import jax.numpy as jnp
import numpy as np
import pytest

from errorlab.model.scene import PERTURBATION_FIELDS, perturbation_from_vector
from errorlab.model.workflow import make_scenario
from errorlab.outputs import OUTPUT_NAMES as OUTPUTS
from errorlab.propagate.linear import linearise, norm_moments
from errorlab.propagate.montecarlo import BLOCK, perturbation_samples, run_montecarlo
from errorlab.propagate.problem import Problem
from errorlab.sources import Correlation, Distribution, normal, uniform

TARGETS = [[170, 0], [170, 90], [170, 180], [170, 270]]
SMALL = {  # small errors: the linear model must hold
    "robot_alignment_z_deg": normal(0.1),
    "instrument_offset_x_mm": normal(0.02),
    "trocar_roll_deg": normal(0.1),
    "trocar_yaw_deg": normal(0.1),
    "eye_detection_x_deg": normal(0.05),
    "joint_offset_theta4_deg": uniform(-0.1, 0.1),
    "eye_radius_mm": normal(0.05),
}


@pytest.fixture(scope="module")
def problem():
    return Problem(make_scenario(TARGETS, [180, 0]), SMALL)


@pytest.fixture(scope="module")
def mc(problem):
    return run_montecarlo(problem, 8 * BLOCK, seed=11, chunk_size=4 * BLOCK,
                          thresholds={"tip_error_mm": [0.05, 0.1]})


def test_same_seed_same_numbers_whatever_the_chunk_size(problem, mc):
    # 8 chunks of one block against mc's 2 of four (a block's chunk: the programs of the
    # device-reduction test below, not another model program; partial last chunks are
    # checked there and in the convergence test)
    other = run_montecarlo(problem, 8 * BLOCK, seed=11, chunk_size=BLOCK,
                           thresholds={"tip_error_mm": [0.05, 0.1]})
    np.testing.assert_allclose(other.pooled["mean"], mc.pooled["mean"], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(other.pooled["sd"], mc.pooled["sd"], rtol=1e-12)
    np.testing.assert_array_equal(other.per_target["quantiles"], mc.per_target["quantiles"])
    np.testing.assert_array_equal(other.pooled["p_within"], mc.pooled["p_within"])
    # the samples themselves are identical, not just their statistics
    a = perturbation_samples(problem, 3000, 11)
    b = np.concatenate([perturbation_samples(problem, 1000, 11, start=s)
                        for s in (0, 1000, 2000)])
    np.testing.assert_array_equal(a, b)


def test_adding_a_source_does_not_shift_the_others(problem):
    more = Problem(problem.scenario, {**SMALL, "kappa_deg": normal(1.0)})
    a = perturbation_samples(problem, 2000, 5)
    b = perturbation_samples(more, 2000, 5)
    keep = [PERTURBATION_FIELDS.index(n) for n in SMALL]
    np.testing.assert_array_equal(a[:, keep], b[:, keep])


def test_marginals_and_correlation_of_the_draws():
    dists = {"eye_detection_x_deg": normal(2.0, mean=0.5),
             "eye_detection_y_deg": uniform(-1.0, 3.0),
             "trocar_roll_deg": Distribution("truncnormal", mean=0.0, sd=2.0, low=-1.0,
                                             high=3.0)}
    corr = Correlation(("eye_detection_x_deg", "eye_detection_y_deg"),
                       np.array([[1.0, 0.6], [0.6, 1.0]]))
    p = Problem(make_scenario(TARGETS, [180, 0]), dists, corr)
    x = perturbation_samples(p, 200_000, 3)
    n = len(x)
    ex, ey, tr = (x[:, PERTURBATION_FIELDS.index(k)] for k in dists)
    # bounds: 5 standard errors of each estimate
    assert abs(ex.mean() - 0.5) < 5 * 2.0 / np.sqrt(n)
    assert abs(ex.std() - 2.0) < 5 * 2.0 / np.sqrt(2 * n)
    assert ey.min() >= -1.0 and ey.max() <= 3.0
    assert abs(ey.mean() - 1.0) < 5 * (4 / np.sqrt(12)) / np.sqrt(n)
    assert tr.min() >= -1.0 and tr.max() <= 3.0
    from scipy.stats import truncnorm
    assert abs(tr.mean() - truncnorm.mean(-0.5, 1.5, scale=2.0)) < 5 * tr.std() / np.sqrt(n)
    # Gaussian copula: the normal scores carry the requested correlation
    from scipy.stats import norm
    zx, zy = (ex - 0.5) / 2.0, norm.ppf((ey + 1.0) / 4.0)
    assert abs(np.corrcoef(zx, zy)[0, 1] - 0.6) < 5 * (1 - 0.36) / np.sqrt(n)
    assert abs(np.corrcoef(zx, (tr - tr.mean()))[0, 1]) < 0.02


def test_zero_error_in_gives_zero_error_out():
    p = Problem(make_scenario(TARGETS, [180, 0]), {"eye_detection_x_deg": normal(0.0),
                                                   "trocar_roll_deg": normal(1e-30)})
    # in chunks of mc's shape: its model program, not one of the default chunk's
    r = run_montecarlo(p, 2 * BLOCK, seed=0, chunk_size=4 * BLOCK)
    assert np.max(np.abs(r.pooled["mean"])) < 1e-9
    assert np.max(r.pooled["max"]) < 1e-9


def test_monte_carlo_agrees_with_the_linear_model_for_small_errors(problem, mc):
    lin = linearise(problem)
    n = mc.n_samples
    for k, name in enumerate(OUTPUTS):
        sd_mc = mc.per_target["sd"][:, k]
        sd_lin = lin.sd[:, k]
        # SD of a sample SD is about sd / sqrt(2 n); allow 5 of those plus 2 % for
        # the residual nonlinearity at these error sizes.
        tol = 5 * sd_lin / np.sqrt(2 * n) + 0.02 * sd_lin + 1e-12
        assert np.all(np.abs(sd_mc - sd_lin) <= tol), (name, sd_mc, sd_lin)
        mean_tol = 5 * sd_lin / np.sqrt(n) + 1e-12
        assert np.all(np.abs(mc.per_target["mean"][:, k] - lin.first_order_mean[:, k])
                      <= mean_tol + 0.02 * sd_lin), name


def test_linear_jacobian_matches_finite_differences(problem):
    lin = linearise(problem)
    x0 = problem.nominal_vector()
    i = PERTURBATION_FIELDS.index("trocar_yaw_deg")
    h = 1e-4  # deg: truncation ~h^2 * f''' ~ 1e-8, rounding ~1e-16 / h ~ 1e-12
    xp, xm = x0.copy(), x0.copy()
    xp[i] += h
    xm[i] -= h
    # in the padded chunks of the Monte Carlo runs of this problem: their model program
    ev = problem.evaluate_rows(np.stack([xp, xm]), BLOCK)
    fd = (ev.outputs[0] - ev.outputs[1]) / (2 * h)
    signed = [OUTPUTS.index(o) for o in ("theta2_error_deg", "theta4_error_deg",
                                         "depth_error_mm")]
    np.testing.assert_allclose(lin.jacobian[:, signed, i], fd[:, signed], atol=1e-7)


def test_own_target_outputs_are_the_whole_model_s_at_each_row_s_target(problem):
    """A simulated experiment's evaluation (``evaluate_own_targets``) keeps row i's outputs
    at its target alone: the same numbers as the whole model's, over rows that span two
    chunks and targets in no order."""
    x = perturbation_samples(problem, 2500, 7)
    targets = np.random.default_rng(3).integers(0, len(TARGETS), size=len(x))
    got = problem.evaluate_own_targets(x, targets, BLOCK)  # the Monte Carlo's program
    whole = problem.evaluate_rows(x, BLOCK).outputs
    assert got.shape == (len(x), len(OUTPUTS))
    np.testing.assert_array_equal(got, whole[np.arange(len(x)), targets])
    with pytest.raises(ValueError, match="one target index per row"):
        problem.evaluate_own_targets(x, targets[:-1], BLOCK)


def test_norm_moments_match_sampling():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(3, 3))
    cov = a @ a.T * 0.1
    for d0 in (np.zeros(3), np.array([0.5, -0.2, 0.1])):
        m, s = norm_moments(d0, cov)
        z = rng.multivariate_normal(d0, cov, size=400_000)
        r = np.linalg.norm(z, axis=1)
        assert abs(m - r.mean()) < 5 * r.std() / np.sqrt(len(r))
        assert abs(s - r.std()) < 5 * r.std() / np.sqrt(2 * len(r)) + 1e-3


def test_where_the_linear_model_must_fail_trocar_switch():
    # Put the target centre where the planner is indifferent between two trocars (found
    # on a fine grid along the 12 o'clock meridian): a small trocar detection error
    # flips the choice, a jump that the Jacobian (derivative 0) cannot see.
    import dataclasses

    import jax

    from errorlab.model.workflow import planned as plan_of  # the planner's half alone

    base = make_scenario([[160, 0]], [160, 0])
    index = jax.jit(jax.vmap(lambda t: plan_of(
        dataclasses.replace(base, targets_deg=t[None], centre_deg=t)).trocar_index))
    th = np.linspace(155.0, 158.0, 301)  # the switch is near 156.3 deg (found once)
    idx = np.asarray(index(jnp.stack([th, np.zeros_like(th)], -1)))
    k = int(np.nonzero(np.diff(idx))[0][0])
    switch = 0.5 * (th[k] + th[k + 1])
    sc = make_scenario([[switch, 0.0]], [switch, 0.0])
    p = Problem(sc, {"trocar_detection_ring_mm": normal(0.3)})
    x = perturbation_samples(p, 4 * BLOCK, seed=2)
    col = PERTURBATION_FIELDS.index("trocar_detection_ring_mm")

    def planned(v):
        plan = plan_of(sc, perturbation_from_vector(v))
        return plan.theta2_deg[0], plan.trocar_index

    theta2, chosen = (np.asarray(a) for a in jax.jit(jax.vmap(planned))(jnp.asarray(x)))
    # compiled: op by op, the gradient compiles each of its thousands of operations
    slope = float(jax.jit(jax.grad(lambda v: planned(v)[0]))(jnp.zeros(21))[col])
    share = np.mean(chosen == chosen.max())
    assert 0.2 < share < 0.8, share  # the trocar switched in a good share of samples
    # The planned theta2 jumps by the angle between two trocars (about 7 deg) at the
    # switch: its Monte Carlo SD is several times the linear |d theta2 / d x| sigma.
    assert np.std(theta2) > 3 * abs(slope) * 0.3, (np.std(theta2), slope)
    # (The joint error, planned minus truly required with the same trocar, is
    # continuous across the switch: errorlab reports trocar_switched as a flag.)


def test_where_the_linear_model_must_fail_large_errors():
    p = Problem(make_scenario(TARGETS, [180, 0]), {"eye_tilt_x_deg": normal(8.0)})
    r = run_montecarlo(p, 4 * BLOCK, seed=3, chunk_size=4 * BLOCK)  # mc's model program
    lin = linearise(p)
    k = OUTPUTS.index("theta4_error_deg")
    # the tilt reaches the eye through the planner's limit and the curvature of the
    # trigonometry: at 8 deg SD the linear SD misses the Monte Carlo SD by > 5 %
    assert abs(r.pooled["sd"][k] - np.sqrt(np.mean(lin.sd[:, k] ** 2))) > 0.05 * r.pooled["sd"][k]


def test_quasi_monte_carlo_converges_faster(problem):
    ref = run_montecarlo(problem, 1 << 15, seed=99, sampler="sobol",
                         chunk_size=1 << 12).pooled["mean"]
    k = OUTPUTS.index("tip_error_mm")
    err = {}
    for sampler in ("random", "sobol"):
        e = [run_montecarlo(problem, 1024, seed=s, sampler=sampler,
                            chunk_size=1 << 12).pooled["mean"][k] - ref[k] for s in range(6)]
        err[sampler] = np.sqrt(np.mean(np.square(e)))
    assert err["sobol"] < err["random"] / 2, err


def test_keep_samples_table(problem):
    r = run_montecarlo(problem, 1500, seed=1, chunk_size=BLOCK, keep_samples=True)
    df = r.samples
    assert len(df) == 1500 * len(TARGETS)
    assert set(SMALL) <= set(df.columns) and "tip_error_mm" in df.columns
    np.testing.assert_allclose(df["tip_error_mm"].mean(),
                               r.pooled["mean"][OUTPUTS.index("tip_error_mm")], rtol=1e-10)


def test_device_reduction_equals_host_statistics_of_the_samples(problem):
    """The chunks are reduced on the device (propagate.reduce); the same statistics
    from the kept samples with the host accumulators (stats.update) must agree: counts,
    histograms and threshold counts exactly, moments to rounding. 2500 samples in
    chunks of 1024 leave a partial last chunk (and, with two devices, a device whose
    rows are all padding)."""
    check_device_reduction(problem, 2500, BLOCK)


def check_device_reduction(problem, n, chunk):
    """run_montecarlo's statistics against stats.update of its kept samples."""
    from errorlab.propagate import stats

    thr = {"tip_error_mm": [0.05, 0.1]}
    r = run_montecarlo(problem, n, seed=4, chunk_size=chunk, keep_samples=True,
                       thresholds=thr)
    df = r.samples.sort_values(["sample", "target"])
    n_t = int(problem.scenario.targets_deg.shape[0])
    outs = df[list(OUTPUTS)].to_numpy().reshape(n, n_t, len(OUTPUTS))
    t = np.full((len(OUTPUTS), 2), np.inf)
    t[OUTPUTS.index("tip_error_mm")] = thr["tip_error_mm"]
    pilot = outs[:BLOCK]
    acc = stats.update(stats.init(outs.shape[1:], stats.edges_from_pilot(pilot),
                                  np.broadcast_to(t, outs.shape[1:] + (2,))), outs)
    flat = outs.reshape(-1, len(OUTPUTS))
    pooled = stats.update(stats.init(flat.shape[1:],
                                     stats.edges_from_pilot(pilot.reshape(-1, len(OUTPUTS))), t),
                          flat)
    np.testing.assert_array_equal(r.pooled_counts, pooled.hist)
    for got, want in ((r.per_target, stats.finalize(acc)), (r.pooled, stats.finalize(pooled))):
        np.testing.assert_array_equal(got["quantiles"], want["quantiles"])
        np.testing.assert_array_equal(got["p_within"], want["p_within"])
        np.testing.assert_allclose(got["mean"], want["mean"], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(got["sd"], want["sd"], rtol=1e-10)
        np.testing.assert_array_equal(got["min"], want["min"])
        np.testing.assert_array_equal(got["max"], want["max"])


def test_non_finite_outputs_of_a_chunk_are_reported_with_their_count():
    from errorlab.propagate import stats
    from errorlab.propagate.reduce import ChunkReducer

    outs = np.random.default_rng(0).normal(size=(64, 2, 3))
    edges = stats.edges_from_pilot(outs, n_bins=16)
    pooled = stats.edges_from_pilot(outs.reshape(-1, 3), n_bins=16)
    reducer = ChunkReducer(stats.init((2, 3), edges), stats.init((3,), pooled))
    flags = np.zeros((64, 2, 1), dtype=bool)
    clean = reducer.reduce(jnp.asarray(outs), jnp.asarray(flags), 64)
    reducer.absorb(clean, 64, 0, outs)
    outs[5, 1, 2] = np.nan
    outs[9, 0, 0] = np.inf
    bad = reducer.reduce(jnp.asarray(outs), jnp.asarray(flags), 64)
    with pytest.raises(FloatingPointError, match="2 non-finite outputs in samples 64...127"):
        reducer.absorb(bad, 64, 64, outs)
    # rows past ``take`` are padding: a NaN there is not an output
    outs[5, 1, 2] = outs[9, 0, 0] = 0.0
    outs[60] = np.nan
    reducer.absorb(reducer.reduce(jnp.asarray(outs), jnp.asarray(flags), 50), 50, 64, outs)
    assert int(reducer.per_target.count) == 114


def test_the_linearisation_s_one_point_program_agrees_with_the_vectorised_model(problem):
    """The Jacobian's program uses XLA's own trigonometry (``fastmath.native``), the
    Monte Carlo model the polynomials: the value at the linearisation point and the
    Jacobian agree to rounding (forward-mode through the polynomials for the latter)."""
    import jax

    from errorlab.propagate.problem import evaluate_scenario

    lin = linearise(problem)
    x0 = jnp.asarray(problem.nominal_vector())
    ev = problem.evaluate_rows(np.asarray(x0)[None], BLOCK)  # the Monte Carlo's program
    np.testing.assert_allclose(lin.mean, ev.outputs[0], rtol=0, atol=1e-12)
    jac = jax.jit(jax.jacfwd(lambda v: evaluate_scenario(
        problem.scenario, problem.nominal_trocar, v[None]).outputs[0]))(x0)
    signed = [OUTPUTS.index(o) for o in ("theta2_error_deg", "theta4_error_deg",
                                         "depth_error_mm")]  # norms: from their vectors
    np.testing.assert_allclose(lin.jacobian[:, signed], np.asarray(jac)[:, signed],
                               rtol=1e-10, atol=1e-12)
    assert np.abs(lin.jacobian[:, signed]).max() > 0.1


@pytest.mark.parametrize("sampler", ["random", "sobol", "lhs"])
def test_the_convergence_runs_use_the_run_s_programs_and_equal_separate_runs(problem,
                                                                            sampler,
                                                                            compiled_programs):
    """The convergence study's runs of every N, taken from prefixes (random, Sobol') or
    packed designs (lhs) in the study's chunks, compile nothing and equal separate runs
    of N samples to rounding."""
    from errorlab.analyses.montecarlo import CONVERGENCE_SAMPLES, _run_means

    chunk = BLOCK  # the runs of 2048 and 4096 samples span chunks; 256 and 512 do not
    run_montecarlo(problem, chunk, seed=3, sampler=sampler, chunk_size=chunk)
    with compiled_programs() as compiled:
        means = _run_means(problem, sampler, 3, chunk)
    assert not compiled
    for n in CONVERGENCE_SAMPLES:
        want = run_montecarlo(problem, n, seed=3, sampler=sampler,
                              chunk_size=chunk).pooled["mean"]
        np.testing.assert_allclose(means[n], want, rtol=1e-12, atol=1e-15)


def test_draws_in_a_shared_layout_equal_each_problems_own_bit_for_bit():
    """A variant's draws through the layout of every part of its study (its parameters
    as arrays, the sources random only elsewhere replaced by their fixed values) equal
    ``Draws.from_normal`` of its own distributions compiled with them as constants, bit
    for bit, for every kind of marginal; and the parts then share one compiled draws
    program (the layout is the program's only static argument)."""
    import dataclasses

    import jax

    from errorlab.propagate.montecarlo import draw_blocks, normal_draws
    from errorlab.propagate.problem import shared_draw_columns

    scenario = make_scenario(TARGETS, [180, 0])
    parts = [dict(SMALL),
             {**SMALL, "eye_tilt_x_deg": uniform(-0.1, 0.1),
              "target_theta_deg": Distribution("normal", mean=1.65, sd=0.5),
              "eye_radius_mm": Distribution("fixed", value=0.3)},
             {**SMALL, "kappa_deg": Distribution("truncnormal", mean=0.5, sd=1.0, low=-1.0,
                                                    high=2.5),
              "trocar_roll_deg": normal(0.0), "robot_alignment_z_deg": normal(2.4)}]
    columns = shared_draw_columns(parts)
    assert [n for n, _, _ in columns] == [n for n in PERTURBATION_FIELDS
                                       if any(p.get(n) is not None and p[n].random
                                              for p in parts)]
    ids = jnp.arange(3, 6)
    layouts = set()
    for dists in parts:
        shared = Problem(scenario, dists, draw_columns=columns).draws
        own = dataclasses.replace(shared, columns=None)
        const = jax.jit(lambda b, s, d=own: d.from_normal(normal_draws(d.names, s, b)))
        want = np.asarray(const(ids, 7))
        got = np.asarray(draw_blocks(shared, ids, 7))
        assert got.tobytes() == want.tobytes()
        assert np.asarray(draw_blocks(own, ids, 7)).tobytes() == want.tobytes()
        layouts.add(shared.layout)
    assert len(layouts) == 1
    # no shared layout where the sources are correlated or a source has two kinds
    assert shared_draw_columns(parts, Correlation(("trocar_roll_deg", "trocar_yaw_deg"),
                                                  np.array([[1, 0.5], [0.5, 1]]))) is None
    assert shared_draw_columns([SMALL, {**SMALL, "eye_radius_mm": uniform(-1, 1)}]) is None
    with pytest.raises(ValueError, match="draw_columns"):
        Problem(scenario, parts[2], draw_columns=shared_draw_columns(parts[:2]))
