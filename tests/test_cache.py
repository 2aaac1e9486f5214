"""The compilation cache's folder: housekeeping (``errorlab.cache.prune``, ``errorlab
cache``), the no-cache switch and what is refused."""

from __future__ import annotations

import json
import os
from pathlib import Path

import jax
import numpy as np
import pytest


@pytest.fixture()
def cache_folder(tmp_path):
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(tmp_path))
    try:
        yield tmp_path
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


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


@pytest.mark.parametrize("text", ["x", "-1", "nan", "inf", "infinity", "1_0", "\uff11\uff10",
                                  "0x10", "1e999"])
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
    for text, days in ((" 30 ", 30.0), ("+2", 2.0), (".5", 0.5), ("1e1", 10.0), ("-0", None)):
        monkeypatch.setenv("ERRORLAB_CACHE_PRUNE_DAYS", text)
        assert prune_days_setting() == days, text


def test_the_cache_command_lists_prunes_and_refuses_bad_days(filled, monkeypatch, capsys):
    from errorlab.cli import main

    root, a, b, old, recent, foreign = filled
    monkeypatch.setenv("ERRORLAB_CACHE_DIR", str(root))
    assert main(["cache"]) == 0
    out = capsys.readouterr().out
    assert a.name in out and b.name in out
    assert "2 files of other programs or people, left alone" in out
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


@pytest.mark.parametrize("text, off", [("1", True), (" 1 ", True), ("0", False), ("", False)])
def test_the_no_cache_switch(text, off, monkeypatch):
    from errorlab.cache import cache_switched_off

    monkeypatch.setenv("ERRORLAB_NO_CACHE", text)
    assert cache_switched_off() is off


