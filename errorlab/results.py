"""Where a run writes: checked before any work, written atomically, never destructive.

errorlab writes a result folder whole or not at all, and replaces an existing folder
only if it is an errorlab result: it holds errorlab's ``summary.json`` and nothing
errorlab does not write there (the files that summary lists, or, for results written
before the list existed, the names errorlab writes: ``RESULT_FILES`` and figures).
It refuses, before computing anything and with one line that says why and what to do:
an empty path, any other non-empty folder, a file, a symbolic link, the current folder
or any folder above it, the home folder, the filesystem root, and a place where it
cannot create a folder.

Writing (``write_result``): the result is written into a hidden temporary folder
beside the target; an existing result is moved aside, the new one renamed into place,
and the old one deleted. Whatever fails or is interrupted (Ctrl-C, SIGTERM, a full
disk), the temporary folder, any parent folders created for the run and the moved-aside
result are put back as they were.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

from .errors import InputError

RESULT_FILES = {"summary.json", "study.toml", "index.html", "index.md", "map.html"}
RESULT_SUFFIXES = {".csv", ".parquet"}
FIGURE_SUFFIXES = {".png", ".pdf", ".svg"}
_TMP_PREFIX = ".errorlab-"


def _refuse(out: str, why: str, todo: str) -> InputError:
    return InputError(f"--out {out}: {why}; {todo}")


def _is_errorlab_summary(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if isinstance(data, dict) and "errorlab_version" in data and "schema_version" in data:
        return data
    return None


def foreign_entries(folder: Path) -> list[str]:
    """Entries of ``folder`` that errorlab did not write (empty for an errorlab result).
    A folder without errorlab's summary.json has every entry foreign."""
    entries = sorted(p.name for p in folder.iterdir())
    summary = _is_errorlab_summary(folder / "summary.json")
    if summary is None:
        return entries
    listed = summary.get("files")
    foreign = []
    for root, dirs, files in os.walk(folder):
        rel_root = Path(root).relative_to(folder)
        for d in dirs:
            rel = rel_root / d
            if Path(root, d).is_symlink() or not (rel == Path("figures")):
                foreign.append(str(rel))
        dirs[:] = [d for d in dirs if (rel_root / d) == Path("figures")
                   and not Path(root, d).is_symlink()]
        for f in files:
            rel = rel_root / f
            if Path(root, f).is_symlink():
                foreign.append(str(rel))
            elif isinstance(listed, list):
                if str(rel) not in listed:
                    foreign.append(str(rel))
            elif not _written_by_errorlab(rel):
                foreign.append(str(rel))
    return foreign


def _written_by_errorlab(rel: Path) -> bool:
    if rel.parent == Path("."):
        return rel.name in RESULT_FILES or rel.suffix in RESULT_SUFFIXES
    return rel.parent == Path("figures") and rel.suffix in FIGURE_SUFFIXES


def check_out(out: str | os.PathLike) -> Path:
    """Check that a run may write its result to ``out``; return the absolute path.

    Raises ``InputError`` (one line: what, why, what to do) for every case the module
    docstring lists. Creates nothing (it probes that a folder can be created with a
    temporary folder it removes at once)."""
    text = os.fspath(out)
    if not text.strip():
        raise InputError("--out '' is not allowed (allowed: a folder path, e.g. --out "
                         "out/my_study)")
    path = Path(os.path.abspath(os.path.expanduser(text)))
    home = Path(os.path.expanduser("~")).resolve()
    real = path.resolve()
    cwd = Path.cwd().resolve()
    if real == Path(real.anchor):
        raise _refuse(text, "is the filesystem root", "give a new folder for the result")
    if real == home:
        raise _refuse(text, "is your home folder", "give a new folder for the result, "
                      "e.g. --out out/my_study")
    if cwd == real or real in cwd.parents:
        raise _refuse(text, "is the current folder or a folder above it",
                      "give a new folder for the result, e.g. --out out/my_study")
    if path.is_symlink():
        raise _refuse(text, "is a symbolic link", "give the folder itself or a new one")
    if path.exists():
        if not path.is_dir():
            raise _refuse(text, "is an existing file, not a folder",
                          "give a new folder for the result")
        foreign = foreign_entries(path)
        if foreign:
            shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more"
                                              if len(foreign) > 3 else "")
            raise _refuse(text, f"is a folder that holds files errorlab did not write "
                          f"({shown})", "errorlab replaces only its own result folders; "
                          "give a new or empty folder")
        parent = path.parent
    else:
        parent = path.parent
        while not parent.exists():
            if parent.is_symlink():  # a dangling link
                raise _refuse(text, f"{parent} is a broken symbolic link",
                              "give a folder that can be created")
            parent = parent.parent
        if not parent.is_dir():
            raise _refuse(text, f"cannot create it: {parent} is a file",
                          "give a folder that can be created")
    try:
        probe = tempfile.mkdtemp(prefix=_TMP_PREFIX + "probe.", dir=parent)
        os.rmdir(probe)
    except OSError as exc:
        raise _refuse(text, f"cannot create a folder in {parent} ({exc.strerror})",
                      "give a folder you can write to") from None
    return path


