"""The README's tables of study keys and of the kinds, generated from the schema."""

from __future__ import annotations

from ..schema import markdown_rows
from .sourcespecs import CORRELATION_SCHEMA


def schema_markdown() -> str:
    """The README's table of study keys, generated from SCHEMA and the kinds' tables."""
    from ..analyses import interface
    from . import SCHEMA

    rows = ["| key | type | default | unit / allowed | meaning |",
            "|---|---|---|---|---|"]
    for section, fields in SCHEMA.items():
        rows += markdown_rows(section, fields)
    rows += markdown_rows("correlation", CORRELATION_SCHEMA)
    for name, owner in interface.defined_tables().items():
        fields = interface.kinds()[owner].tables[name]
        if fields and set(fields) == {"NAME"}:  # a table of named tables, [name.NAME]
            rows += markdown_rows(f"{name}.NAME", fields["NAME"])
        elif fields:
            rows += markdown_rows(name, fields)
    return "\n".join(rows)


def kinds_markdown() -> str:
    """The README's table of which tables and analysis keys each kind reads."""
    from ..analyses import interface

    rows = ["| kind | what it answers | tables besides `study`, `scenario` | `analysis` keys |",
            "|---|---|---|---|"]
    for k in interface.kinds().values():
        tables = ", ".join(f"`[{t}]`" for t in sorted(k.uses)) or "—"
        keys = ", ".join(f"`{a}`" for a in sorted(k.analysis_keys)) or "—"
        rows.append(f"| `{k.kind}` | {k.summary_line} | {tables} | {keys} |")
    return "\n".join(rows)


BLOCKS = {"study-keys": schema_markdown, "study-kinds": kinds_markdown}


def update_readme(path) -> bool:
    """Rewrite the generated tables of the README (between their comment markers);
    True if anything changed."""
    import re
    from pathlib import Path

    path = Path(path)
    text = path.read_text(encoding="utf-8")
    new = text
    for name, make in BLOCKS.items():
        pattern = re.compile(rf"(<!-- {name}:[^>]*-->\n).*?(\n<!-- /{name} -->)", re.S)
        new = pattern.sub(lambda m, make=make: m.group(1) + make() + m.group(2), new)
    if new != text:
        path.write_text(new, encoding="utf-8")
    return new != text


if __name__ == "__main__":  # pragma: no cover
    import sys

    if sys.argv[1:2] == ["--write"]:
        print("updated" if update_readme(sys.argv[2]) else "unchanged")
    else:
        print(schema_markdown(), kinds_markdown(), sep="\n\n")
