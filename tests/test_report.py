"""The report layer: pages, figures (PNG + PDF) and tables for every kind of study.

The studies' results are hand-made typed results of the documented shape (what each
kind's ``run`` returns) so the tests stay fast; the sweep's fits and findings are
computed for real from a synthetic table, to keep the report tied to the kind's tables.
"""

from __future__ import annotations

import dataclasses
import re
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from errorlab.analyses import allocation as A
from errorlab.analyses import common, montecarlo, sobol, sweep, tolerance
from errorlab.analyses import linear as linear_kind
from errorlab.analyses import map as map_kind
from errorlab.outputs import BY_NAME, FLAG_NAMES, JOINTS, MAIN
from errorlab.outputs import OUTPUT_NAMES as OUTPUTS
from errorlab.report import figures as F
from errorlab.report import write_report
from errorlab.report.html import fmt, fmt_pm, frame_table, table_with_units
from errorlab.study import parse_study

SCENARIO = {"targets_deg": [[170, 0], [170, 90]], "centre_deg": [180, 0], "through_image": True}
SOURCES = ("robot_alignment_z_deg", "instrument_offset_x_mm", "trocar_roll_deg",
           "joint_offset_theta2_deg", "d_pixel_percent")
COMMAND = "errorlab run studies/test.toml --out /tmp/test-report"


def _study(kind="montecarlo", **extra):
    data = {"study": {"name": f"test-{kind}", "kind": kind,
                      "description": "A study for the report tests."},
            "scenario": SCENARIO, **extra}
    if kind != "sweep":
        data.setdefault("sources", {s: "default" for s in SOURCES})
    return parse_study(data, "studies/test.toml")


def _histograms(rng, n=4000, bins=256):
    """Pooled histograms of the documented shape: edges (K, nb+1), counts (K, nb+2)."""
    draws = {"theta2_error_deg": rng.normal(0.2, 1.0, n),
             "theta4_error_deg": rng.normal(-0.4, 1.2, n),
             "depth_error_mm": rng.normal(0.05, 0.3, n),
             "tip_error_mm": np.hypot(rng.normal(0, 0.5, n), rng.normal(0, 0.5, n)),
             "tip_gap_mm": rng.normal(0, 0.2, n), "visible_centre_error_mm": np.full(n, 0.03)}
    edges = np.empty((len(OUTPUTS), bins + 1))
    counts = np.zeros((len(OUTPUTS), bins + 2))
    for k, name in enumerate(OUTPUTS):
        x = draws[name]
        lo, hi = x.min(), x.max()
        r = max(hi - lo, 1e-6 * max(abs(lo), 1.0))
        edges[k] = np.linspace(lo - 0.3 * r, hi + 0.3 * r, bins + 1)
        counts[k, 1:-1] = np.histogram(x, edges[k])[0]
    counts[0, -1] = 3  # a few samples in the overflow bin
    return SimpleNamespace(pooled_edges=edges, pooled_counts=counts, samples=None), draws


def _sensitivities(rng, unit):
    out = {}
    for s in SOURCES:
        j = rng.normal(0, 1, 2)
        su = "%" if s.endswith("percent") else s.rsplit("_", 1)[-1]
        out[s] = common.Sensitivity(float(j.mean()), float(np.sqrt(np.mean(j**2))), j.tolist(),
                                    float(np.sqrt(np.mean(j**2))) * 0.3, f"{unit}/{su}")
    out["trocar_roll_deg"] = out["trocar_roll_deg"]._replace(sd_contribution=1e-17)  # noise
    return out


def _outputs(rng, draws, sensitivities=True):
    outs = {}
    for name in OUTPUTS:
        x = draws[name]
        unit = BY_NAME[name].unit
        lin = common.LinearStats(float(x.mean()), float(x.std()), [float(x.std())] * 2)
        outs[name] = common.OutputStats(
            unit, f"meaning of {name}", float(x.mean()), float(x.std()),
            float(x.std() / np.sqrt(x.size)), float(x.min()), float(x.max()),
            {f"{q:g}": float(np.quantile(x, q)) for q in (0.05, 0.5, 0.95)},
            {"0.5": float(np.mean(np.abs(x) <= 0.5)), "1": float(np.mean(np.abs(x) <= 1.0))}
            if name == "tip_error_mm" else {},
            [], lin, _sensitivities(rng, unit) if sensitivities else None)
    return outs


