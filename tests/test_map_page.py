"""The map kind end to end on a small grid: the landing ellipses against their linear
prediction and the tip error, the smooth boundaries against the grid's flags, and the
interactive page map.html in headless Chromium (skipped, with the reason, where
Chromium, its driver or selenium is missing; .ci/run installs them)."""

import json
import os
import re
import shutil

import numpy as np
import pytest

from errorlab.runner import run_study
from errorlab.study import parse_study

STUDY = {
    "study": {"name": "map-test", "kind": "map"},
    "scenario": {"targets_deg": [[180, 0]]},
    "sources": {"joint_offset_theta2_deg": {"sd": 0.3}, "trocar_roll_deg": {"sd": 1.0},
                "eye_radius_mm": {"sd": 0.3}},
    "analysis": {"samples": 2048, "seed": 0},
    "map": {"theta_max_deg": 30, "theta_step_deg": 10, "phi_step_deg": 90,
            "threshold_mm": 0.5},
}


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    out = tmp_path_factory.mktemp("map") / "out"
    done = run_study(parse_study(STUDY), out)
    return out, done, json.loads((out / "summary.json").read_text())


def test_grid_flags_and_errors(ran):
    _, done, summary = ran
    df = done.tables["map"]
    assert len(df) == 1 + 3 * 4 == len(summary["map"]["points"])
    # at the pole the eye needs no tilt; 30 deg from the pole needs 15 deg > 10 deg limit
    assert not df.iloc[0].tilt_limited and df[df.theta_deg == 150].tilt_limited.all()
    assert np.all(df.tip_error_mean_mm > 0) and np.all((df.p_within >= 0) & (df.p_within <= 1))
    # with common random numbers a difference is known better than a point
    e = summary["map"]["monte_carlo_error"]
    assert e["tip_error_difference_se_mm"] < e["tip_error_sem_mm"]


def test_landing_ellipse_against_linear_and_tip_error(ran):
    _, done, _ = ran
    df = done.tables["map"]
    # small errors: Monte Carlo and linear ellipses agree to sampling error (SD of an SD
    # estimate from 2048 samples: 1.6 %) plus curvature
    for mc, lin in (("landing_sd_right_mm", "linear_sd_right_mm"),
                    ("landing_sd_up_mm", "linear_sd_up_mm")):
        np.testing.assert_allclose(df[mc], df[lin], rtol=0.08)
    # trocar roll dominates and moves the tip along one direction: anisotropic ellipses
    major = np.maximum(df.landing_sd_right_mm, df.landing_sd_up_mm)
    minor = np.minimum(df.landing_sd_right_mm, df.landing_sd_up_mm)
    assert np.all(major > 2 * minor)
    # E|d|^2 = E[right^2 + up^2] + E[normal^2]: the normal part is the sagitta, tiny
    mean_sq_tip = df.tip_error_mean_mm**2 + df.tip_error_sd_mm**2 * (2047 / 2048)
    mean_sq_landing = (df.landing_sd_right_mm**2 + df.landing_sd_up_mm**2) * (2047 / 2048) \
        + df.landing_mean_right_mm**2 + df.landing_mean_up_mm**2
    np.testing.assert_allclose(mean_sq_landing, mean_sq_tip, rtol=2e-3)


def test_boundaries_separate_the_grid_flags(ran):
    """The tilt-limit contour (from the fine grid's margins) passes between the grid
    points that are tilt-limited and those that are not: along each spoke, its radius
    lies between the last free and the first limited ring."""
    _, done, summary = ran
    df = done.tables["map"]
    lines = summary["map"]["boundaries"]["tilt_limit"]
    assert lines, "no tilt-limit boundary"
    pts = np.concatenate([np.asarray(line) for line in lines])
    for phi in (0.0, 90.0, 180.0, 270.0):
        spoke = df[np.isclose(df.phi_deg, phi) | (df.theta_deg == 180)].sort_values(
            "theta_deg", ascending=False)
        free = (180 - spoke[~spoke.tilt_limited].theta_deg).max()
        limited = (180 - spoke[spoke.tilt_limited].theta_deg).min()
        d = np.abs((pts[:, 1] - phi + 180) % 360 - 180)
        near = pts[d < 4.0]
        a = 180 - near[:, 0]
        # (the 20 deg ring needs a tilt of exactly the limit: the contour passes through it)
        assert len(near) and np.all((a > free) & (a <= limited + 0.05))


def test_map_page_is_self_contained(ran):
    out, _, summary = ran
    text = (out / "map.html").read_text()
    assert "map.html" in summary["files"] and "map.html" in summary["report"]["pages"]
    assert not re.search(r'(src|href)\s*=\s*"(https?:)?//', text) and "<link" not in text
    assert not re.search(r"<script[^>]*\ssrc=", text) and "fetch(" not in text
    assert 'href="map.html"' in (out / "index.html").read_text()


def _browser(tmp_path):
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("selenium is not installed (it is in the test extra: pip install -e "
                    "'.[test]')")
    binary = next((shutil.which(b) for b in ("chromium", "chromium-browser")
                   if shutil.which(b)), None)
    driver = shutil.which("chromedriver") or "/usr/bin/chromedriver"
    if binary is None or not os.path.exists(driver):
        pytest.skip("headless Chromium is absent (Debian: apt-get install chromium "
                    "chromium-driver; .ci/run installs them)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = binary
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu",
                "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--no-first-run", f"--user-data-dir={tmp_path / 'profile'}",
                "--window-size=1200,900"):
        opts.add_argument(arg)
    return webdriver.Chrome(service=Service(driver), options=opts)


