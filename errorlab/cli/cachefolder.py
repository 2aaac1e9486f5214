"""``errorlab cache [--prune DAYS | --clear] [--json]``: where the compilation cache is,
how large, and its housekeeping (``errorlab.cache``): what no run used for DAYS days, or
everything, removed. Only JAX's and errorlab's own files are removed (``OWN_FILES``);
anything else in the folder stays and is counted."""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

from ..schema import shown_text

_PARTS = (  # (label, which files): the parts of a cache folder, as the listing names them
    ("JAX's compiled programs", lambda p: p.parent.name not in ("traced", "tables")),
    ("traced programs (errorlab.traced)", lambda p: p.suffix in (".bin", ".tmp")),
    ("their compiled code", lambda p: p.suffix == ".xla"),
    ("results kept (errorlab.traced)", lambda p: p.suffix == ".out"),
    ("tables", lambda p: p.parent.name == "tables"),
)


def days(text: str) -> float:
    """An argparse type: a number of days >= 0 (``errorlab.cache.parse_days``)."""
    from ..cache import parse_days

    value = parse_days(text)
    if value is None:
        raise argparse.ArgumentTypeError(f"invalid number of days: {text!r} (allowed: a "
                                         "number >= 0)")
    return value


def size_text(n: int) -> str:
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"


def files_text(n: int) -> str:
    return f"{n} file{'s' * (n != 1)}"


def days_text(d: float) -> str:
    d += 0.0  # -0 is 0
    return f"{d:g} day{'s' * (d != 1)}"


def _when(seconds: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime(seconds))


def _others(folder: Path, own: set) -> int:
    """Files in ``folder`` that are neither JAX's nor errorlab's (left alone)."""
    count = 0
    for dirpath, _, names in os.walk(folder):
        count += sum(1 for n in names if Path(dirpath, n) not in own)
    return count


def describe(root: Path) -> dict:
    from ..cache import cache_dir, cache_files, cache_folders

    here = cache_dir()
    folders = []
    for folder in cache_folders(root):
        files = cache_files(folder)
        parts = {label: {"files": sum(1 for f in files if test(f.path)),
                         "bytes": sum(f.size_bytes for f in files if test(f.path))}
                 for label, test in _PARTS}
        folders.append({
            "folder": str(folder), "this_jax_and_cpu": folder == here,
            "files": len(files), "bytes": sum(f.size_bytes for f in files),
            "last_used": _when(max(f.last_used_s for f in files)) if files else None,
            "parts": parts, "other_files": _others(folder, {f.path for f in files})})
    return {"root": str(root), "folders": folders}


def _checked_root() -> Path:
    """The cache root, absolute; refused (exit 2) where it names something not a folder."""
    from ..cache import cache_root
    from ..errors import InputError

    root = cache_root().absolute()
    if root.exists() and not root.is_dir():
        where = "ERRORLAB_CACHE_DIR" if os.environ.get("ERRORLAB_CACHE_DIR") else \
            "the cache folder"
        raise InputError(f"{where} = {shown_text(str(root))!r} is not a folder (allowed: "
                         "a folder, or a path where one can be made)")
    return root


def cmd_cache(args) -> int:
    from ..cache import PRUNE_ENV, prune, prune_days_setting

    root = _checked_root()
    shown = shown_text(str(root))
    if args.prune is not None or args.clear:
        done = prune(None if args.clear else args.prune, root)
        what = "every compiled and traced program" if args.clear else \
            f"what no run used for {days_text(args.prune)}"
        if args.json:
            print(json.dumps({"root": str(root), "removed": what,
                              "removed_files": done.removed_files,
                              "removed_bytes": done.removed_bytes,
                              "kept_files": done.kept_files, "kept_bytes": done.kept_bytes,
                              "failed": [[str(p), why] for p, why in done.failed]}, indent=2))
        else:
            print(f"errorlab cache: {shown}: removed {what}: {files_text(done.removed_files)}, "
                  f"{size_text(done.removed_bytes)}; kept {files_text(done.kept_files)}, "
                  f"{size_text(done.kept_bytes)}")
        if done.failed:
            path, why = done.failed[0]
            print(f"errorlab cache: could not remove {files_text(len(done.failed))} (kept, "
                  f"counted above), e.g. {shown_text(str(path))}: {why}", file=sys.stderr)
        return 1 if done.failed else 0
    auto = prune_days_setting()
    info = describe(root)
    info["automatic_prune_days"] = auto
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    if not info["folders"]:
        state = "empty" if root.is_dir() else "not made yet"
        print(f"errorlab cache: {shown}: {state} (nothing compiled here with the cache on)")
    else:
        print(f"errorlab cache: {shown}")
    for f in info["folders"]:
        this = " (this JAX and CPU)" if f["this_jax_and_cpu"] else ""
        print(f"  {shown_text(Path(f['folder']).name)}{this}: {size_text(f['bytes'])} in "
              f"{files_text(f['files'])}, last used {f['last_used'] or '-'}")
        print("    " + "; ".join(f"{label} {size_text(p['bytes'])} ({p['files']})"
                                 for label, p in f["parts"].items()))
        if f["other_files"]:
            print(f"    {files_text(f['other_files'])} of other programs or people, left alone")
    print("  automatic removal: " + (
        f"what no run used for {days_text(auto)}, checked at most once a day after "
        f"'errorlab run' and 'errorlab reports' (${PRUNE_ENV}; 0: never)" if auto else
        f"off (${PRUNE_ENV}=0)"))
    return 0


def add_parser(sub) -> argparse.ArgumentParser:
    s = sub.add_parser("cache", help="where the compilation cache is and how large; remove "
                       "what no run used for DAYS days (--prune) or all of it (--clear)")
    group = s.add_mutually_exclusive_group()
    group.add_argument("--prune", type=days, metavar="DAYS",
                       help="remove the compiled and traced programs and tables no run "
                            "used for DAYS days")
    group.add_argument("--clear", action="store_true",
                       help="remove every compiled and traced program and table (the next "
                            "run of each study compiles again)")
    s.add_argument("--json", action="store_true",
                   help="print the listing, or what was removed, as JSON")
    s.set_defaults(func=cmd_cache)
    return s
