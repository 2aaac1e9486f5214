"""JAX's persistent compilation cache, on by default for the command line.

A study's wall time is mostly tracing and XLA compilation, repeated on every run; with
the cache, a second run of the same study (or of any study with the same compiled
shapes) loads the compiled programs from disk. The cache lives in the user's cache
folder, one folder per JAX version and CPU type (compiled CPU code is specific to the
instruction set it was built for):

    $ERRORLAB_CACHE_DIR, or $XDG_CACHE_HOME/errorlab, or ~/.cache/errorlab
        /jax-<version>-<machine>-<CPU features hash>/

``errorlab ... --no-cache`` or ``ERRORLAB_NO_CACHE=1`` runs without it (0, empty or unset:
with it). The cache is trusted code: do not point it at a folder others can write to
(JAX's documentation).

Housekeeping: every program's key holds the code and versions it was made from, so a new
errorlab, JAX or study leaves programs no run will load again. After ``errorlab run``
and ``errorlab reports``, at most once a day, the files that no run used for 30 days
($ERRORLAB_CACHE_PRUNE_DAYS; 0: never) are removed (``prune_now_and_then``);
``errorlab cache`` shows the folders and prunes or clears them by hand. Only JAX's and
errorlab's own files are removed (``OWN_FILES``), never anything else in the folder.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fnmatch
import hashlib
import math
import os
import platform
import re
import stat
import time
from pathlib import Path

from .schema import parse_decimal


def _cpu_signature() -> str:
    """The CPU's model name and feature flags (Linux), hashed: compiled code for one
    instruction set must not be loaded on another."""
    text = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key = line.split(":", 1)[0].strip()
                if key in ("model name", "flags", "Features", "CPU part"):
                    text += line
                if key == "flags" or key == "Features":
                    break
    except OSError:
        pass
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def cache_root() -> Path:
    """The folder that holds errorlab's caches (not yet specific to a JAX version)."""
    env = os.environ.get("ERRORLAB_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "errorlab"


def cache_dir() -> Path:
    """The compilation cache of this JAX version on this CPU type."""
    import jax

    return cache_root() / f"jax-{jax.__version__}-{platform.machine()}-{_cpu_signature()}"


NO_CACHE_ENV = "ERRORLAB_NO_CACHE"


def cache_switched_off() -> bool:
    """Whether $ERRORLAB_NO_CACHE asks to run without the cache: 1 yes; 0, empty or unset
    no; anything else refused in one line (a "0" or "false" silently read as "off" would
    make every run compile from scratch)."""
    from .errors import InputError

    text = os.environ.get(NO_CACHE_ENV, "").strip()
    if text in ("", "0"):
        return False
    if text == "1":
        return True
    raise InputError(f"environment variable {NO_CACHE_ENV} = {text!r} is not allowed "
                     "(allowed: 1 to run without the compilation cache; 0, empty or unset "
                     "to use it)")


def enable_compilation_cache(enabled: bool = True) -> Path | None:
    """Switch JAX's persistent compilation cache on (every compiled program, however
    small or quick to compile, is cached); return its folder, or None when disabled
    (``enabled`` False or $ERRORLAB_NO_CACHE 1). Call before the first compilation."""
    if not enabled or cache_switched_off():
        return None
    import jax

    from .errors import InputError

    path = cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)  # here, not in the middle of a study
    except OSError as error:
        where = (f"ERRORLAB_CACHE_DIR = {os.environ['ERRORLAB_CACHE_DIR']!r}"
                 if os.environ.get("ERRORLAB_CACHE_DIR") else f"the cache folder {path}")
        raise InputError(f"{where}: {path} cannot be made ({error.strerror}; allowed: a "
                         "folder this user can create, or --no-cache / ERRORLAB_NO_CACHE=1 "
                         "to run without the cache)") from None
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return path


# --- housekeeping: what no run has used for a while is removed -------------------------

# What JAX and errorlab write into a cache folder (named as ``cache_dir`` names it): JAX's
# compiled programs (KEY-cache; KEY-atime where JAX's own size limit is on) in the folder
# itself, errorlab's traced programs, their compiled code and the results it keeps in
# traced/ (``errorlab.traced``; NAME.PID[.THREAD].tmp while one is written), and the
# tables in tables/ that errorlab wrote until 2026-12-25 (the linearisation's normal
# points, shipped as data since: ``propagate.linear.GAUSS3_FILE``), removed in turn.
# Housekeeping removes these and nothing else: not a file reached through a link, not a
# file in a linked traced/ or tables/.
OWN_FILES = {"": ("*-cache", "*-atime"), "traced": ("*.bin", "*.xla", "*.out", "*.tmp"),
             "tables": ("*.npy",)}
PRUNE_ENV = "ERRORLAB_CACHE_PRUNE_DAYS"
PRUNE_DAYS = 30  # default: what no run used for a month
WRITING_S = 3600.0  # a temporary file younger than this is being written: never removed
_PRUNED_MARK = ".pruned"  # in the root: when housekeeping last ran (its mtime)
_DAY_S = 86400.0
# the name ``cache_dir`` gives a folder: jax-<x.y.z...>-<machine>-<12 hex digits>
_FOLDER_NAME = re.compile(r"jax-[0-9]+\.[0-9]+\.[0-9]+[0-9A-Za-z.+]*-[0-9A-Za-z_]+-[0-9a-f]{12}")


