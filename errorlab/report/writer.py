"""``write_report``: the parts every study's report has - the header (study, command,
run), the inputs (error sources, nominal plan), the remaining tables and the list of
files - around the sections of the study's kind (``Analysis.report``, given a ``Page``).
"""

from __future__ import annotations

from pathlib import Path

from .html import Bullets, Code, Heading, Links, Para, TableBlock, fmt, key_value_table
from .page import Page
from .sections import source_rows, targets_text


def _header(page: Page, study, header, result, command: str | None) -> None:
    kind = study.analysis_kind
    page.add(Heading(study.name, 1))
    page.para(f"errorlab study of kind `{study.kind}` · errorlab {header.errorlab_version} · "
              f"study file `{study.path}`", css="meta")
    if study.description:
        page.para(study.description)
    if command:
        page.add(Para("Command that produced this report:"), Code(command))
    rows = [("targets", study.n_targets, ""),
            ("target directions (θ, φ)", targets_text(study.scenario.targets_deg), "deg")]
    if "sources" in kind.uses:
        random = sum(s.distribution.random for s in study.sources.values())
        rows.append(("error sources named", len(study.sources), f"{random} random"))
    own = list(kind.run_rows(study, result))
    # a kind's row under one of these labels replaces it where it stands (the design
    # kind's region grid instead of the scenario's targets)
    replaces = {r[0]: r for r in own if r[0] in {row[0] for row in rows}}
    rows = [replaces.get(row[0], row) for row in rows]
    rows += [r for r in own if r[0] not in replaces]
    page.table(key_value_table("Run", rows))


def _inputs(page: Page, study, header) -> None:
    page.section("Inputs", "inputs")
    if header.sources:
        page.table(TableBlock(
            "Error sources", ["source", "unit", "seed error", "side", "distribution", "SD",
                              "meaning"],
            ["", "", "", "", "→ unit", "→ unit", ""], source_rows(header.sources),
            [False, False, True, False, False, True, False],
            note="Sources not named are fixed at 0. seed error: the number (1)-(7) of the "
                 "seed's Discussion."))
    plan = header.nominal_plan._asdict()
    scal = [(k, v if not isinstance(v, list) else ", ".join(fmt(x) for x in v),
             "deg" if k.endswith("_deg") else "mm" if k.endswith("_mm") else "")
            for k, v in plan.items() if k != "targets"]
    page.table(key_value_table("Nominal plan (no errors)", scal))
    targets = header.nominal_plan.targets
    cols = list(targets[0]._fields)
    units = ["deg" if c.endswith("_deg") else "mm" if c.endswith("_mm") else "" for c in cols]
    page.table(TableBlock("Nominal joint targets", cols, units,
                          [[fmt(v) for v in t] for t in targets],
                          [isinstance(v, float) for v in targets[0]]))


def _remaining_tables(page: Page) -> None:
    rest = [n for n in page.tables if n not in page.shown_tables and n != "samples"]
    if rest:
        page.section("Tables", "tables")
        for n in rest:
            page.data_table(n)


def _files(page: Page) -> None:
    page.section("Files", "files")
    items = [(f"{n}.csv", f"{n}.csv", f"{len(df)} rows × {len(df.columns)} columns")
             for n, df in page.tables.items()]
    items += [("summary.json", "summary.json", "every number of this report"),
              ("study.toml", "study.toml", "the study file as run")]
    page.add(Links(items))


def write_report(out_dir: Path, study, header, result, tables: dict,
                 command: str | None = None) -> dict:
    """Write index.html, index.md and figures/*.png|pdf of a study into ``out_dir``.

    header: the study's ``analyses.common.Header``; result: its kind's typed result.
    Returns {"figures": [relative paths], "html": "index.html", "markdown": "index.md"}
    (and "warnings": [...] if a figure could not be drawn).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    page = Page(out, f"errorlab: {study.name}", tables, study=study.name)
    _header(page, study, header, result, command)
    contents_at = len(page.doc.blocks)
    try:
        study.analysis_kind.report(page, study, result)
        _inputs(page, study, header)
        _remaining_tables(page)
        _files(page)
    except BaseException:
        # The folder is about to be removed: no worker may still be writing into it.
        page.finish_figures()
        raise
    page.contents(contents_at)
    page.finish_figures()
    if page.warnings:
        page.doc.blocks.insert(contents_at, Bullets([f"Warning: {w}" for w in page.warnings]))
    return page.write()
