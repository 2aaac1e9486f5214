"""errorlab.summarydiff: two result folders' summaries, value by value."""

import json

import pytest

from errorlab.summarydiff import compare, main


def test_differences_are_found_and_placed():
    old = {"command": "errorlab run a", "outputs": {"tip": {"mean": 0.5, "sd": 0.25},
                                                    "n": 100, "flag": True},
           "rows": [1.0, 2.0, 3.0], "note": "x", "zero": 1e-17, "gone": 1}
    new = {"command": "errorlab run b", "outputs": {"tip": {"mean": 0.5000005, "sd": 0.25},
                                                    "n": 100, "flag": False},
           "rows": [1.0, 2.0], "note": "y", "zero": -2e-17, "added": 2}
    d = compare(old, new)
    # tip.mean: |0.5 - 0.5000005| / 0.5000005
    rel, path, a, b = d.largest_relative
    assert path == "outputs.tip.mean" and (a, b) == (0.5, 0.5000005)
    assert rel == pytest.approx(5e-7 / 0.5000005, rel=1e-9)
    assert d.largest_small == (pytest.approx(3e-17), "zero")
    assert sorted(d.other) == ["added: only in the new", "gone: only in the old",
                               "note: 'x' against 'y'", "outputs.flag: True against False",
                               "rows: 3 items against 2"]
    assert d.compared == 4  # tip.mean, tip.sd, n, zero: a flag is not a number, and
    # lists of other lengths are not compared item by item
    assert not any("command" in t for t in d.other)  # provenance left out


def test_equal_summaries_differ_nowhere():
    s = {"a": [0.1, float("nan"), {"b": -3}], "c": "text", "d": None}
    d = compare(s, json.loads(json.dumps(s)))
    assert (d.largest_relative, d.largest_small, d.other) == (None, None, [])
    assert d.compared == 3


def test_the_floor_decides_what_is_compared_absolutely():
    d = compare({"x": 1e-6}, {"x": 2e-6}, floor=1e-5)
    assert d.relative == [] and d.largest_small == (pytest.approx(1e-6), "x")
    d = compare({"x": 1e-6}, {"x": 2e-6}, floor=1e-9)
    assert d.largest_relative[0] == pytest.approx(0.5)


def test_the_command_line(tmp_path, capsys):
    for folder, mean in (("old", 0.5), ("new", 0.75)):
        (tmp_path / folder / "s").mkdir(parents=True)
        (tmp_path / folder / "s" / "summary.json").write_text(json.dumps({"m": mean}))
    (tmp_path / "old" / "only_old").mkdir()
    (tmp_path / "old" / "only_old" / "summary.json").write_text("{}")
    assert main([str(tmp_path / "old"), str(tmp_path / "new")]) == 0
    out = capsys.readouterr().out
    assert "s: 1 numbers compared" in out and "0.33 at m (0.5 against 0.75)" in out
    assert "only_old" not in out  # not in both: left out unless named
    assert main([str(tmp_path / "old"), str(tmp_path / "new"), "only_old"]) == 2
    assert "new/only_old/summary.json: no such file" in capsys.readouterr().err
    assert main([str(tmp_path / "old"), str(tmp_path / "nowhere")]) == 2
    assert "nowhere: no such folder" in capsys.readouterr().err
