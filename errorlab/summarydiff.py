"""Two result folders' ``summary.json``, value by value: how far one run's numbers are
from another's (the same study on another machine, JAX or commit).

``python -m errorlab.summarydiff OLD NEW [NAME ...]`` compares ``OLD/NAME/summary.json``
with ``NEW/NAME/summary.json`` for each NAME (default: every NAME with a summary in both)
and prints, per study, the largest relative difference of the numbers and where it is,
the largest absolute difference of the numbers below ``FLOOR`` in size (the round-off of
zeros, where a relative difference means nothing), and every difference that is not a
number's: a text, a flag, a list's length, a key in one only. The provenance keys
(``PROVENANCE``: the command, errorlab's version, the report's and files' lists) are
left out. Exit status 0 when it compared something, 2 on a missing folder or summary.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

from .schema import shown_text

#: keys that say how and where a result was made, not what it found
PROVENANCE = frozenset({"command", "errorlab_version", "report", "files"})
#: numbers smaller than this in size are compared absolutely (default)
FLOOR = 1e-9


@dataclass
class Difference:
    """What differs between two summaries (``compare``)."""

    compared: int = 0  # numbers compared
    relative: list = field(default_factory=list)  # (relative difference, path, old, new)
    absolute_small: list = field(default_factory=list)  # (absolute difference, path)
    other: list = field(default_factory=list)  # path: what differs

    @property
    def largest_relative(self):
        return max(self.relative, default=None)

    @property
    def largest_small(self):
        return max(self.absolute_small, default=None)


def compare(old, new, floor: float = FLOOR, path: str = "") -> Difference:
    """The differences of two parsed summaries (nested dicts, lists, numbers, texts)."""
    found = Difference()
    _walk(old, new, path, floor, found)
    return found


def _walk(a, b, path: str, floor: float, found: Difference) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key in PROVENANCE:
                continue
            where = f"{path}.{key}" if path else key
            if key not in a or key not in b:
                found.other.append(f"{where}: only in {'the new' if key in b else 'the old'}")
            else:
                _walk(a[key], b[key], where, floor, found)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            found.other.append(f"{path}: {len(a)} items against {len(b)}")
            return
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _walk(x, y, f"{path}[{i}]", floor, found)
    elif _number(a) and _number(b):
        found.compared += 1
        if a == b or (math.isnan(a) and math.isnan(b)):
            return
        scale = max(abs(a), abs(b))
        if not math.isfinite(scale):
            found.other.append(f"{path}: {a!r} against {b!r}")
        elif scale < floor:
            found.absolute_small.append((abs(a - b), path))
        else:
            found.relative.append((abs(a - b) / scale, path, a, b))
    elif a != b:
        found.other.append(f"{path}: {_short(a)} against {_short(b)}")


def _number(x) -> bool:
    # bool is an int in Python, but a flag is not a number
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _short(x) -> str:
    return shown_text(repr(x), 100)


def report_lines(name: str, d: Difference, others: int = 8) -> list[str]:
    """The lines ``main`` prints for one study."""
    lines = [f"{name}: {d.compared} numbers compared"]
    big = d.largest_relative
    lines.append(f"  largest relative difference: {big[0]:.2g} at {big[1]} ({big[2]!r} against "
                 f"{big[3]!r})" if big else "  numbers: all equal")
    small = d.largest_small
    if small:
        lines.append(f"  numbers below the floor: largest absolute difference {small[0]:.2g} at "
                     f"{small[1]}")
    for text in d.other[:others]:
        lines.append(f"  not a number's: {text}")
    if len(d.other) > others:
        lines.append(f"  ... and {len(d.other) - others} more not a number's")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m errorlab.summarydiff", description=__doc__
                                .split("\n\n")[0])
    p.add_argument("old", type=Path, help="a folder of result folders (e.g. reports)")
    p.add_argument("new", type=Path, help="another")
    p.add_argument("names", nargs="*", help="the studies (default: those in both)")
    p.add_argument("--floor", type=float, default=FLOOR,
                   help=f"numbers smaller than this are compared absolutely (default {FLOOR})")
    args = p.parse_args(argv)
    for folder in (args.old, args.new):
        if not folder.is_dir():
            print(f"summarydiff: error: {folder}: no such folder", file=sys.stderr)
            return 2
    names = args.names or sorted(
        d.name for d in args.old.iterdir() if (d / "summary.json").is_file()
        and (args.new / d.name / "summary.json").is_file())
    if not names:
        print(f"summarydiff: error: no study has a summary.json in both {args.old} and "
              f"{args.new}", file=sys.stderr)
        return 2
    for name in names:
        files = [folder / name / "summary.json" for folder in (args.old, args.new)]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            print(f"summarydiff: error: {missing[0]}: no such file", file=sys.stderr)
            return 2
        old, new = (json.loads(f.read_text(encoding="utf-8")) for f in files)
        print("\n".join(report_lines(name, compare(old, new, args.floor))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
