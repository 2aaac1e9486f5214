"""Adding a study kind is local: a toy kind registered here, and nowhere else, runs from a
study file to summary.json and index.html through the command line, with its own table
validated at parse time and its lines printed."""

from __future__ import annotations

import json
from typing import NamedTuple

import numpy as np
import pytest

from errorlab.analyses import interface
from errorlab.cli import main
from errorlab.model.workflow import nominal_plan
from errorlab.schema import Number, check_table


class ToyConfig(NamedTuple):
    scale: float


class ToyResult(NamedTuple):
    depth_mm: list  # the nominal planned depths, scaled


def _parse(ctx) -> ToyConfig:
    return ToyConfig(**check_table(ctx.path, "toy", ctx.table("toy"), TOY))


def _run(study, progress=False) -> ToyResult:
    plan = nominal_plan(study.scenario)
    return ToyResult([study.config.scale * float(z) for z in np.asarray(plan.depth_mm)])


def _report(page, study, r: ToyResult) -> None:
    page.section("Toy", "toy")
    page.para(f"scaled depths: {', '.join(f'{z:.3f}' for z in r.depth_mm)}")


TOY = {"scale": Number("what the depths are multiplied by", 1.0, low=0.0, low_open=True)}
TOY_KIND = interface.Analysis(
    kind="toy", summary_line="scaled nominal depths", tables={"toy": TOY},
    shared=frozenset(), analysis_keys=frozenset(), parse=_parse,
    estimate=lambda study: interface.Cost(study.n_targets, 0), run=_run,
    summary=lambda study, r: {"toy": r},
    tables_of=lambda study, r: {},
    report=_report, run_rows=lambda study, r: [("scale", study.config.scale, "")],
    lines=lambda study, r: [f"  toy depths {r.depth_mm}"])

STUDY = """
[study]
kind = "toy"
[scenario]
targets_deg = [[170, 0], [170, 90]]
centre_deg = [180, 0]
[toy]
scale = 2.0
"""


@pytest.fixture()
def toy():
    interface.register(TOY_KIND)
    yield TOY_KIND
    interface.unregister("toy")


def test_a_registered_kind_runs_end_to_end(toy, tmp_path, capsys):
    path = tmp_path / "toy.toml"
    path.write_text(STUDY)
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["study"]["kind"] == "toy"
    # the kind's own block, as its typed result, converted once when written
    depths = summary["toy"]["depth_mm"]
    plan = summary["nominal_plan"]["targets"]
    assert depths == pytest.approx([2.0 * t["depth_mm"] for t in plan], rel=1e-15)
    html = (out / "index.html").read_text()
    assert "Toy" in html and f"{depths[0]:.3f}" in html and "scale" in html
    assert "toy depths" in printed
    assert set(summary["files"]) == {"summary.json", "study.toml", "index.html", "index.md"}


def test_a_registered_kind_validates_its_table(toy, tmp_path, capsys):
    path = tmp_path / "toy.toml"
    path.write_text(STUDY.replace("scale = 2.0", "scale = -1.0"))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "toy.scale = -1.0 is not allowed" in err and err.count("\n") == 1
    # another kind's table is refused in a toy study, and the toy's in others
    path.write_text(STUDY + "[map]\nthreshold_mm = 1.0\n")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    assert "not used by kind = toy" in capsys.readouterr().err


def test_an_unregistered_kind_is_refused(tmp_path, capsys):
    path = tmp_path / "toy.toml"
    path.write_text(STUDY)
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "study.kind = 'toy' is not allowed" in err


def test_the_kinds_keep_their_order_whatever_is_imported_first():
    # a test module that imports analyses.map before anything else used to move map to
    # the end of the README's tables (CI failed on it)
    import subprocess
    import sys

    code = ("from errorlab.analyses import map, tolerance, sweep\n"
            "from errorlab.analyses import builtin, interface\n"
            "print(list(interface.kinds())[:len(builtin.ORDER)] == list(builtin.ORDER))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.stdout.strip() == "True", out.stderr


def test_a_registered_kind_comes_after_the_shipped_ones(toy):
    from errorlab.analyses import builtin

    assert list(interface.kinds()) == [*builtin.ORDER, "toy"]


def test_the_study_key_table_names_every_shipped_kind():
    # the README's study.kind row is generated from this text, which is written out (a
    # study is loaded without importing every kind); it had left out two shipped kinds
    from errorlab.analyses import builtin
    from errorlab.study import KIND_TEXT

    listed = KIND_TEXT.split("(", 1)[1].split(",", 1)[0].split(" / ")
    assert listed == list(builtin.ORDER)
