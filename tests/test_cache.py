"""Tables kept in the cache folder (``errorlab.cache.stored_table``): read back bit for
bit, computed again when the file is damaged or the cache is off."""

from __future__ import annotations

import os
from pathlib import Path

import jax
import numpy as np
import pytest

from errorlab.cache import stored_table
from errorlab.propagate import linear


@pytest.fixture()
def cache_folder(tmp_path):
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(tmp_path))
    try:
        yield tmp_path
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def _counting(table):
    calls = []

    def compute():
        calls.append(1)
        return table.copy()

    return compute, calls


def test_a_table_is_computed_once_and_read_back_bit_for_bit(cache_folder):
    table = np.random.default_rng(1).standard_normal((50, 3))
    compute, calls = _counting(table)
    first = stored_table("t", compute, (50, 3))
    second = stored_table("t", compute, (50, 3))
    assert len(calls) == 1
    assert first.tobytes() == table.tobytes() == second.tobytes()
    assert len(list((cache_folder / "tables").glob("t-scipy*.npy"))) == 1


@pytest.mark.parametrize("damage", [b"not a table", b""])
def test_a_damaged_or_foreign_file_is_computed_again(cache_folder, damage):
    table = np.arange(12.0).reshape(4, 3)
    compute, calls = _counting(table)
    stored_table("t", compute, (4, 3))
    path, = (cache_folder / "tables").glob("t-*.npy")
    path.write_bytes(damage)
    assert stored_table("t", compute, (4, 3)).tobytes() == table.tobytes()
    assert len(calls) == 2
    np.save(path, np.zeros((5, 3)))  # a table of another shape
    assert stored_table("t", compute, (4, 3)).tobytes() == table.tobytes()
    assert len(calls) == 3 and np.load(path).shape == (4, 3)


def test_without_a_cache_the_table_is_computed_each_time(cache_folder):
    jax.config.update("jax_compilation_cache_dir", None)
    compute, calls = _counting(np.ones((2, 3)))
    stored_table("t", compute, (2, 3))
    stored_table("t", compute, (2, 3))
    assert len(calls) == 2


def test_the_linearisation_points_are_the_scrambled_sobol_normals(cache_folder):
    from scipy.stats import norm, qmc

    u = qmc.Sobol(3, scramble=True, rng=np.random.default_rng(0)).random_base2(8)
    expected = norm.ppf(np.clip(u, 1e-15, 1 - 1e-15))
    assert linear._gauss3(8).tobytes() == expected.tobytes()  # computed
    assert linear._gauss3(8).tobytes() == expected.tobytes()  # read back
    assert np.allclose(expected.mean(axis=0), 0.0, atol=0.05)


# --- housekeeping (errorlab.cache.prune, errorlab cache) ---------------------------------

DAY = 86400.0
NOW = 1_800_000_000.0  # a fixed "now" (2027-01-15): the ages below are relative to it


def _file(path, days_unused, size=10):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"x" * size)
    t = NOW - days_unused * DAY
    os.utime(path, (t, t))
    return path


@pytest.fixture()
def filled(tmp_path):
    """A cache root with two JAX/CPU folders: old and recent entries of every kind, and
    files that are not the cache's (left alone whatever their age)."""
    a, b = tmp_path / "jax-0.9.0-x86_64-aaaaaaaaaaaa", tmp_path / "jax-0.10.2-x86_64-bbbbbbbbbbbb"
    old = [_file(a / "jit_f-1-cache", 40), _file(a / "jit_f-1-atime", 40, 8),
           _file(a / "traced" / "evaluate-k.bin", 31), _file(a / "traced" / "evaluate-k-d.xla", 45),
           _file(a / "tables" / "normals-scipy1.17.npy", 90, 100),
           _file(b / "jit_g-2-cache", 30.5, 20)]
    recent = [_file(b / "jit_h-3-cache", 1), _file(b / "traced" / "draws-k.bin", 29.9),
              _file(b / "traced" / "draws-k-d.xla", 0)]
    foreign = [_file(tmp_path / "notes.txt", 400), _file(b / "mine.txt", 400),
               _file(b / "traced" / "keep.json", 400),
               # not a cache folder's name: left alone, whatever it holds
               _file(tmp_path / "jax-notes" / "draft-cache", 400)]
    return tmp_path, a, b, old, recent, foreign


def test_prune_removes_what_no_run_used_for_the_days_and_nothing_else(filled):
    from errorlab.cache import prune

    root, a, b, old, recent, foreign = filled
    done = prune(30, root, now_s=NOW)
    assert [p for p in old if p.exists()] == []
    assert all(p.exists() for p in recent + foreign)
    assert (done.removed_files, done.removed_bytes) == (6, 10 + 8 + 10 + 10 + 100 + 20)
    assert (done.kept_files, done.kept_bytes) == (3, 30) and done.failed == []
    # the old JAX version's folder was left empty: removed; the other keeps its files
    assert not a.exists() and b.is_dir()


