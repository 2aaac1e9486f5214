"""Declarative checks for the keys of a study file.

A ``Field`` knows its TOML type, its default, its unit, the values it allows and what it
means; ``check`` returns the value as errorlab uses it or raises ``InputError`` with one
line naming the file, the full key, the value and what is allowed. ``check_table`` applies
a table of fields to a TOML table. The README's table of study keys is ``markdown_rows``
of these fields, so the documentation and the validator cannot drift apart.

TOML's ``true`` is never a number, a float is an integer only when it is integral, and
NaN or infinity is never a number here.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from .errors import InputError


def shown(value: Any, limit: int = 60) -> str:
    """The value as the error message shows it: repr, cut to ``limit`` characters."""
    text = repr(value) if not isinstance(value, dict | list) or len(value) < 50 else \
        f"{type(value).__name__} of {len(value)} entries"
    return text if len(text) <= limit else text[:limit - 3] + "..."


def shown_text(text: str, limit: int = 200) -> str:
    """A user's string (a key, a path) as a message shows it: control characters escaped
    (no terminal escapes reach the screen), cut to ``limit`` characters."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))
    return text if len(text) <= limit else text[:limit - 3] + "..."


_DECIMAL = re.compile(r"\s*[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?\s*", re.ASCII)


def parse_decimal(text: str) -> float | None:
    """The finite number ``text`` writes in plain ASCII decimals, or None where it writes
    none: Python's float() also reads "1_0", other scripts' digits, "inf" and "nan",
    which no one means as a flag's or a setting's number."""
    if not _DECIMAL.fullmatch(text):
        return None
    value = float(text)
    return value if math.isfinite(value) else None


def reject(path: str, key: str, value: Any, allowed: str) -> InputError:
    """``InputError``: one line, 'FILE: KEY = VALUE is not allowed (allowed: ...)'."""
    return InputError(f"{path}: {shown_text(key)} = {shown(value)} is not allowed "
                      f"(allowed: {allowed})")


def suggest(name: str, options: Sequence[str]) -> str:
    """' (did you mean 'x'?)' for a near miss among ``options``, else ''."""
    if len(str(name)) > 100:
        return ""
    close = difflib.get_close_matches(str(name), [str(o) for o in options], n=1, cutoff=0.6)
    return f"did you mean {close[0]!r}? " if close else ""


def unknown_key(path: str, key: str, value: Any, name: str, options: Sequence[str]) -> InputError:
    """The error for a key that is not in its table (with a 'did you mean')."""
    return reject(path, key, value, suggest(name, options) + "one of " + ", ".join(options))


def is_number(value: Any) -> bool:
    """A finite int or float, and not a bool (TOML ``true`` is not 1)."""
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


def _g(x: float) -> str:
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:g}"


def _int(x: int) -> str:
    """10^10 and 2^20 for round large bounds, digits otherwise."""
    if x >= 10**5:
        for base in (10, 2):
            e = round(math.log(x, base))
            if base**e == x:
                return f"{base}^{e}"
    return str(x)


def interval_text(low: float, high: float, low_open: bool, high_open: bool) -> str:
    if math.isinf(low) and math.isinf(high):
        return "finite"
    if math.isinf(high):
        return f"> {_g(low)}" if low_open else f">= {_g(low)}"
    if math.isinf(low):
        return f"< {_g(high)}" if high_open else f"<= {_g(high)}"
    return f"{'(' if low_open else '['}{_g(low)}, {_g(high)}{')' if high_open else ']'}"


def in_interval(x: float, low: float, high: float, low_open: bool, high_open: bool) -> bool:
    return (x > low if low_open else x >= low) and (x < high if high_open else x <= high)


@dataclasses.dataclass(frozen=True)
class Field:
    """One key of a study table. ``default`` is what errorlab uses when the key is absent
    (``None``: absent means 'not set')."""

    meaning: str
    default: Any = None
    unit: str = ""

    type_name = "a value"

    def check(self, path: str, key: str, value: Any) -> Any:  # pragma: no cover - abstract
        raise NotImplementedError

    def allowed(self) -> str:
        return self.type_name

    def doc_allowed(self) -> str:
        """The 'unit / allowed' column of the README table."""
        return self.allowed()


