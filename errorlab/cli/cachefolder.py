"""``errorlab cache [--prune DAYS | --clear] [--json]``: where the compilation cache is,
how large, and its housekeeping (``errorlab.cache``): what no run used for DAYS days, or
everything, removed. Only JAX's and errorlab's own files are removed (``OWN_FILES``);
anything else in the folder stays and is counted."""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

_PARTS = (  # (label, which files): the parts of a cache folder, as the listing names them
    ("JAX's compiled programs", lambda p: p.parent.name not in ("traced", "tables")),
    ("traced programs (errorlab.traced)", lambda p: p.suffix in (".bin", ".tmp")),
    ("their compiled code", lambda p: p.suffix == ".xla"),
    ("tables", lambda p: p.parent.name == "tables"),
)


def days(text: str) -> float:
    """An argparse type: a number of days >= 0."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"invalid number of days: {text!r} (allowed: a "
                                         "number >= 0)")
    return value


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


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


def cmd_cache(args) -> int:
    from ..cache import PRUNE_ENV, cache_root, prune, prune_days_setting

    root = cache_root()
    auto = prune_days_setting()
    if args.prune is not None or args.clear:
        done = prune(None if args.clear else args.prune, root)
        what = "every compiled and traced program" if args.clear else \
            f"what no run used for {args.prune:g} days"
        print(f"errorlab cache: {root}: removed {what}: {done.removed_files} files, "
              f"{_mb(done.removed_bytes)}; kept {done.kept_files} files, "
              f"{_mb(done.kept_bytes)}")
        for path in done.failed:
            print(f"errorlab cache: could not remove {path}")
        return 1 if done.failed else 0
    info = describe(root)
    info["automatic_prune_days"] = auto
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    if not info["folders"]:
        print(f"errorlab cache: {root}: empty (nothing compiled with the cache on yet)")
    else:
        print(f"errorlab cache: {root}")
    for f in info["folders"]:
        this = " (this JAX and CPU)" if f["this_jax_and_cpu"] else ""
        print(f"  {Path(f['folder']).name}{this}: {_mb(f['bytes'])} in {f['files']} files, "
              f"last used {f['last_used'] or '-'}")
        print("    " + "; ".join(f"{label} {_mb(p['bytes'])} ({p['files']})"
                                 for label, p in f["parts"].items()))
        if f["other_files"]:
            print(f"    {f['other_files']} other files, left alone")
    print("  automatic removal: " + (
        f"what no run used for {auto:g} days, checked at most once a day after "
        f"'errorlab run' and 'errorlab reports' (${PRUNE_ENV}; 0: never)" if auto else
        f"off (${PRUNE_ENV}=0)"))
    return 0


def add_parser(sub) -> argparse.ArgumentParser:
    s = sub.add_parser("cache", help="where the compilation cache is and how large; remove "
                       "what no run used for DAYS days (--prune) or all of it (--clear)")
    group = s.add_mutually_exclusive_group()
    group.add_argument("--prune", type=days, metavar="DAYS",
                       help="remove the compiled and traced programs no run used for DAYS "
                            "days")
    group.add_argument("--clear", action="store_true",
                       help="remove every compiled and traced program (the next run of "
                            "each study compiles again)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_cache)
    return s
