"""``Page``: the report of one study while it is being written.

A study kind's ``report`` function gets a Page and adds its sections to it: headings,
paragraphs, tables and figures. ``figure`` draws and saves a figure (PNG for the page,
PDF for papers) and adds it with its number and caption; a figure that fails to draw
does not lose the run (the failure is written on the page, returned under "warnings"
and printed to stderr with its traceback).
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable, Mapping
from pathlib import Path

from . import figures as F
from . import saving
from .html import (
    Bullets,
    Document,
    FigureBlock,
    Heading,
    Links,
    Para,
    TableBlock,
    frame_table,
    render_html,
    render_markdown,
)

DISPLAY_PPI = 144


class Page:
    """The document of a report, the figures written for it and the tables it shows.

    out: the result folder (figures go to ``out/figures``); tables: the study's CSV tables
    by name, so a section can show one (``data_table``) and the rest are listed at the end.
    """

    def __init__(self, out: Path, title: str, tables: Mapping | None = None,
                 study: str | None = None):
        self.out = Path(out)
        self.study = study
        self.tables = dict(tables or {})
        self.doc = Document(title)
        self.figures: list[str] = []
        self.warnings: list[str] = []
        self.shown_tables: set[str] = set()
        self.sections: list[tuple[str, str]] = []
        self.pages: list[str] = []
        self._pending: list = []  # (stem, FigureBlock, wait) being written

    def add(self, *blocks) -> None:
        self.doc.add(*blocks)

    def section(self, title: str, anchor: str) -> None:
        """A level-2 heading, listed in the contents."""
        self.sections.append((title, anchor))
        self.doc.add(Heading(title, 2, anchor))

    def heading(self, text: str, level: int = 3) -> None:
        self.doc.add(Heading(text, level))

    def para(self, text: str, css: str | None = None) -> None:
        self.doc.add(Para(text, css))

    def bullets(self, items) -> None:
        self.doc.add(Bullets([str(i) for i in items]))

    def links(self, items) -> None:
        """A list of links: [(text, href, note)]."""
        self.doc.add(Links(list(items)))

    def write_page(self, name: str, text: str) -> None:
        """Write another page of the report (e.g. map.html) beside index.html."""
        (self.out / name).write_text(text, encoding="utf-8")
        self.pages.append(name)

    def table(self, block: TableBlock) -> None:
        self.doc.add(block)

    def figure(self, stem: str, build: Callable, caption: str, alt: str = "") -> None:
        """Draw ``build()``, save it as figures/<stem>.png and .pdf (in a worker process
        when the run has them, ``saving``) and add it with its caption (which names the
        study). Its number and display width are set by ``finish_figures``."""
        if self.study:
            caption = f"{caption.rstrip()} Study `{self.study}`."
        folder = self.out / "figures"
        try:
            fig = build()
            folder.mkdir(parents=True, exist_ok=True)
            wait = saving.save(fig, folder / stem)
        except Exception as exc:  # a failed figure must not lose the run
            self._failed(stem, exc)
            return
        block = FigureBlock(0, f"figures/{stem}.png", f"figures/{stem}.pdf", caption, alt)
        self.doc.add(block)
        self._pending.append((stem, block, wait))

    def _failed(self, stem: str, exc: BaseException, block=None) -> None:
        msg = f"figure {stem} could not be drawn: {type(exc).__name__}: {exc}"
        self.warnings.append(msg)
        print(f"errorlab report: {msg}\n{traceback.format_exc()}", file=sys.stderr)
        para = Para(f"[{msg}]", css="warn")
        if block is None:
            self.doc.add(para)
        else:
            at = next(i for i, b in enumerate(self.doc.blocks) if b is block)
            self.doc.blocks[at] = para

    def finish_figures(self) -> None:
        """Wait for the figures being written; number those written in page order, set
        their display width, and put a failure in place of any that could not be."""
        pending, self._pending = self._pending, []
        for stem, block, wait in pending:
            try:
                wait()
            except Exception as exc:
                self._failed(stem, exc, block)
                continue
            self.figures += [block.png, block.pdf]
            # Shown at 144 px per inch, so 7.5 pt text reads like the page's own text.
            block.width_px = round(F.png_width_px(self.out / block.png) * DISPLAY_PPI / F.DPI)
        number = 0
        for block in self.doc.blocks:
            if isinstance(block, FigureBlock):
                number += 1
                block.number = number

    def data_table(self, name: str, title: str = "", note: str = "",
                   max_rows: int = 40) -> None:
        """Show the study's table ``name`` (its first ``max_rows`` rows)."""
        if name not in self.tables:
            return
        self.shown_tables.add(name)
        self.doc.add(frame_table(title or f"Table `{name}`", self.tables[name],
                                 csv=f"{name}.csv", max_rows=max_rows, note=note))

    def contents(self, at: int) -> None:
        """Insert the list of sections at block ``at`` (when there are more than two)."""
        if len(self.sections) > 2:
            self.doc.blocks.insert(at, Links([(t, f"#{a}", "") for t, a in self.sections]))

    def write(self) -> dict:
        """Write index.html and index.md (once the figures are written); return what
        was written."""
        self.finish_figures()
        (self.out / "index.html").write_text(render_html(self.doc), encoding="utf-8")
        (self.out / "index.md").write_text(render_markdown(self.doc), encoding="utf-8")
        written = {"figures": self.figures, "html": "index.html", "markdown": "index.md"}
        if self.pages:
            written["pages"] = self.pages
        if self.warnings:
            written["warnings"] = self.warnings
        return written
