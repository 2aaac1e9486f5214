"""The study workflow: `errorlab new` (a commented template per kind, a valid study, never
overwriting a file) and `errorlab check` (the study resolved, writing nothing)."""

import pytest

from errorlab.analyses.builtin import ORDER as BUILT_IN  # every shipped kind
from errorlab.analyses.interface import kinds
from errorlab.cli import main
from errorlab.study import load_study


@pytest.mark.parametrize("kind", BUILT_IN)
def test_new_writes_a_valid_commented_study(kind, tmp_path, capsys):
    path = tmp_path / f"{kind}.toml"
    assert main(["new", kind, "--out", str(path)]) == 0
    text = path.read_text()
    study = load_study(path)  # validates everything, the resource limits included
    assert study.kind == kind and text.count("\n# ") > 10  # commented defaults
    # every commented key is a key of the schema: uncommenting it keeps the study valid
    if kind == "montecarlo":
        uncommented = text.replace("# sampler = ", "sampler = ").replace(
            "# quantiles = ", "quantiles = ")
        path.write_text(uncommented)
        assert load_study(path).analysis["sampler"] == "random"


def test_new_never_overwrites_and_knows_the_kinds(tmp_path, capsys):
    path = tmp_path / "mine.toml"
    path.write_text("keep me")
    assert main(["new", "sweep", "--out", str(path)]) == 2
    assert path.read_text() == "keep me"
    assert "already exists" in capsys.readouterr().err
    assert main(["new", "sweeep"]) == 2
    assert "did you mean 'sweep'" in capsys.readouterr().err
    assert main(["new", "map"]) == 0 and 'kind = "map"' in capsys.readouterr().out
    assert set(BUILT_IN) <= set(kinds())


def test_check_prints_the_resolved_study_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text('[study]\nkind = "montecarlo"\n[scenario]\ntargets_deg = [[170, 90]]\n'
                    '[scenario.eye]\nlaterality = "left"\n'
                    '[sources]\ntrocar_roll_deg = "default"\n[analysis]\nsamples = 2048\n')
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["check", str(path)]) == 0
    out = capsys.readouterr().out
    after = sorted(p.name for p in tmp_path.iterdir())
    assert before == after  # nothing written
    # defaults filled in, the left eye mirrored (phi 90 -> -90, side 3 -> 9, kappa -5)
    for line in ("targets_deg = [[170, -90]]", "side = 9", "kappa_deg = -5",
                 'laterality = "left"', "radius_mm = 12.1", 'sampler = "random"',
                 "chunk_size = 16384", "compiled shapes: the model for chunks of 2,048",
                 "estimated run time", "valid; nothing was written"):
        assert line in out, line
    assert main(["check", str(tmp_path / "missing.toml")]) == 2