@dataclasses.dataclass(frozen=True)
class CacheFile:
    """One file of a cache folder: its path, size and last use (seconds since the epoch:
    the later of its access and modification times; ``errorlab.traced`` marks the
    programs it loads, and a read updates the access time of JAX's entries, to within a
    day on a filesystem mounted ``relatime``, Linux's default)."""

    path: Path
    size_bytes: int
    last_used_s: float
    modified_s: float

    @property
    def temporary(self) -> bool:
        """A file being written (renamed into place once whole)."""
        return self.path.name.startswith(".") or self.path.suffix == ".tmp"


def cache_folders(root: Path | None = None) -> list[Path]:
    """The compilation cache folders (one per JAX version and CPU type, named as
    ``cache_dir`` names them) under ``root``; not one reached through a link."""
    root = cache_root() if root is None else Path(root)
    try:
        return sorted(p for p in root.glob("jax-*") if _FOLDER_NAME.fullmatch(p.name)
                      and p.is_dir() and not p.is_symlink())
    except OSError:
        return []


def cache_files(folder: Path) -> list[CacheFile]:
    """JAX's and errorlab's files in one cache folder (``OWN_FILES``): regular files, in
    the folder or in its traced/ and tables/ where these are folders, not links."""
    found = []
    for sub, patterns in OWN_FILES.items():
        where = folder / sub if sub else folder
        try:
            if where.is_symlink() or not where.is_dir():
                continue
            entries = list(os.scandir(where))
        except OSError:
            continue
        for entry in entries:
            if not any(fnmatch.fnmatchcase(entry.name, p) for p in patterns):
                continue
            try:
                st = entry.stat(follow_symlinks=False)
            except OSError:  # removed meanwhile (another process)
                continue
            if stat.S_ISREG(st.st_mode):
                found.append(CacheFile(Path(entry.path), st.st_size,
                                       max(st.st_atime, st.st_mtime), st.st_mtime))
    return found


@dataclasses.dataclass
class Pruned:
    """What ``prune`` removed and kept, in files and bytes; ``failed``: the files that
    could not be removed, with the reason ((path, reason), kept on disk)."""

    removed_files: int = 0
    removed_bytes: int = 0
    kept_files: int = 0
    kept_bytes: int = 0
    failed: list = dataclasses.field(default_factory=list)


def parse_days(text: str) -> float | None:
    """A number of days >= 0 (finite) from ``text``, or None where it is not one: the
    one reading of an age that ``errorlab cache --prune`` and $ERRORLAB_CACHE_PRUNE_DAYS
    share."""
    days = parse_decimal(text)
    return days + 0.0 if days is not None and _is_days(days) else None  # + 0.0: -0 is 0


def _is_days(days: float) -> bool:
    return days >= 0 and math.isfinite(days)


def prune(older_than_days: float | None, root: Path | None = None,
          now_s: float | None = None) -> Pruned:
    """Remove from every cache folder under ``root`` the files of ``OWN_FILES`` last used
    more than ``older_than_days`` (>= 0) days before ``now_s`` (None: all of them, but a
    temporary file still being written), and a cache folder, or its traced/ or tables/,
    left empty. Nothing else is touched: a folder that holds other files stays, with
    them."""
    if older_than_days is not None and not _is_days(older_than_days):
        raise ValueError(f"older_than_days = {older_than_days!r} (allowed: a number >= 0, "
                         "or None for all)")
    now_s = time.time() if now_s is None else now_s
    result = Pruned()
    for folder in cache_folders(root):
        for f in cache_files(folder):
            writing = f.temporary and now_s - f.modified_s < WRITING_S
            if writing or (older_than_days is not None
                           and now_s - f.last_used_s <= older_than_days * _DAY_S):
                result.kept_files += 1
                result.kept_bytes += f.size_bytes
                continue
            try:
                f.path.unlink()
            except FileNotFoundError:
                continue
            except OSError as error:
                result.failed.append((f.path, error.strerror or type(error).__name__))
                result.kept_files += 1
                result.kept_bytes += f.size_bytes
                continue
            result.removed_files += 1
            result.removed_bytes += f.size_bytes
        for empty in (folder / "traced", folder / "tables", folder):
            if not empty.is_symlink():
                with contextlib.suppress(OSError):  # not empty (kept files, others' files)
                    empty.rmdir()
    return result


def prune_days_setting() -> float | None:
    """The automatic housekeeping's age in days ($ERRORLAB_CACHE_PRUNE_DAYS, default 30;
    empty: the default), or None where it is off (0)."""
    from .errors import InputError

    text = os.environ.get(PRUNE_ENV)
    if not text:
        return float(PRUNE_DAYS)
    days = parse_days(text)
    if days is None:
        raise InputError(f"environment variable {PRUNE_ENV} = {text!r} is not allowed "
                         "(allowed: a number of days >= 0; 0 switches the automatic "
                         "removal of unused compiled programs off)")
    return days or None


def prune_now_and_then(days: float | None, root: Path | None = None,
                       now_s: float | None = None) -> Pruned | None:
    """``prune(days)`` at most once a day (the root's ``.pruned`` mark), after a command
    that used the cache (``errorlab run``, ``reports``); None where it did not run
    (``days`` None: off, or pruned less than a day ago). A mark dated ahead of ``now_s``
    (a clock set back) does not stop it."""
    if days is None:
        return None
    root = cache_root() if root is None else Path(root)
    now_s = time.time() if now_s is None else now_s
    mark = root / _PRUNED_MARK
    try:
        if 0 <= now_s - mark.stat().st_mtime < _DAY_S:
            return None
    except OSError:  # never pruned here
        pass
    if not root.is_dir():
        return None
    done = prune(days, root, now_s)
    with contextlib.suppress(OSError):  # a read-only root: tried again next time
        mark.touch()
        os.utime(mark, (now_s, now_s))
    return done