def _linear_outputs(rng, draws):
    return {n: common.LinearOutput(o.unit, o.meaning, o.mean, o.sd, o.linear,
                                   _sensitivities(rng, o.unit))
            for n, o in _outputs(rng, draws, sensitivities=False).items()}


def _comparison(outs, variant="base", experiment="function5"):
    """A comparison with a simulated design: predictive draws of the experiment's mean
    and SD (normal and chi-distributed, 500 replicates)."""
    from errorlab.propagate.experiment import ExperimentDraws

    rng = np.random.default_rng(3)
    k = len(OUTPUTS)
    draws = ExperimentDraws(4, 4, 500, rng.normal(0.0, 0.3, (500, k)),
                            np.sqrt(rng.chisquare(15, (500, k)) / 15))
    return common.comparison(experiment, outs, variant, draws, 0.9,
                             ["θ2: no source of this study moves the mean."])


def _header(study):
    return common.Header(2, "test", common.StudyInfo(study.name, study.kind, study.path,
                                                     study.description),
                         dict(study.analysis), common.sources_summary(study),
                         common.plan_summary(study))


def _write(tmp_path, study, result, tables):
    return write_report(tmp_path, study, _header(study), result, tables, COMMAND)


def _check_report(out, files, n_figures):
    html = (out / "index.html").read_text()
    md = (out / "index.md").read_text()
    assert files["html"] == "index.html" and files["markdown"] == "index.md"
    assert "warnings" not in files, files.get("warnings")
    figs = files["figures"]
    assert len(figs) == 2 * n_figures
    assert {f.rsplit(".", 1)[1] for f in figs} == {"png", "pdf"}
    for f in figs:
        p = out / f
        assert p.is_file() and p.stat().st_size > 1000, f
        assert f.startswith("figures/")
        assert f in html and f in md, f"{f} not linked from the pages"
        head = p.read_bytes()[:8]
        assert head.startswith(b"\x89PNG" if f.endswith(".png") else b"%PDF"), f
    assert COMMAND in html and COMMAND in md
    assert html.count("<figcaption>") == n_figures
    # self-contained apart from the figures: inline CSS, no scripts, no remote resources
    assert "<style>" in html and "<script" not in html
    assert not re.search(r'(src|href)="(https?:)?//', html)
    assert "<link" not in html
    return html, md


def test_montecarlo_report_with_comparison_convergence_and_variant(tmp_path):
    rng = np.random.default_rng(0)
    study = _study("montecarlo", compare={"experiment": "function5"})
    mc, draws = _histograms(rng)
    # (the tornado chart of the sensitivities is drawn in test_linear_report)
    outs = _outputs(rng, draws, sensitivities=False)
    vmc, vdraws = _histograms(np.random.default_rng(1))
    vouts = _outputs(rng, vdraws, sensitivities=False)
    flags = dict.fromkeys(FLAG_NAMES, 0.0)
    flags["trocar_switched"] = 0.01
    vsources = dict(study.sources)
    vsources["trocar_roll_deg"] = dataclasses.replace(
        vsources["trocar_roll_deg"], distribution=study.sources["trocar_roll_deg"]
        .distribution.scaled(2.0))
    variant = montecarlo.VariantResult("silicon_phantom", vsources, vmc, vouts, flags)
    cmp = _comparison(outs)
    conv = [montecarlo.ConvergenceRow(s, n, *[0.0 if o == "visible_centre_error_mm"
                                              else c / np.sqrt(n) for o in OUTPUTS])
            for s, c in (("random", 1.0), ("sobol", 0.05), ("lhs", 0.2)) for n in (256, 1024)]
    result = montecarlo.Result(mc, None, outs, flags, cmp, {"phantom": variant},
                               [cmp, _comparison(vouts, "phantom", "silicon_phantom")], conv)
    tables = {"per_target": pd.DataFrame([{"target": 0, "theta_deg": 170.0, "phi_deg": 0.0,
                                           "output": o, "mean": 0.1, "sd": 1.0, "sem": 0.01,
                                           "q0.05": -1.5, "q0.5": 0.1, "q0.95": 1.7}
                                          for o in OUTPUTS]),
              "convergence": pd.DataFrame(conv, columns=montecarlo.ConvergenceRow._fields)}
    files = _write(tmp_path, study, result, tables)
    html, md = _check_report(tmp_path, files, n_figures=5)
    for stem in ("distributions", "convergence", "distributions_phantom", "predictive_base",
                 "predictive_phantom"):
        assert f"figures/{stem}.png" in files["figures"]
    assert "Validation" in html and "0.23 ± 0.99" in html and "silicon_phantom" in html
    assert "predictive intervals" in html and "variance ratio" in html
    assert "no modelled source has a non-zero mean" not in html
    assert 'href="per_target.csv"' in html and "(per_target.csv)" in md
    assert "(deg)" in md  # units in the markdown headers


