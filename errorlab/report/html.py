"""The report's pages: a small document model rendered to HTML and to markdown.

``write_report`` builds a list of blocks (headings, paragraphs, code, figures, tables,
lists); ``render_html`` and ``render_markdown`` turn the same blocks into
``index.html`` (self-contained apart from the figure files: inline CSS, no scripts, no
external fonts) and ``index.md``. Text in a block is plain text; a span in backticks
is set as code. ``frame_table`` renders a pandas DataFrame with a unit for every
column (derived from the column name, or from the row's output and source where the
unit varies by row).
"""

from __future__ import annotations

import dataclasses
import html
import math
import re
from collections.abc import Sequence

import numpy as np

from ..outputs import BY_NAME
from ..sources import REGISTRY

Cell = str | tuple  # text, or (text, css class)


@dataclasses.dataclass
class Heading:
    text: str
    level: int = 2
    anchor: str | None = None


@dataclasses.dataclass
class Para:
    text: str
    css: str | None = None


@dataclasses.dataclass
class Code:
    text: str


@dataclasses.dataclass
class Bullets:
    items: list


@dataclasses.dataclass
class Links:
    items: list  # [(text, href, note)]


@dataclasses.dataclass
class FigureBlock:
    number: int
    png: str
    pdf: str
    caption: str
    alt: str = ""
    width_px: int | None = None  # display width (the PNG is drawn at a higher DPI)


@dataclasses.dataclass
class TableBlock:
    title: str
    columns: list
    units: list
    rows: list  # [[Cell, ...]]
    numeric: list  # [bool] per column: right-aligned
    note: str = ""
    csv: str | None = None
    anchor: str | None = None


@dataclasses.dataclass
class Document:
    title: str
    blocks: list = dataclasses.field(default_factory=list)

    def add(self, *blocks):
        self.blocks.extend(b for b in blocks if b is not None)


# ---------------------------------------------------------------------------------------
# Numbers and units


ZERO = 1e-12  # |x| below this (mm, deg, probabilities) is rounding noise: shown as 0


def fmt(x, digits: int = 4) -> str:
    """A number for a table: 4 significant digits, scientific outside [1e-3, 1e5), and 0
    below ZERO in magnitude (the CSV files keep every digit)."""
    if x is None:
        return "–"
    if isinstance(x, bool | np.bool_):
        return "yes" if x else "no"
    if isinstance(x, int | np.integer):
        return str(int(x))
    if isinstance(x, float | np.floating):
        x = float(x)
        if math.isnan(x):
            return "–"
        if math.isinf(x):
            return "∞" if x > 0 else "−∞"
        if abs(x) < ZERO:
            return "0"
        if abs(x) >= 1e5 or abs(x) < 1e-3:
            return f"{x:.{digits - 2}e}"
        return f"{x:.{digits}g}"
    return str(x)


def fmt_pm(mean, sd) -> str:
    """mean ± sd, both to the decimals of sd's second significant digit (at least 2)."""
    if mean is None:
        return "–"
    if sd is None or not math.isfinite(float(sd)) or float(sd) < ZERO:
        return f"{fmt(mean, 3)} ± {fmt(sd, 3)}"
    d = max(2, 1 - math.floor(math.log10(float(sd))))
    m = float(mean)
    m = 0.0 if abs(m) < 0.5 * 10.0 ** -d else m
    return f"{m:.{d}f} ± {float(sd):.{d}f}"


def fmt_pct(p) -> str:
    if p is None:
        return "–"
    p = float(p)
    if 0 < p < 0.001:
        return f"{100 * p:.2g} %"
    return f"{100 * p:.1f} %"


def unit_of_source(name: str) -> str:
    s = REGISTRY.get(name)
    return s.unit if s is not None else ""


def unit_of_output(name: str) -> str:
    o = BY_NAME.get(name)
    return o.unit if o is not None else ""


