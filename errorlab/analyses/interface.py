"""The interface of a study kind, and the registry of kinds.

A kind is one module under ``errorlab/analyses/`` that builds an ``Analysis``: a tuple
of plain functions, as optax builds a ``GradientTransformation``. The study parser, the
runner, the report and the command line know kinds only through it, so adding a kind
touches one module (``register`` it; ``tests/test_kind_interface.py`` does that with a
toy kind and runs it from a study file to summary.json and index.html).

The life of a study of kind K, and the function of K that does each step:

1. parse: ``study.parse_study`` checks the shared tables (study, scenario, sources,
   correlation, the ``analysis`` keys in ``K.analysis_keys``), refuses tables K does not
   use (``K.tables`` and ``K.shared``), and calls ``K.parse(context)`` for K's own
   tables and checks; it returns K's typed config (``Study.config``).
2. ``K.estimate(study)``: the model evaluations and memory a run needs (``Cost``), for
   the resource limits checked at parse time.
3. ``K.run(study, progress)``: the computation; returns K's typed result.
4. ``K.summary(study, result)``: K's blocks of summary.json (typed values; the runner
   converts them to JSON once, when it writes); ``K.tables(study, result)``: its CSV
   tables (pandas DataFrames).
5. ``K.report(page, study, result)``: K's report sections and figures;
   ``K.run_rows(study, result)``: its rows of the report's "Run" table (a row labelled
   as one of the table's own rows, e.g. "targets", replaces that row).
6. ``K.lines(study, result)``: what ``errorlab run`` prints.

Composition replaces shared branches: the tolerance kind calls the Monte Carlo kind's
``parse`` and ``run``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

from ..errors import InputError


class Cost(NamedTuple):
    """What a run of a study needs: model evaluations (sample x target) and the peak
    memory [bytes] of what it holds at once, with the keys that set each (named when a
    limit refuses the study)."""

    evaluations: int
    memory_bytes: int
    memory_what: str = "a chunk of samples is held in memory"
    memory_key: str = "analysis.chunk_size"
    time_key: str = "analysis.samples"
    shapes: str = ""  # the compiled shapes, in words (errorlab check prints them)


class Analysis(NamedTuple):
    kind: str
    summary_line: str  # one line: what the kind answers (README, errorlab new)
    tables: Mapping[str, Any]  # its own top-level TOML tables: name -> fields (or None)
    shared: frozenset  # tables of other kinds or shared ones it reads
    analysis_keys: frozenset  # keys of [analysis] it reads
    parse: Callable  # (Context) -> config
    estimate: Callable  # (Study) -> Cost
    run: Callable  # (Study, progress: bool) -> result
    summary: Callable  # (Study, result) -> dict of summary.json blocks
    tables_of: Callable  # (Study, result) -> {name: DataFrame}
    report: Callable  # (Page, Study, result) -> None
    run_rows: Callable  # (Study, result) -> [(label, value, unit)]
    lines: Callable  # (Study, result) -> [str]

    @property
    def uses(self) -> frozenset:
        """Every top-level table a study of this kind may hold, besides study, scenario
        and analysis."""
        return frozenset(self.tables) | self.shared


_KINDS: dict[str, Analysis] = {}


def register(analysis: Analysis) -> Analysis:
    """Add a kind (a module calls this once, at import)."""
    if analysis.kind in _KINDS and _KINDS[analysis.kind] is not analysis:
        raise ValueError(f"study kind {analysis.kind!r} is registered twice")
    _KINDS[analysis.kind] = analysis
    return analysis


def unregister(kind: str) -> None:
    """Remove a kind (tests that register a toy kind clean up with this)."""
    _KINDS.pop(kind, None)


def kinds() -> dict[str, Analysis]:
    """Every registered kind: the shipped ones in ``builtin.ORDER``, then the others in
    registration order."""
    from . import builtin  # registers montecarlo, linear, ...

    shipped = {k: _KINDS[k] for k in builtin.ORDER if k in _KINDS}
    return shipped | {k: a for k, a in _KINDS.items() if k not in shipped}


def get(kind: str) -> Analysis:
    known = kinds()
    if kind not in known:
        raise InputError(f"study.kind = {kind!r} is not allowed (allowed: "
                         f"{' / '.join(known)})")
    return known[kind]


def defined_tables() -> dict[str, str]:
    """Top-level table name -> the kind that defines it."""
    out = {}
    for k in kinds().values():
        for name in k.tables:
            out.setdefault(name, k.kind)
    return out


def no_rows(study, result) -> list:
    return []


def no_lines(study, result) -> list:
    return []