def _seed_sweep_table():
    """A sweep table of the runner's shape for the seed's seven sources at two targets
    (joint errors linear in the input, as the model gives them; Z untouched)."""
    from errorlab.seed.findings import SEED_SWEEPS

    slopes = {"robot_alignment_z_deg": (-0.4, 0.05), "instrument_offset_x_mm": (3.8, 0.0),
              "instrument_offset_y_mm": (0.0, 3.8), "trocar_roll_deg": (0.0, 1.0),
              "trocar_yaw_deg": (0.4, 0.05), "eye_detection_x_deg": (0.0, 1.0),
              "eye_detection_y_deg": (0.9, 0.03)}
    rows = []
    for s, vals in SEED_SWEEPS.items():
        for t, phi in enumerate((0.0, 90.0)):
            a, b = slopes[s]
            for v in vals:
                rows.append({"source": s, "value": v, "target": t, "theta_deg": 170.0,
                             "phi_deg": phi, "theta2_error_deg": a * v * (1 + 0.1 * t),
                             "theta4_error_deg": b * v + 0.002 * v**2, "depth_error_mm": 0.0,
                             "tip_error_mm": abs(v) * 0.2, "tip_gap_mm": 0.0,
                             "visible_centre_error_mm": 0.0})
    return pd.DataFrame(rows)


def test_sweep_report(tmp_path):
    from errorlab.propagate.sweep import fit_lines
    from errorlab.seed.findings import SEED_SWEEPS, seed_findings

    table = _seed_sweep_table()
    study = _study("sweep", sweep={s: list(v) for s, v in SEED_SWEEPS.items()})
    fits = fit_lines(table)  # the kind's own fit and verdicts
    findings = seed_findings(fits)
    files = _write(tmp_path, study, sweep.Result(table, fits, findings),
                   {"sweep": table, "fits": fits})
    html, _ = _check_report(tmp_path, files, n_figures=2)  # Z is flat: no Z figure
    assert "figures/sweep_joints.png" in files["figures"]
    assert "figures/sweep_slopes.png" in files["figures"]
    assert "Z (depth) error stays below" in html
    assert (html.count('class="agrees"') + html.count('class="tie"')
            + html.count('class="differs"')) == len(findings) == 5
    assert 'href="fits.csv"' in html and 'href="sweep.csv"' in html


@pytest.fixture(scope="module")
def linear_study():
    """The linear study and its linearisation (the variance shares need the Jacobian)."""
    from errorlab.propagate.linear import linearise

    study = _study("linear")
    return study, linearise(common.problem_of(study))


def test_linear_report(tmp_path, linear_study):
    rng = np.random.default_rng(2)
    study, lin = linear_study
    _, draws = _histograms(rng)
    result = linear_kind.Result(lin, _linear_outputs(rng, draws), None)
    files = _write(tmp_path, study, result, {})
    html, _ = _check_report(tmp_path, files, n_figures=1)
    assert "figures/variance_shares.png" in files["figures"] and "linearised" in html
    assert "trocar_roll_deg" in html  # listed as a source, ...
    sens = html.split('id="sensitivities"')[1].split("<h2")[0]
    assert "trocar_roll_deg" not in sens  # ... but its 1e-17 contribution (noise) is left out


def _sobol_indices(rng):
    idx = {}
    for o in MAIN:
        t = rng.dirichlet(np.ones(len(SOURCES)))
        t[-1] = 0.001  # below the 0.005 cut
        idx[o] = {s: sobol.SobolIndex(0.9 * v, [0.8 * v - 0.01, v + 0.02], v,
                                      [0.9 * v, 1.1 * v])
                  for s, v in zip(SOURCES, t, strict=True)}
    return idx


def test_sobol_report(tmp_path):
    study = _study("sobol", analysis={"samples": 256})
    idx = _sobol_indices(np.random.default_rng(3))
    table = pd.DataFrame([{"output": o, "source": s, "target": 0, "first": v.first,
                           "total": v.total} for o, per in idx.items() for s, v in per.items()])
    files = _write(tmp_path, study, sobol.Result(256, 256 * 7, 0.95, idx, table),
                   {"sobol": table})
    html, _ = _check_report(tmp_path, files, n_figures=2)
    assert "figures/sobol.png" in files["figures"] and 'href="sobol.csv"' in html
    assert "figures/sobol_landing.png" in files["figures"]  # the signed landing components