_SUFFIX_UNITS = (("_deg", "deg"), ("_mm", "mm"), ("_percent", "%"), ("_px", "px"))
# Columns in the unit of the row's output, or of output / source.
_PER_OUTPUT = {"mean", "sd", "sem", "min", "max", "intercept", "max_deviation",
               "sd_contribution", "linear_mean", "linear_sd"}
_PER_RATIO = {"per_unit", "slope"}
_DIMENSIONLESS = {"first", "total", "first_low", "first_high", "total_low", "total_high",
                  "r2", "p_within", "probability", "fraction", "factor", "ci_low", "ci_high"}


def _is_quantile(col: str) -> bool:
    return bool(re.fullmatch(r"q[0-9.]+(e-?[0-9]+)?", col))


def column_unit(col: str) -> str:
    """Unit of a column from its name (suffix _deg, _mm, _percent, rmse_<output>, ...);
    '1' for a dimensionless quantity, '' where a unit makes no sense (labels)."""
    if col.startswith("rmse_") and col[5:] in BY_NAME:
        return BY_NAME[col[5:]].unit
    if col in _DIMENSIONLESS:
        return "1"
    for suffix, unit in _SUFFIX_UNITS:
        if col.endswith(suffix):
            return unit
    return ""


def table_with_units(df):
    """(DataFrame for display, units per column). Where a column's unit depends on the
    row (long tables with an ``output`` and/or ``source`` column), a unit column is
    inserted beside it and the header says which column carries the unit."""
    df = df.copy()
    units = {c: column_unit(c) for c in df.columns}
    has_out = "output" in df.columns
    has_src = "source" in df.columns
    per_out = [c for c in df.columns if c in _PER_OUTPUT or _is_quantile(c)]
    per_ratio = [c for c in df.columns if c in _PER_RATIO]
    insert_at = (list(df.columns).index("output") + 1) if has_out else None
    if has_out and per_out:
        df.insert(insert_at, "unit", df["output"].map(unit_of_output))
        units["unit"] = ""
        for c in per_out:
            units[c] = "→ unit"
        insert_at += 1
    elif "unit" in df.columns:
        for c in df.columns:
            if c.endswith("_sd") or c in ("sd", "mean"):
                units[c] = "→ unit"
    if has_src and "value" in df.columns:
        at = list(df.columns).index("value")
        df.insert(at + 1, "value unit", df["source"].map(unit_of_source))
        units["value unit"] = ""
        units["value"] = "→ value unit"
    if has_out and has_src and per_ratio:
        col = f"{per_ratio[0]} unit"
        df.insert(insert_at, col, [f"{unit_of_output(o) or '?'}/{unit_of_source(s)}"
                                   for o, s in zip(df["output"], df["source"], strict=True)])
        units[col] = ""
        for c in per_ratio:
            units[c] = f"→ {col}"
    return df, [units.get(c, "") for c in df.columns]


def frame_table(title: str, df, *, csv: str | None = None, max_rows: int = 40,
                note: str = "", anchor: str | None = None) -> TableBlock:
    """A DataFrame as a TableBlock with units; long tables show their first rows."""
    shown, units = table_with_units(df)
    n = len(shown)
    if n > max_rows:
        shown = shown.head(max_rows)
        extra = f"The first {max_rows} of {n} rows"
        extra += f"; all rows in `{csv}`." if csv else "."
        note = f"{note} {extra}".strip()
    numeric = [shown[c].dtype.kind in "iuf" for c in shown.columns]
    rows = [[fmt(v) for v in rec] for rec in shown.itertuples(index=False, name=None)]
    return TableBlock(title, [str(c) for c in shown.columns], units, rows, numeric, note, csv,
                      anchor)


# ---------------------------------------------------------------------------------------
# HTML