def _make_parents(path: Path) -> list[Path]:
    """Create the missing parents of ``path``; return the created ones, deepest last."""
    missing = []
    p = path.parent
    while not p.exists():
        missing.append(p)
        p = p.parent
    created = []
    for p in reversed(missing):
        p.mkdir()
        created.append(p)
    return created


class _Write:
    """The state of one result being written, kept so that an interrupt at any point can
    put everything back (``abort_writes``)."""

    def __init__(self, path: Path):
        self.path = path
        self.created: list[Path] = []
        self.tmp: Path | None = None
        self.old: Path | None = None

    def undo(self) -> None:
        if self.tmp is not None:
            shutil.rmtree(self.tmp, ignore_errors=True)
            self.tmp = None
        if self.old is not None:
            if not self.path.exists():
                os.replace(self.old, self.path)
            else:
                shutil.rmtree(self.old, ignore_errors=True)
            self.old = None
        for p in reversed(self.created):
            try:
                p.rmdir()
            except OSError:
                pass
        self.created = []


_IN_PROGRESS: list[_Write] = []


def abort_writes() -> None:
    """Undo every result being written (the command line's SIGTERM and SIGINT handler
    calls this, then exits: an exception raised from a signal handler can be swallowed
    where it lands, e.g. in a garbage-collector callback of XLA's)."""
    while _IN_PROGRESS:
        _IN_PROGRESS.pop().undo()


def write_result(out: str | os.PathLike, write: Callable[[Path], object]) -> Path:
    """Write a result folder atomically: ``write(tmp)`` fills a temporary folder; then
    ``tmp`` replaces ``out``.

    ``out`` is checked again (``check_out``) first: the world may have changed while the
    study ran. On any failure or interruption nothing is left behind."""
    path = check_out(out)
    state = _Write(path)
    _IN_PROGRESS.append(state)
    try:
        state.created = _make_parents(path)
        state.tmp = Path(tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}new.{path.name}.",
                                          dir=path.parent))
        write(state.tmp)
        if path.exists():
            if foreign_entries(path):  # changed since check_out
                check_out(out)
            old = Path(tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}old.{path.name}.",
                                        dir=path.parent))
            state.old = old
            os.replace(path, old)
        os.replace(state.tmp, path)
        state.tmp = None
        state.created = []  # they hold the result now
        if state.old is not None:
            shutil.rmtree(state.old, ignore_errors=True)
            state.old = None
    except BaseException:
        state.undo()
        raise
    finally:
        if state in _IN_PROGRESS:
            _IN_PROGRESS.remove(state)
    return path


def listing(folder: Path) -> list[str]:
    """Relative paths of every file under ``folder`` (what summary.json's ``files`` lists)."""
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


def jsonable(x):
    """Typed results -> JSON values, once, when summary.json is written: NamedTuples and
    dataclasses become objects (their fields in order), arrays lists, non-finite numbers
    null, dictionary keys strings."""
    import dataclasses

    import numpy as np

    if hasattr(x, "_asdict"):  # NamedTuple
        return {k: jsonable(v) for k, v in x._asdict().items()}
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray) or hasattr(x, "__jax_array__") or \
            type(x).__name__ == "ArrayImpl":
        return jsonable(np.asarray(x).tolist())
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating | float):
        x = float(x)
        return x if np.isfinite(x) else None
    return x