def _tolerance_result():
    from errorlab.analyses import conditional as C

    srcs = {"robot_alignment_z_deg": "deg", "instrument_offset_x_mm": "mm",
            "d_pixel_percent": "%"}
    current = {s: 0.5 * (i + 1) for i, s in enumerate(srcs)}

    def spec(lim, k):
        label = f"tip_error_mm <= {lim} mm with probability >= 95%"
        single = {s: A.SourceTolerance(lim * (i + 1), lim * (i + 1.1), 1.0, u)
                  for i, (s, u) in enumerate(srcs.items())}
        alloc = {s: A.Allocated(lim * 0.5 * (i + 1), lim * 0.45 * (i + 1), 1.0,
                                1.0 / (lim * 0.45 * (i + 1)), lim * 0.45 * (i + 1) >= 1.0,
                                1.0, u, 0.1 if i == 0 else 0.0, i == 0 and k == 1)
                 for i, (s, u) in enumerate(srcs.items())}
        feasible = k == 0  # the second spec: no SD of the source is enough
        cond = C.Conditional(label, ["robot_alignment_z_deg"], {"robot_alignment_z_deg": 0.5},
                             {"robot_alignment_z_deg": 0.0}, 1.4 if feasible else 0.0,
                             {"robot_alignment_z_deg": 0.7 if feasible else 0.0}, feasible,
                             0.97 if feasible else 0.286, [0.96, 0.98] if feasible
                             else [0.27, 0.30], [] if feasible
                             else [C.Blocking("instrument_offset_x_mm", 0.62)], False,
                             A.Verification(4096, 0.951, 0.944, 0.957, True) if feasible
                             else None, "the answer sentence")
        return A.SpecResult(label, ["tip_error_mm"], [lim], 0.95, "equal", single, alloc, 1.0,
                            0.9 + 0.01 * k, A.Verification(8192, 0.953, 0.948, 0.957, True),
                            A.CurrentBudget(0.6, [0.59, 0.61], False), True, [cond])

    specs = [spec(1.0, 0), spec(0.5, 1)]
    scales = list(C.CURVE_SCALES)
    curves = C.ProbabilityCurves(
        scales, 4096, current, srcs, {s: 0.0 for s in srcs},
        [{"label": sp.label, "probability": 0.95} for sp in specs],
        {sp.label: {s: [max(0.0, 1.0 - (0.1 + 0.2 * k) * x * (i + 1)) for x in scales]
                    for i, s in enumerate(srcs)} for k, sp in enumerate(specs)})
    return specs, curves


def test_tolerance_report(tmp_path):
    rng = np.random.default_rng(6)
    study = _study("tolerance")
    mc, draws = _histograms(rng)
    outs = _outputs(rng, draws, sensitivities=False)
    flags = dict.fromkeys(FLAG_NAMES, 0.0)
    mc_result = montecarlo.Result(mc, None, outs, flags, None, {}, [], None)
    specs, curves = _tolerance_result()
    result = tolerance.Result(mc_result, specs,
                              ["tip_error_mm <= 1 mm: current budget fails; must improve: ..."],
                              curves)
    tables = {"tolerance_allocation": pd.DataFrame([{"spec": "a", "source": "x", "unit": "mm",
                                                     "linear_sd": 0.1, "mc_sd": 0.09,
                                                     "current_sd": 0.2, "factor": 2.2}])}
    files = _write(tmp_path, study, result, tables)
    html, _ = _check_report(tmp_path, files, n_figures=3)  # and the distributions
    assert "figures/tolerance_probability.png" in files["figures"]
    assert "figures/tolerance_allocation.png" in files["figures"]
    assert "must improve" in html and "0.953" in html


