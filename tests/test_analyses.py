"""Sweeps, tolerance allocation, Sobol' studies and the bench, each on a case whose
answer is known by hand (fundus maps: tests/test_map_page.py)."""

import math
import os

import numpy as np
import pytest
from scipy.stats import norm

from errorlab.propagate.sweep import fit_lines, run_sweep
from errorlab.runner import compute
from errorlab.seed.findings import seed_findings, seed_scenario
from errorlab.study import parse_study

Z95 = norm.ppf(0.975)  # |N(0, s)| <= L with probability 0.95  <=>  s = L / 1.95996


def test_sweep_slopes_by_hand():
    sc = seed_scenario()
    table = run_sweep(sc, {"instrument_offset_x_mm": [-1.0, -0.5, 0.0, 0.5, 1.0],
                           "joint_offset_theta4_deg": [-2.0, 0.0, 2.0]})
    fits = fit_lines(table)
    f = fits[(fits.source == "instrument_offset_x_mm") & (fits.output == "theta2_error_deg")]
    # least-squares slope of arctan(x / 15 mm) over x = -1, -0.5, 0, 0.5, 1 (Eq. (error2))
    x = np.array([-1.0, -0.5, 0.0, 0.5, 1.0])
    y = np.degrees(np.arctan(x / 15.0))
    np.testing.assert_allclose(f.slope, np.sum(x * y) / np.sum(x * x), rtol=1e-9)
    g = fits[(fits.source == "joint_offset_theta4_deg") & (fits.output == "theta4_error_deg")]
    np.testing.assert_allclose(g.slope, 1.0, rtol=1e-12)  # a joint offset is its own error
    # the instrument offset along X does not move theta4 at all
    h = fits[(fits.source == "instrument_offset_x_mm") & (fits.output == "theta4_error_deg")]
    assert np.all(np.abs(h.slope) < 1e-12)


def test_seed_findings_are_computed_from_the_slopes():
    import pandas as pd

    def rows(src, s2, s4):
        return [{"source": src, "target": 0, "output": o, "slope": s, "intercept": 0.0,
                 "r2": 1.0, "max_deviation": 0.0}
                for o, s in (("theta2_error_deg", s2), ("theta4_error_deg", s4),
                             ("depth_error_mm", 0.0))]

    base = (rows("robot_alignment_z_deg", 0.4, 0.01) + rows("instrument_offset_x_mm", 3.8, 0)
            + rows("instrument_offset_y_mm", 0, 3.8) + rows("trocar_roll_deg", 0.0, 1.0)
            + rows("trocar_yaw_deg", 0.4, 0.04) + rows("eye_detection_x_deg", 0.0, 2.0)
            + rows("eye_detection_y_deg", 1.0, 0.0))
    v = {f.finding: f.verdict for f in seed_findings(pd.DataFrame(base))}
    assert v == {"1": "agrees", "2": "agrees", "4a": "agrees", "4b": "agrees", "5": "agrees"}
    flipped = (rows("robot_alignment_z_deg", 0.4, 0.3) + base[3:])
    v = {f.finding: f.verdict for f in seed_findings(pd.DataFrame(flipped))}
    assert v["1"] == "differs"
    # equal slopes are a tie, not a difference: theta2 and theta4 alike for the alignment,
    # and the eye pose exactly as large as the trocar roll (errorlab's default belief)
    tied = (rows("robot_alignment_z_deg", 0.4, 0.4) + base[3:15]
            + rows("eye_detection_x_deg", 0.0, 1.0) + rows("eye_detection_y_deg", 0.9, 0.0))
    v = {f.finding: f.verdict for f in seed_findings(pd.DataFrame(tied))}
    assert v["1"] == "tie" and v["5"] == "tie"
    smaller = base[:15] + rows("eye_detection_x_deg", 0.0, 0.5) + rows("eye_detection_y_deg",
                                                                         0.5, 0.0)
    assert {f.finding: f.verdict for f in seed_findings(pd.DataFrame(smaller))}["5"] == \
        "differs"