@dataclasses.dataclass(frozen=True)
class Number(Field):
    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False

    type_name = "a number"

    def range_text(self) -> str:
        """'[90, 180] deg', '> 0 mm' or 'finite'."""
        rng = interval_text(self.low, self.high, self.low_open, self.high_open)
        return rng + (f" {self.unit}" if self.unit and rng != "finite" else "")

    def allowed(self) -> str:
        rng = self.range_text()
        return "a finite number" if rng == "finite" else f"a number {rng}"

    def check(self, path, key, value):
        if not is_number(value) or not in_interval(float(value), self.low, self.high,
                                                   self.low_open, self.high_open):
            raise reject(path, key, value, self.allowed())
        return float(value)


@dataclasses.dataclass(frozen=True)
class Integer(Field):
    low: int = 0
    high: int = 2**63 - 1

    type_name = "an integer"

    def allowed(self) -> str:
        if self.high == 2**63 - 1:
            return f"an integer in [{_int(self.low)}, 2**63)"
        return f"an integer in [{_int(self.low)}, {_int(self.high)}]"

    def check(self, path, key, value):
        if isinstance(value, float) and is_number(value) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int) or not (
                self.low <= value <= self.high):
            raise reject(path, key, value, self.allowed())
        return value


@dataclasses.dataclass(frozen=True)
class Choice(Field):
    options: tuple = ()

    @property
    def type_name(self) -> str:
        return "an integer" if isinstance(self.options[0], int) else "a string"

    def allowed(self) -> str:
        return " / ".join(str(o) for o in self.options)

    def check(self, path, key, value):
        if isinstance(self.options[0], int) and isinstance(value, float) and \
                is_number(value) and value.is_integer():
            value = int(value)  # 3.0 for 3, as Integer accepts
        if isinstance(value, bool) or value not in self.options or not isinstance(
                value, type(self.options[0])):
            hint = suggest(value, [str(o) for o in self.options]) if isinstance(value, str) else ""
            raise reject(path, key, value, hint + self.allowed())
        return value


@dataclasses.dataclass(frozen=True)
class Flag(Field):
    type_name = "true or false"

    def check(self, path, key, value):
        if not isinstance(value, bool):
            raise reject(path, key, value, "true or false")
        return value


@dataclasses.dataclass(frozen=True)
class Text(Field):
    max_length: int = 10_000
    pattern: Callable[[str], bool] | None = None
    pattern_text: str = ""

    type_name = "a string"

    def allowed(self) -> str:
        return self.pattern_text or f"a string of at most {self.max_length} characters"

    def check(self, path, key, value):
        if not isinstance(value, str) or len(value) > self.max_length or (
                self.pattern is not None and not self.pattern(value)):
            raise reject(path, key, value, self.allowed())
        return value