def _map_table(theta_step=10.0, phi_step=30.0):
    rows = [(180.0, 0.0)] + [(180.0 - a, p) for a in np.arange(theta_step, 40.1, theta_step)
                             for p in np.arange(0.0, 360.0, phi_step)]
    df = pd.DataFrame(rows, columns=["theta_deg", "phi_deg"])
    a = 180.0 - df.theta_deg
    df["tip_error_mean_mm"] = 0.4 + 0.02 * a + 0.1 * np.cos(np.radians(df.phi_deg))
    df["tip_error_sd_mm"] = 0.2
    df["tip_error_sem_mm"] = 0.2 / 8
    df["tip_error_difference_se_mm"] = 0.002
    df["p_within"] = np.clip(1.2 - 0.02 * a, 0, 1)
    for c in ("theta2_sd_deg", "theta4_sd_deg"):
        df[c] = 0.5
    df["landing_mean_right_mm"] = df["landing_mean_up_mm"] = 0.0
    df["landing_sd_right_mm"] = df["linear_sd_right_mm"] = 0.6
    df["landing_sd_up_mm"] = df["linear_sd_up_mm"] = 0.1
    df["landing_corr"] = df["linear_corr"] = 0.2
    for c in ("alpha_deg", "beta_deg", "theta2_deg", "theta4_deg"):
        df[c] = 0.1 * a
    df["theta_ini_deg"], df["depth_mm"] = 23.0, 20.0
    df["reachable"] = a <= 25
    df["tilt_limited"] = a >= 20
    df["outside_visible"] = a > 30
    df["outside_working_angle"] = a > 25
    df["depth_out_of_range"] = df["theta_ini_limited"] = False
    df["trocar_index"] = 1
    return df


def _map_summary(study, df):
    from errorlab.anatomy import landmarks

    ring = [[160.0, float(p)] for p in range(0, 361, 30)]  # a tilt limit 20 deg out
    return map_kind.MapSummary(
        1.0, 64, map_kind.Grid([0.0, 10.0], sorted(set(df.theta_deg)), sorted(set(df.phi_deg))),
        float(df.reachable.mean()), float(df.tilt_limited.mean()),
        map_kind.MapPoint(180.0, 0.0, 0.5), map_kind.MapPoint(140.0, 0.0, 1.3),
        map_kind.MonteCarloError(0.025, 0.002, 0.9, 0.06, 0.8, False), "right",
        landmarks(study.scenario), map_kind.Boundaries(1.0, [[[155.0, 0.0], [155.0, 90.0]]],
                                                       [ring]),
        map_kind.point_records(df))


def test_map_report(tmp_path):
    study = _study("map", analysis={"samples": 64})
    df = _map_table()
    files = _write(tmp_path, study, map_kind.Result(df, _map_summary(study, df)), {"map": df})
    html, _ = _check_report(tmp_path, files, n_figures=3)
    for stem in ("map_tip_error", "map_landing_ellipses", "map_p_within"):
        assert f"figures/{stem}.png" in files["figures"]
    assert "12 o&#x27;clock" in html and 'href="map.csv"' in html
    assert files["pages"] == ["map.html"] and (tmp_path / "map.html").is_file()
    assert "azimuthal equidistant" in html  # the projection is stated


def test_a_failing_figure_is_reported_not_fatal(tmp_path, monkeypatch, linear_study):
    rng = np.random.default_rng(4)
    study, lin = linear_study
    _, draws = _histograms(rng)
    result = linear_kind.Result(lin, _linear_outputs(rng, draws), None)

    def boom(*a, **k):
        raise RuntimeError("no luck")

    monkeypatch.setattr(F, "variance_figure", boom)
    files = _write(tmp_path, study, result, {})
    assert files["figures"] == [] and "no luck" in files["warnings"][0]
    assert "no luck" in (tmp_path / "index.html").read_text()


# ---------------------------------------------------------------------------------------
# plot functions: each returns an Axes and draws into a given one


def _sweep_tables():
    rows, fits = [], []
    for s in ("robot_alignment_z_deg", "instrument_offset_x_mm"):
        for t, phi in enumerate((0.0, 90.0)):
            for v in (-1.0, 0.0, 1.0):
                rows.append({"source": s, "value": v, "target": t, "theta_deg": 170.0,
                             "phi_deg": phi, "theta2_error_deg": 0.4 * v,
                             "theta4_error_deg": 0.1 * v, "depth_error_mm": 0.0})
            for o, k in zip(JOINTS, (0.4, 0.1, 0.0), strict=True):
                fits.append({"source": s, "target": t, "output": o, "slope": k,
                             "intercept": 0.0, "r2": 1.0, "max_deviation": 0.0})
    return pd.DataFrame(rows), pd.DataFrame(fits)