@pytest.mark.parametrize("text", ["true", "yes", "2", "off"])
def test_a_run_with_an_unclear_no_cache_switch_is_refused_before_any_work(
        text, tmp_path, monkeypatch, capsys):
    # "0" used to switch the cache off like "1" (any non-empty value did): now 1 is off,
    # 0 or empty on, and anything else is refused rather than guessed
    from errorlab.cli import main

    monkeypatch.setenv("ERRORLAB_NO_CACHE", text)
    out = tmp_path / "out"
    study = Path(__file__).resolve().parents[1] / "studies" / "paper_validation.toml"
    assert main(["run", str(study), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"ERRORLAB_NO_CACHE = {text!r} is not allowed" in err[0]
    assert "allowed: 1" in err[0] and not out.exists()


def test_the_folder_this_process_uses_is_one_housekeeping_prunes(tmp_path, monkeypatch):
    from errorlab.cache import cache_dir, cache_folders, prune

    monkeypatch.setenv("ERRORLAB_CACHE_DIR", str(tmp_path))
    here = cache_dir()
    stale = _file(here / "jit_f-1-cache", 40)
    assert cache_folders() == [here]
    assert prune(30, now_s=NOW).removed_files == 1 and not stale.exists()


def test_files_reached_through_links_or_in_other_folders_are_never_removed(tmp_path):
    """A user's folders linked in as traced/ or tables/, a link to a user's file, and a
    folder whose name only looks like a cache folder's: left alone by --clear."""
    from errorlab.cache import prune

    user = tmp_path / "user"
    theirs = [_file(user / "tr" / "data.bin", 40), _file(user / "tr" / "data.xla", 40),
              _file(user / "tb" / "arr.npy", 40), _file(user / "thesis.pdf", 40),
              _file(tmp_path / "root" / "jax-2024-backup-deadbeef0000" / "slides-cache", 40)]
    folder = tmp_path / "root" / "jax-0.4.31-x86_64-bbbbbbbbbbbb"
    folder.mkdir(parents=True)
    (folder / "traced").symlink_to(user / "tr")
    (folder / "tables").symlink_to(user / "tb")
    (folder / "thesis-cache").symlink_to(user / "thesis.pdf")
    own = _file(folder / "jit_f-1-cache", 40)
    done = prune(None, tmp_path / "root", now_s=NOW)
    assert done.removed_files == 1 and not own.exists()
    assert all(p.exists() for p in theirs)
    assert (folder / "traced").is_symlink() and (folder / "thesis-cache").is_symlink()


def test_a_file_being_written_is_kept_even_by_clear(tmp_path):
    from errorlab.cache import WRITING_S, prune

    folder = tmp_path / "jax-0.10.2-x86_64-bbbbbbbbbbbb"
    writing = [_file(folder / "traced" / "evaluate-k.bin.123.tmp", 0),
               _file(folder / "tables" / ".normals-scipy1.17.123.tmp.npy", 0)]
    left = _file(folder / "traced" / "evaluate-k.bin.99.tmp", 2 * WRITING_S / DAY)
    done = prune(None, tmp_path, now_s=NOW)
    assert all(p.exists() for p in writing) and not left.exists()
    assert (done.removed_files, done.kept_files) == (1, 2)


def test_prune_refuses_a_negative_or_nan_age(tmp_path):
    from errorlab.cache import prune

    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="older_than_days"):
            prune(bad, tmp_path)


def test_a_mark_dated_ahead_does_not_stop_the_automatic_prune(filled):
    from errorlab.cache import prune_now_and_then

    root, a, b, old, recent, foreign = filled
    (root / ".pruned").touch()
    os.utime(root / ".pruned", (NOW + 30 * DAY, NOW + 30 * DAY))  # a clock set back
    assert prune_now_and_then(30, root, now_s=NOW).removed_files == 6


def test_what_could_not_be_removed_is_counted_as_kept_and_said_once(filled, monkeypatch,
                                                                      capsys):
    from errorlab.cli import main

    root, a, b, old, recent, foreign = filled
    monkeypatch.setenv("ERRORLAB_CACHE_DIR", str(root))
    real_unlink = Path.unlink

    def refuse(self, *args, **kwargs):
        if self.suffix in (".bin", ".xla"):
            raise PermissionError(13, "Permission denied")
        return real_unlink(self, *args, **kwargs)

    monkeypatch.setattr(Path, "unlink", refuse)
    assert main(["cache", "--clear", "--json"]) == 1
    captured = capsys.readouterr()
    report = json.loads(captured.out)
    assert (report["removed_files"], report["kept_files"]) == (5, 4)  # 4 .bin and .xla
    assert len(report["failed"]) == 4 and report["failed"][0][1] == "Permission denied"
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and "could not remove 4 files" in err[0] and "Permission denied" in err[0]


def test_a_cache_root_that_is_a_file_is_one_line_and_clear_ignores_the_prune_age(
        tmp_path, monkeypatch, capsys):
    from errorlab.cli import main

    afile = _file(tmp_path / "afile", 0)
    monkeypatch.setenv("ERRORLAB_CACHE_DIR", str(afile))
    assert main(["cache", "--clear"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ERRORLAB_CACHE_DIR" in err[0] and "is not a folder" in err[0]
    assert afile.read_bytes() == b"x" * 10
    monkeypatch.setenv("ERRORLAB_CACHE_DIR", str(tmp_path / "root"))
    monkeypatch.setenv("ERRORLAB_CACHE_PRUNE_DAYS", "abc")  # not used by --clear
    assert main(["cache", "--clear"]) == 0
    assert main(["cache"]) == 2  # the listing shows the setting: refused


def test_a_run_whose_cache_folder_cannot_be_made_is_one_line(tmp_path, monkeypatch, capsys):
    from errorlab.cli import main

    afile = _file(tmp_path / "afile", 0)
    monkeypatch.setenv("ERRORLAB_CACHE_DIR", str(afile))
    before = jax.config.jax_compilation_cache_dir
    out = tmp_path / "out"
    study = Path(__file__).resolve().parents[1] / "studies" / "paper_validation.toml"
    try:
        assert main(["run", str(study), "--out", str(out), "--quiet"]) == 2
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ERRORLAB_CACHE_DIR" in err[0] and "cannot be made" in err[0]
    assert "--no-cache" in err[0] and not out.exists() and afile.read_bytes() == b"x" * 10


def test_an_unreadable_compiled_program_is_made_again_and_said(tmp_path):
    from errorlab import traced

    afile = _file(tmp_path / "afile", 0)
    with pytest.warns(UserWarning, match="not readable"):
        assert traced._load_executable(afile / "p-k-d.xla") is None  # a file as a folder
    assert traced._load_executable(tmp_path / "missing.xla") is None  # none kept: silent


def test_a_run_s_housekeeping_says_what_it_removed_once(tmp_path, monkeypatch, capsys):
    import time

    from errorlab.cli import _housekeeping

    folder = tmp_path / "jax-0.10.2-x86_64-bbbbbbbbbbbb"
    now = time.time()  # _housekeeping prunes against the clock
    stale, used = folder / "jit_f-1-cache", folder / "jit_g-2-cache"
    for path, age_days in ((stale, 40), (used, 1)):
        _file(path, 0)
        os.utime(path, (now - age_days * DAY, now - age_days * DAY))
    monkeypatch.setenv("ERRORLAB_CACHE_DIR", str(tmp_path))
    _housekeeping(30.0)
    _housekeeping(30.0)  # within the day: nothing more, nothing said
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert "removed 1 file (10 B) that no run used for 30 days" in err[0]
    assert not stale.exists() and used.exists()
    _housekeeping(None)  # off
    assert capsys.readouterr().err == ""


def test_a_kept_result_is_marked_used_listed_and_pruned_when_unused(tmp_path, monkeypatch,
                                                                    capsys):
    """Results kept by ``traced.cached(keep_results=True)`` (``traced/*.out``) are the
    cache's own files: reading one back marks it used, ``errorlab cache`` lists them as a
    part of their own, and housekeeping removes one that no run used for the days."""
    from errorlab import traced
    from errorlab.cache import prune
    from errorlab.cli import main

    folder = tmp_path / "jax-0.10.2-x86_64-bbbbbbbbbbbb"
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(folder))
    try:
        x = np.arange(3.0)
        traced.cached(lambda v: 3.0 * v, "kept_triple", keep_results=True)(x)
        (kept,) = (folder / "traced").glob("kept_triple-*.out")
        os.utime(kept, (1_000_000.0, 1_000_000.0))
        again = traced.cached(lambda v: 3.0 * v, "kept_triple", keep_results=True)(x)
        np.testing.assert_array_equal(np.asarray(again), 3.0 * x)
        assert kept.stat().st_mtime > 1_700_000_000  # read back: marked used
    finally:
        jax.config.update("jax_compilation_cache_dir", before)
    monkeypatch.setenv("ERRORLAB_CACHE_DIR", str(tmp_path))
    assert main(["cache"]) == 0
    assert "results kept (errorlab.traced)" in capsys.readouterr().out
    for path in (folder / "traced").iterdir():
        os.utime(path, (1_000_000.0, 1_000_000.0))
    prune(30, tmp_path)
    assert not kept.exists()