@dataclasses.dataclass(frozen=True)
class Numbers(Field):
    """A list of numbers, each in an interval; optionally distinct."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    min_length: int = 1
    max_length: int = 1000
    distinct: bool = False

    type_name = "a list"

    def allowed(self) -> str:
        rng = interval_text(self.low, self.high, self.low_open, self.high_open)
        unit = f" {self.unit}" if self.unit and rng != "finite" else ""
        each = "finite numbers" if rng == "finite" else f"numbers {rng}{unit}"
        size = (f"{self.min_length}" if self.min_length == self.max_length
                else f"{self.min_length} to {self.max_length}")
        return f"a list of {size} {'distinct ' if self.distinct else ''}{each}"

    def check(self, path, key, value):
        if not isinstance(value, list) or not (
                self.min_length <= len(value) <= self.max_length):
            raise reject(path, key, value, self.allowed())
        for i, x in enumerate(value):
            if not is_number(x) or not in_interval(float(x), self.low, self.high,
                                                   self.low_open, self.high_open):
                raise reject(path, f"{key}[{i}]", x, self.allowed())
        out = [float(x) for x in value]
        if self.distinct and len(set(out)) != len(out):
            raise reject(path, key, value, self.allowed())
        return out


def _in(number: Number) -> str:
    rng = number.range_text()
    return "finite" if rng == "finite" else (
        f"in {rng}" if rng[0] in "[(" else rng)


@dataclasses.dataclass(frozen=True)
class Pairs(Field):
    """A list of [a, b] pairs of numbers (targets, [limit, probability] specs)."""

    first: Number = Number("")
    second: Number = Number("")
    pair_text: str = "[a, b]"
    min_length: int = 1
    max_length: int = 1000

    type_name = "a list"

    def allowed(self) -> str:
        return (f"a list of {self.min_length} to {self.max_length} {self.pair_text} with "
                f"{self.first.meaning} {_in(self.first)} and "
                f"{self.second.meaning} {_in(self.second)}")

    def check(self, path, key, value):
        if not isinstance(value, list) or not (
                self.min_length <= len(value) <= self.max_length):
            raise reject(path, key, value, self.allowed())
        out = []
        for i, pair in enumerate(value):
            ok = isinstance(pair, list) and len(pair) == 2 and all(map(is_number, pair))
            if ok:
                a, b = float(pair[0]), float(pair[1])
                ok = (in_interval(a, self.first.low, self.first.high, self.first.low_open,
                                  self.first.high_open)
                      and in_interval(b, self.second.low, self.second.high,
                                      self.second.low_open, self.second.high_open))
            if not ok:
                raise reject(path, f"{key}[{i}]", pair, self.allowed())
            out.append([a, b])
        return out


@dataclasses.dataclass(frozen=True)
class Pair(Field):
    """One [a, b] pair (e.g. the centre a planner aims at)."""

    first: Number = Number("")
    second: Number = Number("")
    pair_text: str = "[a, b]"

    type_name = "a list"

    def allowed(self) -> str:
        return (f"{self.pair_text} with {self.first.meaning} {_in(self.first)} and "
                f"{self.second.meaning} {_in(self.second)}")

    def check(self, path, key, value):
        if not isinstance(value, list) or len(value) != 2:
            raise reject(path, key, value, self.allowed())
        pairs = Pairs(self.meaning, first=self.first, second=self.second,
                      pair_text=self.pair_text, min_length=1, max_length=1)
        try:
            return pairs.check(path, key, [value])[0]
        except InputError:
            raise reject(path, key, value, self.allowed()) from None


@dataclasses.dataclass(frozen=True)
class Names(Field):
    """A list of distinct names from a fixed set."""

    options: tuple = ()
    min_length: int = 1
    max_length: int = 100
    options_text: str = ""  # for the README, where the list of options is long

    type_name = "a list"

    def allowed(self) -> str:
        return (f"a list of {self.min_length} to {self.max_length} distinct names from: "
                + ", ".join(self.options))

    def doc_allowed(self) -> str:
        if not self.options_text:
            return self.allowed()
        return f"a list of {self.min_length} to {self.max_length} distinct {self.options_text}"

    def check(self, path, key, value):
        if not isinstance(value, list) or not (
                self.min_length <= len(value) <= self.max_length):
            raise reject(path, key, value, self.allowed())
        for i, x in enumerate(value):
            if not isinstance(x, str) or x not in self.options:
                hint = suggest(x, self.options) if isinstance(x, str) else ""
                raise reject(path, f"{key}[{i}]", x, hint + "one of " + ", ".join(self.options))
        if len(set(value)) != len(value):
            raise reject(path, key, value, "distinct names")
        return list(value)


@dataclasses.dataclass(frozen=True)
class Matrix(Field):
    """A square list of lists of finite numbers."""

    type_name = "a list"

    def allowed(self) -> str:
        return "a square list of lists of finite numbers"

    def check(self, path, key, value):
        if not isinstance(value, list) or not value:
            raise reject(path, key, value, self.allowed())
        n = len(value)
        for i, row in enumerate(value):
            if not isinstance(row, list) or len(row) != n:
                raise reject(path, f"{key}[{i}]", row, f"a list of {n} finite numbers "
                             "(the matrix is square)")
            for j, x in enumerate(row):
                if not is_number(x):
                    raise reject(path, f"{key}[{i}][{j}]", x, "a finite number")
        return [[float(x) for x in row] for row in value]


@dataclasses.dataclass(frozen=True)
class Groups(Field):
    """A list whose entries are a name or a list of names (a group); the names are
    checked by the caller, which knows the allowed ones."""

    max_length: int = 20
    what: str = "names"

    type_name = "a list"

    def allowed(self) -> str:
        return (f"a list of 1 to {self.max_length} entries, each one of the study's {self.what} "
                f"or a list of them")

    def check(self, path, key, value):
        if not isinstance(value, list) or not 1 <= len(value) <= self.max_length:
            raise reject(path, key, value, self.allowed())
        out = []
        for i, entry in enumerate(value):
            names = [entry] if isinstance(entry, str) else entry
            if not isinstance(names, list) or not names or not all(
                    isinstance(n, str) for n in names) or len(set(names)) != len(names):
                raise reject(path, f"{key}[{i}]", entry, f"one of the study's {self.what} or a "
                             "list of distinct ones")
            out.append(tuple(names))
        return out


@dataclasses.dataclass(frozen=True)
class Records(Field):
    """An array of tables (TOML ``[[section.key]]``), each checked against ``fields``
    (a tuple of (name, Field) pairs)."""

    fields: tuple = ()
    max_length: int = 10

    type_name = "an array of tables"

    def allowed(self) -> str:
        return (f"1 to {self.max_length} tables [[...]] with keys "
                + ", ".join(n for n, _ in self.fields))

    def check(self, path, key, value):
        if not isinstance(value, list) or not 1 <= len(value) <= self.max_length or not all(
                isinstance(t, dict) for t in value):
            raise reject(path, key, value, self.allowed())
        return [check_table(path, f"{key}[{i}]", t, dict(self.fields), fill=False)
                for i, t in enumerate(value)]


def as_table(path: str, key: str, value: Any, what: str = "a table") -> dict:
    """``value`` if it is a TOML table, else the one-line error naming ``key``."""
    if not isinstance(value, dict):
        raise reject(path, key, value, what)
    return value


def check_table(path: str, section: str, table: Any, fields: Mapping[str, Field],
                subtables: Sequence[str] = (), fill: bool = True) -> dict:
    """Validate ``table`` (the TOML table at ``section``) against ``fields``.

    Unknown keys are errors (with a 'did you mean'), except the names in ``subtables``,
    which the caller checks. With ``fill`` the result holds every field, absent ones at
    their default; otherwise only the keys given.
    """
    table = as_table(path, section, table)
    out = {k: f.default for k, f in fields.items()} if fill else {}
    for key, value in table.items():
        full = f"{section}.{key}" if section else key
        if key in subtables:
            continue
        if key not in fields:
            raise unknown_key(path, full, value, key, list(fields) + list(subtables))
        out[key] = fields[key].check(path, full, value)
    return out


def markdown_rows(section: str, fields: Mapping[str, Field]) -> list[str]:
    """README rows: | `section.key` | type | default | unit / allowed | meaning |."""
    rows = []
    for key, f in fields.items():
        default = "—" if f.default is None else f"`{doc_value(f.default)}`"
        cells = [f"`{section}.{key}`", f.type_name, default, f.doc_allowed(), f.meaning]
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
        if isinstance(f, Records):
            rows += markdown_rows(f"{section}.{key}[]", dict(f.fields))
    return rows


def doc_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(doc_value(x) for x in v) + "]"
    if isinstance(v, str):
        return f'"{v}"'
    return str(v)