def test_clear_removes_every_program_and_keeps_a_folder_with_other_files(filled):
    from errorlab.cache import cache_files, prune

    root, a, b, old, recent, foreign = filled
    done = prune(None, root, now_s=NOW)
    assert done.removed_files == 9 and done.kept_files == 0
    assert all(p.exists() for p in foreign)
    assert not a.exists() and cache_files(b) == []


def test_the_automatic_prune_runs_at_most_once_a_day(filled, monkeypatch):
    from errorlab.cache import prune_now_and_then

    root, a, b, old, recent, foreign = filled
    assert prune_now_and_then(None, root, now_s=NOW) is None  # off
    assert old[0].exists()
    first = prune_now_and_then(30, root, now_s=NOW)
    assert first.removed_files == 6
    stale = _file(b / "jit_z-9-cache", 60)
    assert prune_now_and_then(30, root, now_s=NOW + 0.5 * DAY) is None  # within a day
    assert stale.exists()
    # a day later: the stale entry, and the one 29.9 days unused before (31 days now)
    assert prune_now_and_then(30, root, now_s=NOW + 1.1 * DAY).removed_files == 2
    assert not stale.exists() and not recent[1].exists() and recent[0].exists()


@pytest.mark.parametrize("text", ["x", "-1", "nan", "inf"])
def test_a_bad_prune_age_is_one_line(text, monkeypatch):
    from errorlab.cache import prune_days_setting
    from errorlab.errors import InputError

    monkeypatch.setenv("ERRORLAB_CACHE_PRUNE_DAYS", text)
    with pytest.raises(InputError, match="ERRORLAB_CACHE_PRUNE_DAYS"):
        prune_days_setting()


def test_prune_age_setting(monkeypatch):
    from errorlab.cache import PRUNE_DAYS, prune_days_setting

    monkeypatch.delenv("ERRORLAB_CACHE_PRUNE_DAYS", raising=False)
    assert prune_days_setting() == PRUNE_DAYS
    monkeypatch.setenv("ERRORLAB_CACHE_PRUNE_DAYS", "0")
    assert prune_days_setting() is None
    monkeypatch.setenv("ERRORLAB_CACHE_PRUNE_DAYS", "7.5")
    assert prune_days_setting() == 7.5


def test_the_cache_command_lists_prunes_and_refuses_bad_days(filled, monkeypatch, capsys):
    from errorlab.cli import main

    root, a, b, old, recent, foreign = filled
    monkeypatch.setenv("ERRORLAB_CACHE_DIR", str(root))
    assert main(["cache"]) == 0
    out = capsys.readouterr().out
    assert a.name in out and b.name in out and "2 other files, left alone" in out
    with pytest.raises(SystemExit) as exit_:
        main(["cache", "--prune", "-3"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--prune" in err
    assert all(p.exists() for p in old)  # nothing removed by a refused command
    assert main(["cache", "--clear"]) == 0
    assert "removed every compiled and traced program: 9 files" in capsys.readouterr().out
    assert all(p.exists() for p in foreign)


def test_a_loaded_traced_program_is_marked_used(cache_folder):
    from errorlab import traced

    def double(x):
        return 2.0 * x

    x = np.arange(3.0)
    np.testing.assert_array_equal(traced.cached(double, "marked_double")(x), 2 * x)
    kept = sorted((cache_folder / "traced").glob("marked_double-*"))
    assert {p.suffix for p in kept} == {".bin", ".xla"}
    for p in kept:
        os.utime(p, (1_000_000.0, 1_000_000.0))  # 1970: unused since
    # a fresh wrapper (as in a new process) loads the kept program and marks it
    np.testing.assert_array_equal(traced.cached(double, "marked_double")(x), 2 * x)
    assert all(p.stat().st_mtime > 1_700_000_000 for p in kept)


def test_a_run_with_a_bad_prune_age_is_refused_before_any_work(tmp_path, monkeypatch, capsys):
    from errorlab.cli import main

    monkeypatch.setenv("ERRORLAB_CACHE_PRUNE_DAYS", "soon")
    out = tmp_path / "out"
    study = Path(__file__).resolve().parents[1] / "studies" / "paper_validation.toml"
    assert main(["run", str(study), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ERRORLAB_CACHE_PRUNE_DAYS = 'soon'" in err[0]
    assert not out.exists()


def test_the_folder_this_process_uses_is_one_housekeeping_prunes(tmp_path, monkeypatch):
    from errorlab.cache import cache_dir, cache_folders, prune

    monkeypatch.setenv("ERRORLAB_CACHE_DIR", str(tmp_path))
    here = cache_dir()
    stale = _file(here / "jit_f-1-cache", 40)
    assert cache_folders() == [here]
    assert prune(30, now_s=NOW).removed_files == 1 and not stale.exists()