def _plot_calls():
    rng = np.random.default_rng(5)
    mc, draws = _histograms(rng)
    outs = _outputs(rng, draws)
    sweep, fits = _sweep_tables()
    specs, curves = _tolerance_result()
    conv = [montecarlo.ConvergenceRow(s, n, *[1 / np.sqrt(n)] * len(OUTPUTS))
            for s in ("random", "sobol") for n in (256, 512, 1024)]
    contrib = {s: v.sd_contribution for s, v in outs["theta2_error_deg"].sensitivities.items()}
    t2 = "theta2_error_deg"
    return {
        "histogram": (lambda ax: F.plot_histogram(
            mc.pooled_edges[0], mc.pooled_counts[0], output=t2, seed=(0.2, 1.0),
            predicted=(0.1, 1.1), linear=(0.0, 1.0), ax=ax), False),
        "tornado": (lambda ax: F.plot_tornado(contrib, output=t2, total=1.0, ax=ax), False),
        "convergence": (lambda ax: F.plot_convergence(conv, output=t2, ax=ax), False),
        "sweep": (lambda ax: F.plot_sweep(sweep, fits, "robot_alignment_z_deg", ax=ax), False),
        "sobol": (lambda ax: F.plot_sobol(_sobol_indices(rng)[t2], output=t2, ax=ax), False),
        "tolerance": (lambda ax: F.plot_probability(curves, "robot_alignment_z_deg", ax=ax),
                      False),
        "allocation": (lambda ax: F.plot_allocation(specs, ax=ax), False),
        "fundus": (lambda ax: F.plot_fundus_map(_map_table(), "p_within", label="P", ax=ax),
                   True),
        "marginal": (lambda ax: F.plot_marginal(
            rng.lognormal(0.0, 0.5, 500), np.geomspace(0.1, 10, 50),
            np.ones(50), [0.5, 2.0], label="scale", log=True, ax=ax), False),
    }


@pytest.mark.parametrize("name", list(_plot_calls()))
def test_plot_functions_return_axes_and_accept_an_existing_one(name):
    call, polar = _plot_calls()[name]
    ax = call(None)
    assert isinstance(ax, Axes) and isinstance(ax.figure, Figure)
    assert ax.figure.get_size_inches()[0] == pytest.approx(F.COLUMN_WIDTH_IN)
    fig = Figure(figsize=(7, 3))
    given = fig.add_subplot(1, 2, 2, projection="polar" if polar else None)
    assert call(given) is given
    assert given.has_data() or given.collections or given.patches or given.texts
    # every drawn axis is labelled (polar maps: the colour bar)
    label = given.get_xlabel() if not polar else fig.axes[-1].get_ylabel()
    assert label


def test_fundus_map_needs_a_polar_axes():
    with pytest.raises(ValueError, match="polar"):
        F.plot_fundus_map(_map_table(), "p_within", label="P", ax=Figure().add_subplot())


def test_fundus_map_orientation():
    ax = F.plot_fundus_map(_map_table(), "tip_error_mean_mm", label="tip (mm)")
    assert ax.get_theta_direction() == -1  # clockwise
    assert ax.get_theta_offset() == pytest.approx(np.pi / 2)  # 0 deg at the top


def test_rebin_histogram_keeps_the_mass():
    edges = np.linspace(-1, 1, 2049)
    counts = np.zeros(2050)
    counts[1:-1][900:1100] = 1.0
    counts[0], counts[-1] = 5, 15
    e, dens, under, over = F.rebin_histogram(edges, counts, n_bins=40)
    assert len(dens) <= 41 and e[0] >= -1 and e[-1] <= 1 + 1e-12
    assert np.sum(dens * np.diff(e)) + under + over == pytest.approx(1.0)
    assert under == pytest.approx(5 / 220) and over == pytest.approx(15 / 220)


def test_tables_carry_units():
    df = pd.DataFrame({"output": ["theta2_error_deg", "depth_error_mm"],
                       "source": ["trocar_roll_deg"] * 2,
                       "target": [0, 0], "per_unit": [1.0, 0.5], "sd_contribution": [2.0, 1.0],
                       "theta_deg": [170.0, 170.0], "p_within": [0.5, 0.6]})
    shown, units = table_with_units(df)
    assert list(shown["unit"]) == ["deg", "mm"]
    assert list(shown["per_unit unit"]) == ["deg/deg", "mm/deg"]
    u = dict(zip(shown.columns, units, strict=True))
    assert u["theta_deg"] == "deg" and u["p_within"] == "1"
    assert u["sd_contribution"] == "→ unit" and u["per_unit"] == "→ per_unit unit"
    t = frame_table("t", pd.DataFrame({"x_mm": np.arange(50.0)}), csv="x.csv", max_rows=10)
    assert len(t.rows) == 10 and "x.csv" in t.note and t.units == ["mm"]


