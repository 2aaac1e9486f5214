"""Sweeps, tolerance allocation, Sobol' studies and the bench, each on a case whose
answer is known by hand (fundus maps: tests/test_map_page.py)."""

import math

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
    v = {f.finding: f.agrees for f in seed_findings(pd.DataFrame(base))}
    assert v == {"1": True, "2": True, "4a": True, "4b": True, "5": True}
    flipped = (rows("robot_alignment_z_deg", 0.4, 0.3) + base[3:])
    v = {f.finding: f.agrees for f in seed_findings(pd.DataFrame(flipped))}
    assert v["1"] is False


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
        from errorlab.devices import configure_host_devices
        configure_host_devices(2)
        import jax
        jax.config.update("jax_enable_x64", True)
        assert len(jax.devices()) == 2
        from errorlab.bench.throughput import run_bench
        r = run_bench(samples=65536, loop_samples=20, image=False)
        for k in ("samples_per_s", "montecarlo_samples_per_s", "draws_us_per_sample",
                  "model_us_per_sample",
                  "reference_loop_samples_per_s", "reference_vectorised_samples_per_s",
                  "peak_rss_mb", "rng_philox_ns_per_normal", "rng_threefry_ns_per_normal"):
            assert r[k] > 0, k
        sys.path.insert(0, sys.argv[1])
        import test_propagation as tp
        from errorlab.bench.throughput import bench_problem
        # The bench's problem and chunk (compiled already): 20000 samples leave a
        # partial second chunk whose rows on the second device are all padding.
        tp.check_device_reduction(bench_problem(), 20000, 16384)
        print("ok")
    """)
    done = subprocess.run([sys.executable, "-c", script, str(Path(__file__).parent)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-2000:]