def test_option_alternatives_change_one_option_at_a_time():
    from errorlab.model.scene import BeliefModel
    from errorlab.seed.findings import option_alternatives

    alts = option_alternatives(BeliefModel())
    assert alts == [("trocar_position", "tracked"), ("placement_known", False),
                    ("rcm", "believed_trocar"), ("eye_reference", "limbus"),
                    ("trocar_angles", "placement")]
    # from a tracked trocar, 'placement unknown' is refused by the model: left out
    alts = option_alternatives(BeliefModel(trocar_position="tracked"))
    assert ("placement_known", False) not in alts and ("trocar_position", "eye_pose") in alts


TOL = {
    "study": {"kind": "tolerance"},
    "scenario": {"targets_deg": [[170, 90]], "centre_deg": [180, 0]},
    "sources": {"joint_offset_theta2_deg": {"sd": 1.0},
                "instrument_offset_x_mm": {"sd": 0.3}},
    "analysis": {"samples": 2048, "seed": 1, "compare_linear": True},
    "tolerance": {"output": "theta2_error_deg", "limit": 1.0, "probability": 0.95,
                  "verify_samples": 8192},
}


@pytest.fixture(scope="module")
def tolerance():
    return compute(parse_study(TOL)).summary["tolerance"]["specs"][0]


def test_tolerance_single_source_by_hand(tolerance):
    # theta2 error = joint offset exactly: the largest SD is 1 deg / 1.96
    s = tolerance["single_source"]["joint_offset_theta2_deg"]
    assert s["linear_sd"] == pytest.approx(1.0 / Z95, rel=0.02)  # surrogate sample noise
    assert s["mc_sd"] == pytest.approx(1.0 / Z95, rel=0.04)
    # instrument offset: theta2 error = arctan(x / 15) ~ 3.8197 deg/mm * x
    t = tolerance["single_source"]["instrument_offset_x_mm"]
    assert t["linear_sd"] == pytest.approx(1.0 / Z95 / np.degrees(1 / 15), rel=0.02)


def test_tolerance_equal_allocation_by_hand(tolerance):
    # equal contributions of two sources to a normal theta2 error of SD 1/1.96:
    # each contributes (1/1.96)/sqrt(2)
    a = tolerance["allocation"]
    share = 1.0 / Z95 / math.sqrt(2)
    assert a["joint_offset_theta2_deg"]["linear_sd"] == pytest.approx(share, rel=0.03)
    assert a["instrument_offset_x_mm"]["linear_sd"] == pytest.approx(
        share / np.degrees(1 / 15), rel=0.03)
    v = tolerance["verification"]
    assert v["meets"] and v["ci_low"] > 0.94
    # current SDs (1 deg, 0.3 mm) are too loose: both must improve
    assert a["joint_offset_theta2_deg"]["factor"] > 1 and not a["joint_offset_theta2_deg"]["meets"]


# The map kind on a small grid: tests/test_map_page.py.


def test_sobol_study_runs_and_ranks():
    st = parse_study({
        "study": {"kind": "sobol"},
        "scenario": {"targets_deg": [[170, 90]], "centre_deg": [180, 0]},
        "sources": {"joint_offset_theta2_deg": {"sd": 1.0},
                    "joint_offset_theta4_deg": {"sd": 0.1}},
        "analysis": {"samples": 1024, "seed": 0, "bootstrap": 50},
    })
    idx = compute(st).summary["sobol"]["indices"]["theta2_error_deg"]
    # theta2 error is the theta2 offset alone: S = ST = 1 for it, 0 for the other
    assert idx["joint_offset_theta2_deg"]["first"] == pytest.approx(1.0, abs=0.02)
    assert idx["joint_offset_theta4_deg"]["total"] == pytest.approx(0.0, abs=0.02)


