"""Where a run writes: checked before any work, written atomically, never destructive.

errorlab writes a result folder whole or not at all, and replaces an existing folder
only if it is an errorlab result: its ``summary.json`` lists the files errorlab wrote
there and the folder holds nothing else. It refuses, before computing anything and with
one line that says why and what to do: an empty path, any other non-empty folder (a
result of errorlab 0.1, without that list, included), a file, a symbolic link, the
current folder or any folder above it, the home folder, the filesystem root, a folder
inside an errorlab result, a path too long for the filesystem, an unknown ``~user``, and
a place where it cannot create a folder.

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
from .schema import shown_text

_TMP_PREFIX = ".errorlab-"


def _refuse(label: str, why: str, todo: str) -> InputError:
    return InputError(f"{label}: {why}; {todo}")


def _is_errorlab_summary(path: Path) -> dict | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if isinstance(data, dict) and "errorlab_version" in data and "schema_version" in data:
        return data
    return None


def foreign_entries(folder: Path) -> list[str]:
    """Entries of ``folder`` that errorlab did not write (empty for an errorlab result:
    its summary.json lists every file errorlab wrote there). A folder without such a
    summary has every entry foreign."""
    entries = sorted(p.name for p in folder.iterdir())
    summary = _is_errorlab_summary(folder / "summary.json")
    listed = summary.get("files") if summary is not None else None
    if not isinstance(listed, list):
        return entries
    listed = set(map(str, listed))
    foreign = []
    for root, dirs, files in os.walk(folder):
        rel_root = Path(root).relative_to(folder)
        for d in list(dirs):
            prefix = str(rel_root / d) + "/" if str(rel_root) != "." else d + "/"
            if Path(root, d).is_symlink() or not any(f.startswith(prefix) for f in listed):
                foreign.append(str(rel_root / d))
                dirs.remove(d)
        for f in files:
            rel = rel_root / f
            if Path(root, f).is_symlink() or str(rel) not in listed:
                foreign.append(str(rel))
    return foreign


def _inside_a_result(path: Path) -> Path | None:
    """The errorlab result folder ``path`` lies inside, if any."""
    for parent in path.parents:
        if _is_errorlab_summary(parent / "summary.json") is not None:
            return parent
    return None


NAME_MAX = 200  # bytes of one path component: the temporary names add up to 40 more
PATH_MAX = 3000


def check_out(out: str | os.PathLike, label: str | None = None) -> Path:
    """Check that a run may write its result to ``out``; return the absolute path.

    Raises ``InputError`` (one line: what, why, what to do) for every case the module
    docstring lists; ``label`` names the folder in it (default '--out OUT'). Creates
    nothing (it probes that a folder can be created with a temporary folder it removes
    at once)."""
    text = os.fspath(out)
    label = label or f"--out {shown_text(text)}"
    if not text.strip():
        raise InputError("--out '' is not allowed (allowed: a folder path, e.g. --out "
                         "out/my_study)")
    expanded = os.path.expanduser(text)
    if expanded.startswith("~"):
        raise _refuse(label, f"{shown_text(text.split('/')[0])} is not a known home folder",
                      "give a path without ~, or with the ~ of a user that exists")
    parts = Path(expanded).parts
    if len(expanded.encode()) > PATH_MAX or any(len(p.encode()) > NAME_MAX for p in parts):
        raise _refuse(label, f"is too long (allowed: folder names of at most {NAME_MAX} "
                      f"bytes, paths of at most {PATH_MAX})", "give a shorter path")
    try:
        return _check_out(Path(os.path.abspath(expanded)), label)
    except OSError as exc:
        raise _refuse(label, f"cannot be checked ({exc.strerror})",
                      "give a folder you can write to") from None


def _check_out(path: Path, label: str) -> Path:
    home = Path(os.path.expanduser("~")).resolve()
    real = path.resolve()
    cwd = Path.cwd().resolve()
    if real == Path(real.anchor):
        raise _refuse(label, "is the filesystem root", "give a new folder for the result")
    if real == home:
        raise _refuse(label, "is your home folder", "give a new folder for the result, "
                      "e.g. --out out/my_study")
    if cwd == real or real in cwd.parents:
        raise _refuse(label, "is the current folder or a folder above it",
                      "give a new folder for the result, e.g. --out out/my_study")
    if path.is_symlink():
        raise _refuse(label, "is a symbolic link", "give the folder itself or a new one")
    inside = _inside_a_result(real)
    if inside is not None:
        raise _refuse(label, f"lies inside the errorlab result {inside}",
                      "give a folder outside it")
    if path.exists():
        if not path.is_dir():
            raise _refuse(label, "is an existing file, not a folder",
                          "give a new folder for the result")
        foreign = foreign_entries(path)
        if foreign:
            shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more"
                                              if len(foreign) > 3 else "")
            raise _refuse(label, f"is a folder that holds files errorlab did not write "
                          f"({shown_text(shown)})", "errorlab replaces only its own result "
                          "folders (those whose summary.json lists every file in them); give "
                          "a new or empty folder")
        parent = path.parent
    else:
        parent = path.parent
        while not parent.exists():
            if parent.is_symlink():  # a dangling link
                raise _refuse(label, f"{parent} is a broken symbolic link",
                              "give a folder that can be created")
            parent = parent.parent
        if not parent.is_dir():
            raise _refuse(label, f"cannot create it: {parent} is a file",
                          "give a folder that can be created")
    try:
        probe = tempfile.mkdtemp(prefix=_TMP_PREFIX + "probe.", dir=parent)
        os.rmdir(probe)
    except OSError as exc:
        raise _refuse(label, f"cannot create a folder in {parent} ({exc.strerror})",
                      "give a folder you can write to") from None
    return path


def _make_parents(path: Path, created: list[Path]) -> None:
    """Create the missing parents of ``path``, adding each to ``created`` as it is made
    (so that a failure half-way leaves a list of what to remove)."""
    missing = []
    p = path.parent
    while not p.exists():
        missing.append(p)
        p = p.parent
    for p in reversed(missing):
        p.mkdir()
        created.append(p)


def _readable_by_others(folder: Path) -> None:
    """A temporary folder is 0700; the result gets the permissions of a new folder."""
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(folder, 0o777 & ~umask)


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
        _make_parents(path, state.created)
        state.tmp = Path(tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}new.", dir=path.parent))
        write(state.tmp)
        _readable_by_others(state.tmp)
        if path.exists():
            if foreign_entries(path):  # changed since check_out
                check_out(out)
            old = Path(tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}old.", dir=path.parent))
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


def check_container(out: str | os.PathLike) -> Path:
    """Check the folder ``errorlab reports`` writes its result folders into: not empty,
    not the filesystem root, the home folder or a folder above the current one, and not
    a file. (Each result folder in it is checked by ``check_out``.)"""
    text = os.fspath(out)
    label = f"--out {shown_text(text)}"
    if not text.strip():
        raise InputError("--out '' is not allowed (allowed: a folder path, e.g. --out "
                         "reports)")
    expanded = os.path.expanduser(text)
    if expanded.startswith("~") or len(expanded.encode()) > PATH_MAX or any(
            len(p.encode()) > NAME_MAX for p in Path(expanded).parts):
        raise _refuse(label, "is not a usable path (an unknown ~user, or too long)",
                      "give a folder such as reports")
    try:
        real = Path(os.path.abspath(expanded)).resolve()
        is_file = real.exists() and not real.is_dir()
    except OSError as exc:
        raise _refuse(label, f"cannot be checked ({exc.strerror})",
                      "give a folder you can write to") from None
    home = Path(os.path.expanduser("~")).resolve()
    if real == Path(real.anchor) or real == home or real in Path.cwd().resolve().parents:
        raise _refuse(label, "is the filesystem root, your home folder or a folder above the "
                      "current one", "give a folder for the reports, such as reports")
    if is_file:
        raise _refuse(label, "is an existing file, not a folder", "give a folder")
    return real