CSS = """
body { font-family: "Helvetica Neue", Helvetica, Arial, sans-serif; color: #1a1a1a;
       max-width: 62rem; margin: 1.5rem auto 4rem; padding: 0 1rem; line-height: 1.45;
       font-size: 15px; }
h1 { font-size: 1.6rem; margin-bottom: .2rem; }
h2 { font-size: 1.25rem; margin-top: 2.2rem; border-bottom: 1px solid #ccc;
     padding-bottom: .15rem; }
h3 { font-size: 1.05rem; margin-top: 1.4rem; }
p.meta { color: #555; margin-top: 0; }
code, pre { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size: .85em; }
pre { background: #f3f3f3; padding: .5rem .7rem; white-space: pre-wrap;
      word-break: break-all; border-left: 3px solid #0072B2; }
figure { margin: 1.2rem 0 1.6rem; }
figure img { display: block; max-width: 100%; height: auto; }
figcaption { font-size: .9rem; color: #333; margin-top: .3rem; }
.scroll { overflow-x: auto; margin: .4rem 0 1.2rem; }
table { border-collapse: collapse; font-size: .82rem; }
th { white-space: nowrap; }
p.tt { font-weight: bold; font-size: .88rem; margin: 1rem 0 .2rem; }
th, td { padding: .18rem .55rem; border-bottom: 1px solid #e2e2e2; text-align: left;
         vertical-align: top; }
thead th { border-bottom: none; background: #f6f6f6; }
thead th { border-bottom: 2px solid #888; }
td.n, th.n { text-align: right; font-variant-numeric: tabular-nums; white-space: nowrap; }
tbody tr:nth-child(even) { background: #fafafa; }
p.note { font-size: .82rem; color: #555; margin-top: -.8rem; max-width: 46rem; }
.agrees { color: #006d2c; font-weight: bold; }
.differs { color: #b30000; font-weight: bold; }
.tie { color: #7a5c00; font-weight: bold; }
.warn { color: #b30000; }
ul.links li { margin: .1rem 0; }
@media print {
  body { max-width: none; margin: 0; font-size: 10pt; }
  .scroll { overflow: visible; }
  table { font-size: 7pt; }
  th, td { padding: .1rem .3rem; }
  th { white-space: normal; }
  figure { break-inside: avoid; }
  a { color: inherit; text-decoration: none; }
}
"""


def _inline(text: str) -> str:
    """Escape; `code` spans become <code>."""
    parts = re.split(r"`([^`]*)`", str(text))
    return "".join(f"<code>{html.escape(p)}</code>" if i % 2 else html.escape(p)
                   for i, p in enumerate(parts))


def _cell(c) -> tuple[str, str | None]:
    if isinstance(c, tuple):
        return str(c[0]), c[1]
    return str(c), None


def header_cells(t: TableBlock) -> list:
    """Column headers with their unit: 'SD (deg)'; no unit where it is in the row's unit
    column ('→ unit') or where the quantity is a plain number ('1')."""
    return [f"{c} ({u})" if u and u != "1" and not u.startswith("→") else c
            for c, u in zip(t.columns, t.units, strict=True)]


def _html_table(t: TableBlock) -> str:
    out = []
    if t.title:
        out.append(f'<p class="tt">{_inline(t.title)}</p>')
    out.append('<div class="scroll"><table>')
    num = t.numeric
    out.append("<thead><tr>" + "".join(
        f'<th{" class=n" if n else ""}>{html.escape(h)}</th>'
        for h, n in zip(header_cells(t), num, strict=True)) + "</tr>")
    out.append("</thead><tbody>")
    for row in t.rows:
        cells = []
        for c, n in zip(row, num, strict=True):
            text, css = _cell(c)
            cls = " ".join(x for x in ("n" if n else "", css or "") if x)
            attr = f' class="{cls}"' if cls else ""
            cells.append(f"<td{attr}>{_inline(text)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</tbody></table></div>")
    note = t.note
    if t.csv:
        note = (note + " " if note else "") + f"Download: [[{t.csv}]]."
    if note:
        text = _inline(note).replace(f"[[{t.csv}]]",
                                     f'<a href="{html.escape(t.csv or "")}">'
                                     f"{html.escape(t.csv or '')}</a>")
        out.append(f'<p class="note">{text}</p>')
    return "\n".join(out)


