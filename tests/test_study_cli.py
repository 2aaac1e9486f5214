"""Study files, the CLI and the shipped studies' schema: bad input is one line, exit 2,
nothing written; a good study writes a complete summary."""

import contextlib
import io
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from errorlab.cli import main
from errorlab.errors import InputError
from errorlab.report import saving
from errorlab.study import SCHEMA, load_study, parse_study

ROOT = Path(__file__).resolve().parents[1]

GOOD = """
[study]
kind = "montecarlo"
[scenario]
targets_deg = [[170, 0], [170, 180]]
centre_deg = [180, 0]
[sources.joint_offset_theta2_deg]
sd = 0.5
[sources.eye_tilt_x_deg]
distribution = "uniform"
low = -0.1
high = 0.1
[analysis]
samples = 3000
seed = 4
compare_linear = true
[analysis.thresholds]
theta2_error_deg = [0.5, 1.0]
[compare]
experiment = "function5"
"""


def _write(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("patch, key, allowed", [
    (("[analysis]", "[analysis]\nsamplez = 3"), "analysis.samplez", "one of"),
    (("samples = 3000", "samples = \"many\""), "analysis.samples", "an integer"),
    (("sd = 0.5", "sd = -0.5"), "sources.joint_offset_theta2_deg.sd", "sd >= 0"),
    (("[sources.joint_offset_theta2_deg]", "[sources.joint_offset_theta9_deg]"),
     "sources.joint_offset_theta9_deg", "errorlab sources"),
    (("[[170, 0], [170, 180]]", "[[80, 0], [170, 180]]"), "scenario.targets_deg[0]",
     "[90, 180]"),
    (("kind = \"montecarlo\"", "kind = \"magic\""), "study.kind", "montecarlo"),
    (("seed = 4", "seed = 9223372036854775808"), "analysis.seed", "[0, 2**63)"),
    (("experiment = \"function5\"", "experiment = \"mars\""), "compare.experiment",
     "whole_workflow"),
])
def test_bad_study_is_one_clear_line(tmp_path, capsys, patch, key, allowed):
    path = _write(tmp_path, GOOD.replace(*patch))
    with pytest.raises(InputError) as exc:
        load_study(path)
    msg = str(exc.value)
    assert str(path) in msg and key in msg and allowed in msg and "\n" not in msg
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and key in err and "Traceback" not in err
    assert not out.exists() and not list(tmp_path.glob(".out.*"))


def test_missing_file_and_bad_toml(tmp_path, capsys):
    assert main(["run", str(tmp_path / "none.toml")]) == 2
    assert "no such study file" in capsys.readouterr().err
    bad = _write(tmp_path, "[study\nkind=")
    assert main(["run", str(bad)]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_correlation_must_be_valid(tmp_path):
    text = GOOD + """
[sources.eye_detection_x_deg]
sd = 0.2
[correlation]
sources = ["joint_offset_theta2_deg", "eye_detection_x_deg"]
matrix = [[1.0, 1.5], [1.5, 1.0]]
"""
    with pytest.raises(InputError, match="correlation"):
        load_study(_write(tmp_path, text))


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    path = _write(tmp, GOOD)
    out = tmp / "out"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.MonkeyPatch.context() as mp:
        _record_linearisations(mp)
        assert main(["run", str(path), "--out", str(out), "--seed", "7", "--quiet",
                     "--timings"]) == 0
    (tmp / "stderr.txt").write_text(err.getvalue())
    return out


EVENTS: list = []  # what the Monte Carlo kind did, in order, during ``ran``


def _record_linearisations(mp):
    from errorlab.analyses import montecarlo as mc
    from errorlab.propagate import linear

    def recorded(name, fun, after=lambda: None):
        def call(*args, **kwargs):
            out = fun(*args, **kwargs)
            EVENTS.append((name, after()))
            return out
        return call

    mp.setattr(mc, "linearise", recorded("linearise", mc.linearise))
    mp.setattr(mc, "simulate_experiment", recorded("experiment", mc.simulate_experiment))
    mp.setattr(mc, "linear_done", recorded(
        "done", mc.linear_done, lambda: len(linear._value_and_jacobian.programs)))


def test_timings_say_where_the_wall_time_went(ran):
    line, = [x for x in (ran.parent / "stderr.txt").read_text().splitlines()
             if x.startswith("errorlab: timings: ")]
    found = dict(re.findall(r"(\w[a-z -]*?) (\d+\.\d\d) s", line.split(": ", 2)[2]))
    stages = ("start-up and checks", "computation", "report and files")
    assert list(found) == [*stages, "total"], line
    seconds = {k: float(v) for k, v in found.items()}
    assert seconds["computation"] > 0 and seconds["report and files"] > 0
    assert seconds["start-up and checks"] >= 0  # here in-process: imports already done
    # the stages follow one another inside the total (rounded to 0.01 s each)
    assert sum(seconds[k] for k in stages) <= seconds["total"] + 0.03
    # and the process's peak memory (heap.peak_rss_mb): JAX and a compiled model, at least
    peak, = re.findall(r"; peak memory (\d+) MB \(this process's", line)
    assert 100 < int(peak) < 100_000
    # and its figure workers' own (one on two cores, none on one), each from its figures
    workers = re.findall(r"figure workers' ([\d, ]+) MB\)$", line)
    if saving.processes() > 0:
        assert len(workers) == 1 and 1 <= len(workers[0].split(", ")) <= saving.processes()
        assert all(30 < int(mb) < 1000 for mb in workers[0].split(", ")), line
    else:
        assert "no figure workers: every figure written here" in line


def test_every_linearisation_comes_before_the_jacobian_is_dropped_and_the_experiments(ran):
    """The Monte Carlo kind linearises for the run and for each experiment's explanation,
    then drops the Jacobian's program (inside ``errorlab run``: none left loaded), and
    only then simulates the experiments (the study's peak of memory)."""
    names = [name for name, _ in EVENTS]
    assert names.count("done") == 1 and names.count("experiment") >= 1
    done = names.index("done")
    assert names[:done] == ["linearise"] * done and done >= 2  # the run's and the base's
    assert EVENTS[done][1] == 0  # the Jacobian's programs: dropped
    assert "linearise" not in names[done:] and "experiment" in names[done:]


def test_run_writes_summary_tables_and_study(ran):
    s = json.loads((ran / "summary.json").read_text())
    assert s["analysis"]["seed"] == 7 and s["analysis"]["samples"] == 3000
    for name in ("theta2_error_deg", "theta4_error_deg", "depth_error_mm", "tip_error_mm"):
        o = s["outputs"][name]
        for key in ("mean", "sd", "quantiles", "per_target", "linear", "sensitivities"):
            assert key in o, (name, key)
    o = s["outputs"]["theta2_error_deg"]
    # theta2 error = joint offset exactly (it enters additively, docs/model.md sec. 9):
    # SD 0.5 deg within 5 standard errors of a sample SD
    assert abs(o["sd"] - 0.5) < 5 * 0.5 / math.sqrt(2 * 3000)
    assert o["sensitivities"]["joint_offset_theta2_deg"]["per_unit"] == pytest.approx(1.0)
    # P(|N(0, 0.5)| <= 0.5) = 0.6827
    assert abs(o["p_within"]["0.5"] - 0.6827) < 5 * math.sqrt(0.68 * 0.32 / 3000)
    assert s["comparison"]["experiment"] == "function5"
    assert (ran / "study.toml").read_text().startswith("\n[study]")
    assert (ran / "per_target.csv").exists() and (ran / "sensitivities.csv").exists()


def test_summary_has_no_nan(ran):
    text = (ran / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text


def test_rerun_replaces_an_errorlab_result_but_not_a_foreign_file(ran, capsys):
    study = ran / "study.toml"
    before = json.loads((ran / "summary.json").read_text())
    assert set(before["files"]) == {str(p.relative_to(ran)) for p in ran.rglob("*")
                                    if p.is_file()}
    marker = ran / "notes.txt"
    marker.write_text("mine")
    assert main(["run", str(study), "--out", str(ran), "--quiet", "--samples", "2048"]) == 2
    err = capsys.readouterr().err
    assert "notes.txt" in err and err.count("\n") == 1
    assert marker.read_text() == "mine"  # the user's file survives, the result too
    assert json.loads((ran / "summary.json").read_text())["analysis"]["samples"] == 3000
    marker.unlink()
    assert main(["run", str(study), "--out", str(ran), "--quiet", "--samples", "2048"]) == 0
    assert json.loads((ran / "summary.json").read_text())["analysis"]["samples"] == 2048
    assert not list(ran.parent.glob(".errorlab-*"))


def test_shipped_studies_validate():
    from errorlab.cli.check import cost_lines

    paths = sorted((ROOT / "studies").glob("*.toml"))
    assert len(paths) >= 5
    for p in paths:
        st = load_study(p)
        assert st.kind in ("montecarlo", "linear", "sweep", "sobol", "tolerance", "map",
                           "calibration", "design")
        assert not st.notes, st.notes  # no old names in the shipped studies
        # errorlab check names the programs a run compiles, for every kind
        assert any(line.startswith("# compiled shapes: ") and len(line) > 40
                   for line in cost_lines(st)), p.name


def test_readme_documents_every_study_key():
    from errorlab.study import schema_markdown

    readme = (ROOT / "README.md").read_text()
    for section, spec in SCHEMA.items():
        for key in spec:
            assert f"`{section}.{key}`" in readme, f"{section}.{key} missing from README"
    # the table is the validator's own: its ranges, defaults and allowed values
    missing = [row for row in schema_markdown().splitlines() if row not in readme]
    assert not missing, "README rows differ from the schema (python -m errorlab.study.docs " \
        "--write README.md):\n" + "\n".join(missing)


def test_sources_and_paper_commands(capsys):
    assert main(["sources", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert len(rows) == 34 and {"name", "unit", "side", "default", "origin", "scope",
                                  "allowed"} <= set(rows[0])
    assert all(r["why"].startswith(r["origin"] + ":") for r in rows)
    assert main(["paper", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert all(set(r) == {"quantity", "seed", "errorlab", "unit"} for r in rows)
    by = {r["quantity"]: r for r in rows}
    k2 = by["kappa2, fovea angle from the optical axis"]
    assert abs(k2["errorlab"] - k2["seed"]) < 0.01
    te = by["theta_error for x_error = 0.5 mm"]
    assert abs(te["errorlab"] - te["seed"]) < 0.01


def test_linear_study_kind(tmp_path):
    st = parse_study({
        "study": {"kind": "linear"},
        "scenario": {"targets_deg": [[170, 90]], "centre_deg": [180, 0]},
        "sources": {"instrument_offset_x_mm": {"sd": 0.5}},
    })
    from errorlab.runner import compute

    summary = compute(st).summary
    sens = summary["outputs"]["theta2_error_deg"]["sensitivities"]["instrument_offset_x_mm"]
    # d/dx arctan(x / 15 mm) at 0 = 1/15 rad/mm (seed Eq. (error2), 35 - 20 mm)
    assert sens["per_unit"] == pytest.approx(np.degrees(1 / 15.0), rel=1e-9)
    assert summary["outputs"]["theta2_error_deg"]["sd"] == pytest.approx(0.5 * np.degrees(1 / 15))


def test_keep_samples_refused_for_huge_runs(tmp_path):
    text = GOOD.replace("samples = 3000", "samples = 2000000\nkeep_samples = true")
    with pytest.raises(InputError, match="analysis.keep_samples"):
        load_study(_write(tmp_path, text))


def test_reports_command_with_no_studies(tmp_path, capsys):
    out = tmp_path / "reports"
    assert main(["reports", "--studies", str(tmp_path), "--out", str(out)]) == 2
    assert "no study files" in capsys.readouterr().err and not out.exists()


def test_comparison_verdict_is_computed_from_the_checks():
    """The verdict names which measured statistics fall inside their predictive
    intervals and which do not, with their tail probabilities; no fixed sentence."""
    from errorlab.analyses.common import ComparisonRow, Design, comparison_verdict
    from errorlab.propagate.experiment import predictive_check

    draws = np.linspace(-1.0, 1.0, 1001)
    sd_draws = np.linspace(0.5, 1.5, 1001)
    rows = {"theta2_error_deg": ComparisonRow(0.1, 1.0, 0.0, 1.0,
                                              predictive_check(draws, 0.1, 0.9),
                                              predictive_check(sd_draws, 1.0, 0.9), 1.0),
            "depth_error_mm": ComparisonRow(1.8, 3.0, 0.0, 1.0,
                                            predictive_check(draws, 1.8, 0.9),
                                            predictive_check(sd_draws, 3.0, 0.9), 0.1)}
    v = comparison_verdict(rows, Design(4, 4, 1001, 0.9))
    assert "2 of the 4 measured statistics fall inside" in v
    assert "θ2 mean, θ2 SD" in v and "Z mean (above the interval" in v
    assert "non-zero mean" not in v
    no_design = comparison_verdict({"theta2_error_deg": ComparisonRow(
        0.1, 2.0, 0.0, 1.0, None, None, None)}, None)
    assert "θ2 0.25" in no_design  # the variance ratio (1 / 2)^2


def test_old_output_names_are_accepted_with_a_note(tmp_path):
    text = GOOD.replace("theta2_error_deg = [0.5, 1.0]", "theta2_deg = [0.5, 1.0]")
    st = load_study(_write(tmp_path, text))
    assert st.analysis["thresholds"] == {"theta2_error_deg": [0.5, 1.0]}
    assert len(st.notes) == 1 and "old name of theta2_error_deg" in st.notes[0]
    both = GOOD.replace("theta2_error_deg = [0.5, 1.0]",
                        "theta2_error_deg = [0.5]\ntheta2_deg = [1.0]")
    with pytest.raises(InputError, match="both given"):
        load_study(_write(tmp_path, both, "both.toml"))


def test_the_command_prints_everything_before_it_ends(tmp_path):
    """The console script ends with os._exit: its output must be flushed first, also into
    a pipe (a fresh interpreter through ``python -m errorlab.cli``)."""
    import os
    import subprocess
    import sys

    from errorlab.sources import REGISTRY

    # the table: one print per source, so the end sits in the buffer until flushed
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # buffered
    p = subprocess.run([sys.executable, "-m", "errorlab.cli", "sources"],
                       capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)
    assert p.returncode == 0, p.stderr
    names = [line.split()[0] for line in p.stdout.splitlines()[1:] if line.strip()]
    assert [n for n in names if n in REGISTRY] == list(REGISTRY)


def test_a_bad_figure_process_count_stops_the_run_before_any_work(tmp_path, monkeypatch,
                                                                    capsys):
    monkeypatch.setenv("ERRORLAB_FIGURE_PROCESSES", "two")
    path = _write(tmp_path, GOOD)
    assert main(["run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ERRORLAB_FIGURE_PROCESSES = 'two'" in err[0], err
    assert "allowed: a whole number >= 0" in err[0]
    assert not (tmp_path / "out").exists()


def test_checking_a_study_imports_neither_pandas_nor_matplotlib():
    """A study is read and checked (``errorlab check``, a run's start-up) without pandas'
    0.4 s or matplotlib's second of imports: a run imports them in the background while it
    computes (runner.run_study), and ``errorlab check`` never."""
    import subprocess
    import sys

    code = ("import sys, contextlib, io; from errorlab.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            "    code = main(['check', 'studies/paper_validation.toml'])\n"
            "print(code, 'pandas' in sys.modules, 'matplotlib' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[1], check=True).stdout
    assert out.split() == ["0", "False", "False"]