def test_number_formatting():
    assert fmt(None) == "–" and fmt(True) == "yes" and fmt(3) == "3"
    assert fmt(1.234567) == "1.235" and fmt(3e-17) == "0" and fmt(2.5e-5) == "2.50e-05"
    assert fmt(float("inf")) == "∞" and fmt(float("nan")) == "–"
    assert fmt_pm(0.0168, 1.329) == "0.02 ± 1.33"
    assert fmt_pm(-3e-17, 0.1006) == "0.00 ± 0.10"
    assert fmt_pm(-0.0003, 0.0186) == "0.000 ± 0.019"


def test_probability_figure_names_the_flat_sources_instead_of_drawing_them():
    from errorlab.analyses import conditional as C
    from errorlab.analyses.tolreport import flat_caption

    scales = list(C.CURVE_SCALES)
    step = {"a_deg": 0.0, "b_deg": 0.009, "c_deg": 0.011, "d_deg": 0.3}  # largest change
    p = {s: [0.5 + d * (x == 0.0) for x in scales] for s, d in step.items()}
    curves = C.ProbabilityCurves(scales, 1024, dict.fromkeys(step, 1.0), dict.fromkeys(step, "deg"),
                                 dict.fromkeys(step, 0.0), [{"label": "L", "probability": 0.9}],
                                 {"L": p})
    assert F.flat_sources(curves) == ["a_deg", "b_deg"]
    fig = F.probability_figure(curves, ncol=4)
    drawn = [ax.get_title(loc="left") for ax in fig.axes if ax.axison]
    assert len(drawn) == 2 and drawn[0].startswith("d_deg")  # ordered by the fall
    assert "Not drawn: the 2 sources" in flat_caption(curves) and "a_deg, b_deg" in flat_caption(
        curves)


def test_p_reach_scale_spans_the_maps_own_range():
    from errorlab.analyses.mapreport import p_scale

    assert p_scale(np.array([0.431, 0.45, 0.469])) == pytest.approx((0.43, 0.47))
    assert p_scale(np.array([1.0, 1.0])) == pytest.approx((0.99, 1.0))  # a uniform map


def test_predictive_axis_keeps_the_distribution_visible():
    draws = np.random.default_rng(8).normal(0.1, 0.02, 4000)  # an SD of Z, say
    far = F.plot_predictive(draws, 0.87, (0.07, 0.13), statistic="SD",
                            output="depth_error_mm")
    lo, hi = far.get_xlim()
    assert hi < 0.3 and hi - lo < 0.2  # the axis stays on the draws ...
    assert any("0.87" in t.get_text() for t in far.texts)  # ... and names the measured value
    near = F.plot_predictive(draws, 0.16, (0.07, 0.13), statistic="SD",
                             output="depth_error_mm")
    assert near.get_xlim()[1] > 0.16 and not near.texts  # drawn as a line inside


def test_allocation_figure_leaves_out_the_sources_no_spec_allocates():
    from errorlab.analyses.tolreport import unallocated_caption

    specs, _ = _tolerance_result()
    inf = float("inf")  # the linear model sees no effect: any SD meets the spec
    specs = [s._replace(allocation={**s.allocation, "d_pixel_percent": A.Allocated(
        inf, inf, 0.02, 0.0, True, 1.0, "%", 0.0, False)}) for s in specs]
    assert F.unallocated_sources(specs) == ["d_pixel_percent"]
    fig = F.allocation_figure(specs)
    labels = [t.get_text() for t in fig.axes[0].get_yticklabels()]
    assert "d_pixel_percent" not in labels and "robot_alignment_z_deg" in labels
    assert "Not drawn: d_pixel_percent" in unallocated_caption(specs)
    # allocated in one spec only: drawn
    specs[1] = _tolerance_result()[0][1]
    assert F.unallocated_sources(specs) == []
    # a spec no allocation meets is named in the caption, not drawn
    specs = [specs[0]._replace(feasible=False), specs[1]]
    assert "Not shown, as no allocation meets it" in unallocated_caption(specs)
    assert specs[0].label in unallocated_caption(specs)