@pytest.mark.slow  # a fresh process compiling for two devices
def test_two_host_devices_bench_and_sharded_reduction():
    """As the command line runs: one XLA host device per core (here two, in a fresh
    process). The bench's keys are there, and the Monte Carlo chunk reduction, which
    then runs per device (propagate.reduce), equals the host statistics of the samples
    (all 21 sources active, uniform marginals included)."""
    import subprocess
    import sys
    import textwrap
    from pathlib import Path

    script = textwrap.dedent("""
        import sys
        from errorlab.devices import configure_xla
        configure_xla(2)
        import jax
        import errorlab
        from errorlab.cache import enable_compilation_cache
        errorlab.enable_x64()
        enable_compilation_cache()  # the test run's cache (ERRORLAB_CACHE_DIR, conftest)
        assert len(jax.devices()) == 2
        from errorlab import traced
        from errorlab.bench.throughput import run_bench
        from errorlab.propagate import montecarlo
        # the timed run_montecarlo call (the second) makes no program: its chunk and
        # thresholds are those of the call before it
        made, calls = [], []
        for name in ("_load_or_export", "_load_executable", "_compile"):
            def counted(*a, _f=getattr(traced, name), _n=name, **k):
                if len(calls) == 2:
                    made.append(_n)
                return _f(*a, **k)
            setattr(traced, name, counted)
        run_mc = montecarlo.run_montecarlo
        def run_counted(*a, **k):
            calls.append(1)
            return run_mc(*a, **k)
        montecarlo.run_montecarlo = run_counted
        r = run_bench(samples=65536, loop_samples=20, chunk=20000, image=False, study=False)
        montecarlo.run_montecarlo = run_mc
        assert len(calls) == 2 and made == [], (calls, made)
        # 20000 rows: 20 blocks, rounded up to whole blocks on each of the two devices
        assert r["chunk_rows"] == 20480 and r["samples"] == 3 * 20480, r
        assert r["backend"] == "cpu" and r["devices"] == 2
        for k in ("samples_per_s", "montecarlo_samples_per_s", "draws_us_per_sample",
                  "model_us_per_sample",
                  "reference_loop_samples_per_s", "reference_vectorised_samples_per_s",
                  "peak_rss_mb", "rng_philox_ns_per_normal", "rng_threefry_ns_per_normal"):
            assert r[k] > 0, k
        sys.path.insert(0, sys.argv[1])
        import test_propagation as tp
        from errorlab.bench.throughput import bench_problem
        # The bench's problem and its default chunk: 20000 samples leave a partial
        # second chunk whose rows on the second device are all padding.
        tp.check_device_reduction(bench_problem(), 20000, 16384)
        print("ok")
    """)
    done = subprocess.run([sys.executable, "-c", script, str(Path(__file__).parent)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]


# theta2 error = joint offset theta2 + arctan(instrument offset x / 15 mm): two normal
# terms, 1 deg and 0.3 mm x 3.8197 deg/mm = 1.146 deg, so every answer is a normal CDF.
BEND = np.degrees(1 / 15)  # deg per mm (Eq. (error2), small angles)
HELD = {
    **TOL,
    "sources": {"joint_offset_theta2_deg": {"sd": 1.0, "floor": 0.45},
                "instrument_offset_x_mm": {"sd": 0.3}},
    "tolerance": {"output": "theta2_error_deg", "specs": [[1.0, 0.95], [3.0, 0.95]],
                  "verify_samples": 8192,
                  "conditional": ["joint_offset_theta2_deg", "instrument_offset_x_mm"],
                  "combined": [{"outputs": ["theta2_error_deg", "tip_gap_mm"],
                                "limits": [1.0, 100.0]}]},
}


@pytest.fixture(scope="module")
def held():
    return compute(parse_study(HELD)).summary["tolerance"]


def test_the_search_runs_no_verification_twice(monkeypatch):
    """No run of the full model on the study's draws repeats the scales of another
    (each is hundreds of model evaluations): a conditional search that has just counted
    a run's passes takes the spec's verdict from those counts, and the searches of
    several specs, which run some scales again, take every spec's counts from the first
    run of them."""
    from errorlab.analyses import allocation as A

    runs = []
    outputs = A.Evaluator.outputs

    def recorded(self, scales, x0=None):
        own = x0 is None or x0 is self.x0
        runs.append((tuple(np.asarray(scales, dtype=float)), "own" if own else id(x0)))
        return outputs(self, scales, x0)

    monkeypatch.setattr(A.Evaluator, "outputs", recorded)
    compute(parse_study(HELD))
    own = [r for r in runs if r[1] == "own"]
    assert len(own) > 20 and len(runs) - len(own) >= 3  # the verifications on fresh draws
    assert len(set(runs)) == len(runs)


@pytest.mark.parametrize("cols", [[0, 3, 4, 9], list(range(12))])
def test_scaled_draws_are_the_formula_bit_for_bit(cols):
    """The search's scaled draws, x = centre + s (x0 - centre) on the sources' columns and
    x0 elsewhere, computed from deviations kept between calls (and without a copy when
    every column is a source), equal the formula on fresh arrays, for the study's own
    draws and for fresh ones, and leave both untouched."""
    from errorlab.analyses import allocation as A

    rng = np.random.default_rng(11)
    ev = object.__new__(A.Evaluator)
    ev.cols, ev.centre = np.array(cols), rng.normal(size=len(cols))
    ev.x0 = rng.normal(size=(257, 12))
    ev._dev, ev._all_columns = None, len(cols) == 12
    kept, fresh = ev.x0.copy(), rng.normal(size=(257, 12))
    for _ in range(3):
        scales = rng.uniform(0.0, 3.0, size=len(cols))
        scales[rng.integers(len(cols))] = 1.0
        for x0 in (ev.x0, fresh):
            want = np.array(x0)
            want[:, cols] = ev.centre + scales * (x0[:, cols] - ev.centre)
            got = ev._x(scales, x0)
            assert got.tobytes() == want.tobytes()
    assert ev.x0.tobytes() == kept.tobytes()


@pytest.mark.parametrize("outputs", [("tip_error_mm",), ("tip_error_mm", "tip_gap_mm"),
                                     ("theta2_error_deg", "depth_error_mm"),
                                     ("visible_centre_error_mm", "tip_error_mm")])
def test_one_source_linear_probability_counts_the_same_draws(outputs):
    """With one source spread, the linear model's P(spec) from the interval of its draw
    per target (sorted draws, bisection) equals the share of the surrogate draws whose
    outputs meet the spec, computed draw by draw, over random linear models: sources
    that barely act, act not at all on some targets, or decide every draw, and limits
    that no draw, some or all of them meet."""
    from types import SimpleNamespace

    from errorlab.analyses import allocation as A
    from errorlab.outputs import OUTPUT_NAMES

    rng = np.random.default_rng(5)
    t, f, k = 4, 6, len(OUTPUT_NAMES)
    ev = object.__new__(A.Evaluator)
    ev.g, ev._sorted = rng.standard_normal((3000, f)), {}
    checked = 0
    for trial in range(60):
        jac = rng.normal(size=(t, k, f)) * 10.0 ** rng.uniform(-3, 0, size=(1, 1, f))
        vjac = rng.normal(size=(2, t, 3, f)) * 10.0 ** rng.uniform(-3, 0, size=(1, 1, 1, f))
        jac[1, :, 2], vjac[:, 1, :, 2] = 0.0, 0.0  # source 2 does not act on target 1
        ev.lin = SimpleNamespace(jacobian=jac, mean=rng.normal(scale=0.3, size=(t, k)),
                                 vector_jacobian=vjac,
                                 vector_nominal=rng.normal(scale=0.3, size=(2, t, 3)))
        spec = A.Spec(outputs, tuple(rng.uniform(0.3, 2.0, size=len(outputs))), 0.9)
        src = trial % f
        sd = np.zeros(f)
        # the draw's effect on the outputs about their limits, 1/5 to 5 times
        effect = max(np.abs(jac[:, :, src]).max(), np.abs(vjac[:, :, :, src]).max())
        sd[src] = spec.limits[0] / effect * 10.0 ** rng.uniform(-0.7, 0.7)
        fast = ev._one_source_probability(spec, src, sd[src])
        slow = ev._surrogate_probability(spec, sd, np.array([src]))
        assert fast == slow, (trial, fast, slow)
        checked += 0.0 < slow < 1.0
    assert checked >= 20  # a third of the cases or more are decided by the limits, not trivially


def test_the_searchs_model_of_the_bounded_outputs_equals_the_whole_model(held):
    """The tolerance search runs a program of the outputs its specs bound alone
    (``Problem.evaluate_columns``: XLA leaves out the rest); on the study's rows they
    equal the whole model's, bit for bit (the held study's programs, compiled by its
    fixture)."""
    from errorlab.analyses import allocation as A
    from errorlab.analyses.common import problem_of
    from errorlab.propagate.montecarlo import perturbation_samples

    study = parse_study(HELD)
    columns = A.spec_columns(study.config.specs)
    assert len(columns) == 2
    problem = problem_of(study)
    x = perturbation_samples(problem, 8192, 4, chunk_size=8192)
    got = problem.evaluate_columns(x, 8192, columns)
    want = problem.evaluate_rows(x, 8192).outputs[..., list(columns)]
    assert got.shape == want.shape and got.tobytes() == np.ascontiguousarray(want).tobytes()


def test_conditional_tolerance_by_hand(held):
    tight, loose, combined = held["specs"]
    # |theta2| <= 1 at 95 % needs an SD of 1/1.96 = 0.51 deg; the other source alone
    # already gives more (1.146 deg, or 1 deg), so no SD of either one is enough
    by = {tuple(c["sources"]): c for c in tight["conditional"]}
    c = by[("joint_offset_theta2_deg",)]
    assert not c["feasible"] and [b["source"] for b in c["blocking"]] == [
        "instrument_offset_x_mm"]
    # ... and P at the floor (0.45 deg) is that of N(0, hypot(0.45, 1.146)) within 1 deg
    s = math.hypot(0.45, 0.3 * BEND)
    assert c["probability_at_floor"] == pytest.approx(2 * norm.cdf(1 / s) - 1, abs=0.012)
    assert "no SD of joint_offset_theta2_deg is enough" in c["answer"]
    c = by[("instrument_offset_x_mm",)]
    assert not c["feasible"]
    assert c["probability_at_floor"] == pytest.approx(2 * norm.cdf(1.0) - 1, abs=0.012)
    # |theta2| <= 3 at 95 %: an SD of 3/1.96 = 1.531 deg; with the offset held at 1.146
    # deg the joint may have sqrt(1.531^2 - 1.146^2) = 1.015 deg (the search keeps a
    # 2-SE margin, so a little less)
    c = {tuple(c["sources"]): c for c in loose["conditional"]}[("joint_offset_theta2_deg",)]
    hand = math.sqrt((3 / Z95) ** 2 - (0.3 * BEND) ** 2)
    assert c["feasible"] and c["allowed_sd"]["joint_offset_theta2_deg"] == pytest.approx(
        hand, rel=0.06)
    assert c["allowed_sd"]["joint_offset_theta2_deg"] < hand
    assert c["verification"]["probability"] >= 0.95 - 0.006


def test_allocation_respects_the_floor(held):
    a = held["specs"][0]["allocation"]
    # the equal share (0.51/sqrt(2) = 0.361 deg) is below the floor: the joint is held at
    # 0.45 deg and the offset gets the rest, sqrt(0.51^2 - 0.45^2) deg / 3.8197 deg/mm
    j = a["joint_offset_theta2_deg"]
    assert j["at_floor"] and j["mc_sd"] == pytest.approx(0.45)
    rest = math.sqrt((1 / Z95) ** 2 - 0.45**2) / BEND
    assert a["instrument_offset_x_mm"]["linear_sd"] == pytest.approx(rest, rel=0.05)
    assert not a["instrument_offset_x_mm"]["at_floor"]
    assert held["specs"][0]["verification"]["ci_high"] > 0.95


def test_combined_spec_and_curves(held):
    tight, _, combined = held["specs"]
    # the tip gap never exceeds 100 mm: the combined spec is the theta2 spec
    assert combined["outputs"] == ["theta2_error_deg", "tip_gap_mm"]
    assert combined["current"]["probability"] == pytest.approx(
        tight["current"]["probability"], abs=1e-12)
    curves = held["curves"]
    i = curves["scales"].index(1.0)
    for label in curves["probability"]:
        per = curves["probability"][label]
        # every curve passes through the current budget at 1 and rises as the SD falls
        assert len({round(p[i], 12) for p in per.values()}) == 1
        assert all(p[0] >= p[-1] for p in per.values())
    # at 0 x the joint's SD the theta2 error is the offset's alone: P(|N(0, 1.146)| <= 1)
    p0 = curves["probability"][tight["label"]]["joint_offset_theta2_deg"][0]
    assert p0 == pytest.approx(2 * norm.cdf(1 / (0.3 * BEND)) - 1, abs=0.012)


def test_load_result_conditional_table(held, tmp_path):
    """errorlab.load_result's conditional table: one row per source of each group, the
    blocking sources in the kind's order, no allowed SD where none suffices."""
    from errorlab.tables import Result

    r = Result(tmp_path, {"schema_version": 2, "files": [], "tolerance": held})
    df = r.conditional
    groups = [(s["label"], c) for s in held["specs"] for c in s["conditional"]]
    assert len(df) == sum(len(c["sources"]) for _, c in groups)
    tight = held["specs"][0]
    row = df[(df.spec == tight["label"]) & (df.group == "joint_offset_theta2_deg")].iloc[0]
    assert not row.feasible and np.isnan(row.allowed_sd)  # missing: none suffices
    assert row.blocking == "instrument_offset_x_mm"
    c = {tuple(c["sources"]): c for c in tight["conditional"]}[("joint_offset_theta2_deg",)]
    assert row.probability_at_floor == c["probability_at_floor"]
    assert "conditional" in list(r) and "outputs" not in list(r)  # no outputs block given


@pytest.mark.slow
def test_bench_times_a_study_cold_then_warm(tmp_path):
    """``study_times`` runs the command twice in fresh processes against a fresh cache:
    the first compiles (cold), the second loads what the first kept (warm, shorter)."""
    from errorlab.bench.throughput import study_times

    study = tmp_path / "small.toml"
    study.write_text('[study]\nname = "small"\nkind = "montecarlo"\n[scenario]\n'
                     'targets_deg = [[170, 0]]\ncentre_deg = [180, 0]\n'
                     '[scenario.belief]\ntrocar_position = "eye_pose"\n'
                     '[sources.joint_offset_theta2_deg]\nsd = 0.5\n'
                     '[analysis]\nsamples = 2048\n')
    r = study_times(study)
    assert r["study"] == "studies/small.toml"
    assert 0 < r["study_warm_s"] < r["study_cold_s"]
    # each run's own process (--timings), not this process's size at the runs' starts
    assert r["study_peak_rss_mb"] == max(r["study_cold_peak_rss_mb"],
                                         r["study_warm_peak_rss_mb"])
    assert 100 < r["study_warm_peak_rss_mb"] < 2000  # JAX alone is more than 100 MB
    # its figure worker (one on two cores; none on one): matplotlib, not JAX
    for run in ("cold", "warm"):
        worker = r[f"study_{run}_worker_peak_rss_mb"]
        assert (worker is None) == ((os.cpu_count() or 1) < 2)
        assert worker is None or 30 < worker < 1000


def test_sensitivity_table_keeps_effects_and_drops_rounding():
    """A row per (output, source, target) a source moves; an entry at rounding level
    relative to the output's largest (what XLA's trigonometry leaves where a source has
    no effect) is no row, and an output no source moves has none."""
    from errorlab.analyses.common import sensitivity_table
    from errorlab.model.scene import PERTURBATION_FIELDS
    from errorlab.outputs import OUTPUT_NAMES
    from errorlab.propagate.linear import LinearResult

    t, k, s = 2, len(OUTPUT_NAMES), len(PERTURBATION_FIELDS)
    jac = np.zeros((t, k, s))
    jac[0, 0, 3] = 0.5       # an effect
    jac[1, 0, 3] = 1e-9      # small, but 2e-9 of the largest: kept
    jac[0, 0, 5] = 1e-33     # rounding: dropped
    jac[1, 1, 7] = 1e-20     # output 1's only entry: its own scale, so kept
    contribution = np.abs(jac) * 0.1
    lin = LinearResult(tuple(PERTURBATION_FIELDS), np.zeros(s), np.zeros(s), np.zeros((t, k)),
                       jac, None, None, contribution, None, None, None, None)
    table = sensitivity_table(lin)
    rows = set(zip(table["output"], table["source"], table["target"], strict=True))
    o0, o1 = OUTPUT_NAMES[0], OUTPUT_NAMES[1]
    assert rows == {(o0, PERTURBATION_FIELDS[3], 0), (o0, PERTURBATION_FIELDS[3], 1),
                    (o1, PERTURBATION_FIELDS[7], 1)}


# slow: the five static beliefs it compares with are five model programs of their own
@pytest.mark.slow
def test_belief_options_share_one_program_and_give_each_belief_s_findings():
    """The sweep kind's other beliefs run as traced switches in one model program (the
    study's own belief keeps its static one); under each, the findings are those of the
    static belief's own program."""
    from errorlab.model.pytree import replace
    from errorlab.model.scene import BeliefModel, BeliefSwitches
    from errorlab.propagate.problem import evaluate_jit
    from errorlab.seed.findings import option_alternatives

    sweeps = {"robot_alignment_z_deg": [-2.0, 0.0, 2.0], "instrument_offset_x_mm": [-1.0, 1.0],
              "instrument_offset_y_mm": [-1.0, 1.0], "trocar_roll_deg": [-2.0, 2.0],
              "trocar_yaw_deg": [-2.0, 2.0], "eye_detection_x_deg": [-2.0, 2.0],
              "eye_detection_y_deg": [-2.0, 2.0]}
    study = parse_study({
        "study": {"name": "options", "kind": "sweep"},
        "scenario": {"targets_deg": [[170, 0], [170, 90], [170, 180], [170, 270]],
                     "centre_deg": [180, 0]},
        "findings": {"belief_options": True}, "sweep": sweeps})
    before = set(evaluate_jit.programs)
    by_option = compute(study).result.by_option
    made = set(evaluate_jit.programs) - before  # compiled, or loaded from the cache
    assert len(made) == 2, made  # the study's belief, and every other one
    alternatives = option_alternatives(study.scenario.belief)
    assert len(by_option) == 1 + len(alternatives) == 6
    for (option, value), got in zip(alternatives, by_option[1:], strict=True):
        belief = BeliefModel(**{**study.scenario.belief.__dict__, option: value})
        fits = fit_lines(run_sweep(replace(study.scenario, belief=belief), sweeps))
        assert (got.option, got.value) == (option, value)
        assert got.findings == seed_findings(fits, belief)
        shared = fit_lines(run_sweep(replace(study.scenario,
                                             belief=BeliefSwitches.of(belief)), sweeps))
        np.testing.assert_allclose(shared.slope, fits.slope, rtol=0, atol=1e-12)