def test_map_page_in_headless_chromium(ran, tmp_path):
    browser = _browser(tmp_path)  # skips, saying why, without selenium or Chromium
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    out, _, summary = ran
    points = summary["map"]["points"]
    try:
        browser.get((out / "map.html").resolve().as_uri())

        def shown(key):
            return browser.find_element(By.ID, f"v-{key}").text

        hover = 3
        ActionChains(browser).move_to_element(browser.find_element(By.ID, f"pt-{hover}")) \
            .perform()
        assert shown("index") == str(hover)
        # a tilt-limited point, 30 deg from the pole: click it and read the panel
        k = next(i for i, p in enumerate(points) if "tilt_limited" in p["flags"]
                 and p["theta_deg"] == 150)
        browser.find_element(By.ID, f"pt-{k}").click()
        p = points[k]
        assert shown("index") == str(k)
        for key in ("theta_deg", "phi_deg", "alpha_deg", "beta_deg", "theta_ini_deg",
                    "theta2_deg", "theta4_deg", "depth_mm", "tip_error_mean_mm",
                    "landing_sd_right_mm", "landing_sd_up_mm", "linear_sd_right_mm"):
            assert float(shown(key)) == pytest.approx(p[key], abs=6e-4), key
        assert shown("trocar_index").startswith(str(p["trocar_index"]))
        assert shown("flags") == ", ".join(p["flags"])
        assert float(shown("p_within")) == pytest.approx(100 * p["p_within"], abs=0.06)
        # the pinned point stays when the pointer moves on; the ellipses are drawn
        ActionChains(browser).move_to_element(browser.find_element(By.ID, "pt-0")).perform()
        assert shown("index") == str(k)
        assert len(browser.find_elements(By.CSS_SELECTOR, "#ellipses path")) == 4
    finally:
        browser.quit()


def test_landing_at_the_study_targets_matches_the_map(ran):
    """analysis.landing's two code paths against the map's: the Monte Carlo ellipse at the
    study's target (the pole) from the same draws, and the linear one from linearise's
    jacfwd projected on the tangent basis against the map's central differences."""
    from errorlab.analyses import common
    from errorlab.analyses.landingtargets import landing_at_targets
    from errorlab.propagate.linear import linearise

    _, done, _ = ran
    study = parse_study(STUDY)
    got = landing_at_targets(study, linearise(common.problem_of(study))).targets[0]
    pole = done.tables["map"].iloc[0]
    for field, col in (("sd_right_mm", "landing_sd_right_mm"), ("sd_up_mm", "landing_sd_up_mm"),
                       ("corr", "landing_corr")):
        assert getattr(got.monte_carlo, field) == pytest.approx(pole[col], rel=1e-9, abs=1e-12)
    for field, col in (("sd_right_mm", "linear_sd_right_mm"), ("sd_up_mm", "linear_sd_up_mm")):
        assert getattr(got.linear, field) == pytest.approx(pole[col], rel=1e-6)


def test_load_result_gives_the_tables(ran):
    import errorlab

    out, done, summary = ran
    r = errorlab.load_result(out)
    assert "map" in r and list(r.map.columns) == list(done.tables["map"].columns)
    np.testing.assert_allclose(r.map.tip_error_mean_mm, done.tables["map"].tip_error_mean_mm)
    with pytest.raises(KeyError, match="no such table"):
        r["sweep"]
    with pytest.raises(errorlab.InputError, match="not an errorlab result"):
        errorlab.load_result(out / "figures")


def test_map_programs_are_loaded_not_traced_again(ran, monkeypatch):
    """The map's two programs (the grid points' statistics and the boundaries' margins)
    are kept traced on disk (``errorlab.traced``): a process that has not traced them
    (here: fresh wrappers, whose in-memory programs are empty) loads them and traces
    nothing, and computes the run's numbers bit for bit. With a plain ``jax.jit`` nothing
    is kept and the fresh wrappers would trace."""
    import jax

    from errorlab import traced
    from errorlab.analyses import common
    from errorlab.analyses import map as map_kind

    _, done, summary = ran
    traces = []

    def counted(fun):
        def wrapper(*args):
            traces.append(fun.__name__)
            return fun(*args)
        return wrapper

    monkeypatch.setattr(map_kind, "_at_points", traced.cached(
        jax.vmap(counted(map_kind._at_point), in_axes=(None, 0, None, None, None)),
        "map_points"))
    monkeypatch.setattr(map_kind, "_margins", traced.cached(
        jax.vmap(counted(map_kind._margins_at), in_axes=(None, 0)), "map_margins"))
    study = parse_study(STUDY)
    cfg, analysis = study.config, study.analysis
    pts, _, _ = map_kind.grid(cfg.theta_max_deg, cfg.theta_step_deg, cfg.phi_step_deg)
    df = map_kind.fundus_map(common.problem_of(study), pts, analysis["samples"],
                             analysis["seed"], cfg.threshold_mm)
    bounds = map_kind.boundaries(study.scenario, cfg.theta_max_deg)
    assert traces == []
    for column in df.columns:
        np.testing.assert_array_equal(df[column].to_numpy(),
                                      done.tables["map"][column].to_numpy(), err_msg=column)
    assert [bounds.reachable, bounds.tilt_limit] == [
        summary["map"]["boundaries"]["reachable"],
        summary["map"]["boundaries"]["tilt_limit"]]