def test_design_map_of_a_region_draws_its_three_fundus_panels():
    """The design kind's map over a fundus region (baseline, optimum, difference): it
    once passed ``boundaries=False`` to the fundus map, which read it as boundaries to
    draw and failed, so the shipped design report had no map."""
    import pandas as pd

    rows = []
    for theta in (180.0, 170.0, 160.0, 150.0):
        for phi in ((0.0,) if theta == 180.0 else np.arange(0.0, 360.0, 45.0)):
            base = 0.5 + 0.01 * (180.0 - theta)
            rows.append({"case": 0, "target": len(rows), "theta_deg": theta, "phi_deg": phi,
                         "weight": 1.0, "baseline": base, "optimum": base + 0.05,
                         "difference": 0.05})
    fig = F.design_map_figure(pd.DataFrame(rows), "P(tip <= 1 mm)", True)
    polar = [ax for ax in fig.axes if ax.name == "polar"]
    assert len(polar) == 3
    assert all(ax.collections for ax in polar)  # each panel drew its grid


def test_a_kind_s_run_row_under_a_default_label_replaces_that_row(tmp_path, monkeypatch):
    """The Run table's own rows (targets, their directions) give way, in place, to a
    kind's row with the same label (the design kind's region grid); the kind's other
    rows follow."""
    from errorlab.analyses import interface
    from errorlab.report import writer

    study = _study("linear")
    kind = interface.get("linear")
    rows = [("targets", 25, "grid points"), ("a kind's own row", 7, "")]
    monkeypatch.setitem(interface._KINDS, "linear", kind._replace(
        report=lambda page, s, r: None, run_rows=lambda s, r: rows))
    writer.write_report(tmp_path, study, _header(study), None, {})
    text = (tmp_path / "index.md").read_text()
    run = text[text.index("**Run**"):].split("\n\n")[1]
    lines = [ln for ln in run.splitlines() if ln.startswith("| ") and "quantity" not in ln]
    assert lines[0] == "| targets | 25 | grid points |"
    assert lines[1].startswith("| target directions")
    assert lines[-1] == "| a kind's own row | 7 |  |"
    assert sum(ln.startswith("| targets |") for ln in lines) == 1


def test_a_probability_several_specs_require_is_one_dashed_line():
    """Specs that require the same probability get one dark grey dashed line (coloured
    ones would hide each other); a probability of one spec keeps that spec's colour."""
    from matplotlib.colors import to_hex

    from errorlab.analyses import conditional as C
    from errorlab.report.figures.tolerance import SHARED_LINE, spec_colour

    scales = list(C.CURVE_SCALES)
    specs = [{"label": "A", "probability": 0.95}, {"label": "B", "probability": 0.95},
             {"label": "C", "probability": 0.9}]
    p = {sp["label"]: {"s_deg": [0.5] * len(scales)} for sp in specs}
    curves = C.ProbabilityCurves(scales, 1024, {"s_deg": 1.0}, {"s_deg": "deg"},
                                 {"s_deg": 0.0}, specs, p)
    ax = F.plot_probability(curves, "s_deg")
    dashed = [(ln.get_ydata()[0], to_hex(ln.get_color())) for ln in ax.get_lines()
              if ln.get_linestyle() == "--"]
    assert sorted(dashed) == sorted([(0.95, to_hex(SHARED_LINE)),
                                     (0.9, to_hex(spec_colour(2)))])


def test_the_scale_bar_goes_where_nothing_is_drawn():
    """Points everywhere on the map but in one free sector (60°-120° of clock angle):
    the 1 mm bar of the landing-ellipse map is placed inside that sector, off every point."""
    from errorlab.report.figures.fundus import scale_bar_place

    r_max, length = 50.0, 4.7
    t, r = np.meshgrid(np.radians(np.arange(0.0, 360.0, 3.0)), np.arange(2.0, 48.0, 2.0))
    free = (t > np.radians(60.0)) & (t < np.radians(120.0))
    angle, a0 = scale_bar_place([(t[~free], r[~free])], r_max, length)
    assert 60.0 < np.degrees(angle) < 120.0
    assert 0.0 < a0 and a0 + length <= 0.95 * r_max
    assert scale_bar_place([], r_max, length) == pytest.approx((np.radians(240.0), 30.0))


@pytest.mark.parametrize("second", [0.95, 0.9])
def test_the_tolerance_caption_speaks_of_a_shared_line_only_when_there_is_one(tmp_path,
                                                                               second):
    from errorlab.analyses import tolreport
    from errorlab.report.page import Page

    specs, curves = _tolerance_result()
    curves = curves._replace(specs=[curves.specs[0], {**curves.specs[1],
                                                      "probability": second}])
    page = Page(tmp_path, "t")
    tolreport._probability_figure(page, tolerance.Result(None, specs, [], curves))
    caption = next(b.caption for b in page.doc.blocks if hasattr(b, "caption"))
    assert ("dark grey where several specs require the same probability" in caption) == (
        second == 0.95)