def render_html(doc: Document) -> str:
    body = []
    for b in doc.blocks:
        if isinstance(b, Heading):
            a = f' id="{html.escape(b.anchor)}"' if b.anchor else ""
            body.append(f"<h{b.level}{a}>{_inline(b.text)}</h{b.level}>")
        elif isinstance(b, Para):
            c = f' class="{b.css}"' if b.css else ""
            body.append(f"<p{c}>{_inline(b.text)}</p>")
        elif isinstance(b, Code):
            body.append(f"<pre><code>{html.escape(b.text)}</code></pre>")
        elif isinstance(b, Bullets):
            body.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Links):
            body.append('<ul class="links">' + "".join(
                f'<li><a href="{html.escape(h)}">{html.escape(t)}</a>'
                f'{" — " + _inline(n) if n else ""}</li>' for t, h, n in b.items) + "</ul>")
        elif isinstance(b, FigureBlock):
            w = f' width="{int(b.width_px)}"' if b.width_px else ""
            body.append(
                f'<figure id="fig{b.number}"><a href="{html.escape(b.png)}">'
                f'<img src="{html.escape(b.png)}"{w} alt="{html.escape(b.alt or b.caption)}">'
                f"</a><figcaption><b>Figure {b.number}.</b> {_inline(b.caption)} "
                f'(<a href="{html.escape(b.png)}">PNG</a>, '
                f'<a href="{html.escape(b.pdf)}">PDF</a>)</figcaption></figure>')
        elif isinstance(b, TableBlock):
            body.append(_html_table(b))
        else:  # pragma: no cover - programming error
            raise TypeError(f"unknown block {b!r}")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
            f"<title>{html.escape(doc.title)}</title>\n<style>{CSS}</style>\n</head>\n"
            "<body>\n" + "\n".join(body) + "\n</body>\n</html>\n")


# ---------------------------------------------------------------------------------------
# Markdown


def _md_escape(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _md_table(t: TableBlock) -> str:
    out = []
    if t.title:
        out.append(f"**{t.title}**\n")
    # "→ unit" (the unit is in that column of the row) needs no header note.
    head = header_cells(t)
    out.append("| " + " | ".join(_md_escape(h) for h in head) + " |")
    out.append("|" + "|".join("---:" if n else "---" for n in t.numeric) + "|")
    for row in t.rows:
        out.append("| " + " | ".join(_md_escape(_cell(c)[0]) for c in row) + " |")
    note = t.note
    if t.csv:
        note = (note + " " if note else "") + f"Download: [{t.csv}]({t.csv})."
    if note:
        out.append(f"\n{note}")
    return "\n".join(out)


def render_markdown(doc: Document) -> str:
    out = []
    for b in doc.blocks:
        if isinstance(b, Heading):
            out.append(f"{'#' * b.level} {b.text}")
        elif isinstance(b, Para):
            out.append(b.text)
        elif isinstance(b, Code):
            out.append(f"```\n{b.text}\n```")
        elif isinstance(b, Bullets):
            out.append("\n".join(f"- {i}" for i in b.items))
        elif isinstance(b, Links):
            out.append("\n".join(f"- [{t}]({h})" + (f" — {n}" if n else "")
                                 for t, h, n in b.items))
        elif isinstance(b, FigureBlock):
            out.append(f"![Figure {b.number}]({b.png})\n\n**Figure {b.number}.** {b.caption} "
                       f"([PNG]({b.png}), [PDF]({b.pdf}))")
        elif isinstance(b, TableBlock):
            out.append(_md_table(b))
        else:  # pragma: no cover
            raise TypeError(f"unknown block {b!r}")
    return "\n\n".join(out) + "\n"


def key_value_table(title: str, pairs: Sequence[tuple], note: str = "") -> TableBlock:
    """Two-column table (quantity, value) with the unit in a third column."""
    rows = [[str(k), fmt(v) if not isinstance(v, str) else v, u] for k, v, u in pairs]
    return TableBlock(title, ["quantity", "value", "unit"], ["", "", ""], rows,
                      [False, False, False], note)
