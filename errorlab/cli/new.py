"""``errorlab new KIND [--out FILE]``: write a commented study template of a kind (a valid
study that runs; ``errorlab.study.templates``), to FILE or the standard output. An
existing FILE is never overwritten."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import InputError
from ..schema import reject, shown_text, suggest


def cmd_new(args) -> int:
    from ..analyses.interface import kinds
    from ..study.templates import template

    known = list(kinds())
    if args.kind not in known:
        raise reject("errorlab new", "KIND", args.kind, suggest(args.kind, known)
                     + " / ".join(known))
    text = template(args.kind)
    if args.out is None:
        print(text, end="")
        return 0
    shown = shown_text(args.out)
    if not args.out.strip() or args.out.endswith("/"):
        raise InputError(f"--out {shown!r}: not a file name (allowed: a new file name, "
                         "as in my_study.toml)")
    out = Path(args.out)
    try:
        taken = out.exists() or out.is_symlink()
        folder = out.parent.is_dir()
        below_a_file = not folder and any(p.is_file() for p in out.parents)
    except OSError as exc:  # a name over the filesystem's limit, a folder not readable
        raise InputError(f"--out {shown}: cannot be used ({exc.strerror}; allowed: a new "
                         "file name)") from None
    if taken:
        raise InputError(f"--out {shown}: already exists (errorlab new never overwrites a "
                         "file; allowed: a new file name)")
    if below_a_file:
        raise InputError(f"--out {shown}: {shown_text(str(out.parent))} is not a folder "
                         "(allowed: a new file in an existing folder)")
    if not folder:
        raise InputError(f"--out {shown}: the folder {shown_text(str(out.parent))} does not "
                         "exist (allowed: a new file in an existing folder)")
    try:
        with open(out, "x", encoding="utf-8") as f:
            f.write(text)
    except OSError as exc:
        raise InputError(f"--out {shown}: cannot be written ({exc.strerror})") from None
    print(f"wrote {out} (a {args.kind} study; run it with: errorlab run {out})")
    return 0


def add_parser(sub) -> argparse.ArgumentParser:
    s = sub.add_parser("new", help="write a commented study template of a kind (never "
                       "overwrites a file)")
    s.add_argument("kind", metavar="KIND", help="the study kind (montecarlo, linear, sweep, "
                   "sobol, tolerance, map, ...)")
    s.add_argument("--out", help="the new study file (default: print it)")
    s.set_defaults(func=cmd_new)
    return s
