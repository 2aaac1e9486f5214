"""Study files: the TOML schema, validated once at the boundary into frozen objects.

Everything is checked here, before any work: the shape and type of every table and key,
physical ranges of the geometry (and of every sweep value and distribution that changes
it), the tables and keys each kind uses, and the resources a run would take. Every error
is one line (``InputError``) naming the file, the full key, the value and what is
allowed.

This module parses what every kind shares - ``[study]``, ``[scenario]``, ``[sources]``,
``[correlation]`` and ``[analysis]`` - and hands the rest to the kind
(``errorlab.analyses``: ``Analysis.parse`` gets a ``Context``). ``SCHEMA`` and the kinds'
tables are the single source of truth: the README's table of keys is
``schema_markdown()``, and a test checks that the README holds it.

The package, one table per module: ``scenario`` (the geometry and its physical ranges),
``sourcespecs`` (sources and correlation), ``limits`` (``[analysis]`` and the resource
limits), ``docs`` (the README's tables).
"""

from __future__ import annotations

import dataclasses
import re
import stat
import tomllib
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from ..errors import InputError
from ..model.workflow import Scenario
from ..schema import (
    Field,
    Text,
    as_table,
    check_table,
    reject,
    shown,
    shown_text,
    suggest,
    unknown_key,
)
from ..sources import Correlation
from .calibrated import CALIBRATED, apply_calibrated
from .limits import (
    ANALYSIS,
    BYTES_PER_ROW,
    LONG_RUN_S,
    MAX_CHUNK,
    MAX_SAMPLES,
    MEMORY_LIMIT_BYTES,
    ROWS_PER_S,
    analysis_key,
    check_resources,
    parse_analysis,
)
from .scenario import (
    FUNCTION1_SOURCES,
    MAX_TARGETS,
    SCENARIO,
    laterality_of,
    parse_scenario,
    unused_without_image,
)
from .sourcespecs import (
    CORRELATION_SCHEMA,
    DISTRIBUTION_KEYS,
    SourceSpec,
    parse_correlation,
    parse_sources,
    unknown_source,
)

# A study with the most targets allowed is about 30 kB; anything much larger is not one.
MAX_STUDY_BYTES = 2**20
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")


def valid_name(s: str) -> bool:
    """A study or variant name that is safe as a folder name."""
    return bool(_NAME.fullmatch(s)) and s not in (".", "..")


NAME_TEXT = ("a name of 1-100 letters, digits, '.', '_' or '-', starting with a letter or "
             "digit (it names the output folder)")
# The shipped kinds in builtin.ORDER (tests/test_kind_interface.py checks the list; not
# imported here: loading a study must not import every kind's module)
KIND_TEXT = ("a study kind (montecarlo / linear / map / sobol / sweep / tolerance / "
             "calibration / design, or a registered one)")
STUDY: dict[str, Field] = {
    "name": Text("study name (defaults to the file name)", pattern=valid_name,
                 pattern_text=NAME_TEXT),
    "kind": Text("the analysis to run (one of the kinds below)", "montecarlo",
                 max_length=100, pattern_text=KIND_TEXT),
    "description": Text("one paragraph for the report", ""),
}

# Every shared table's fields, by section (the kinds' own tables are theirs).
SCHEMA: dict[str, dict[str, Field]] = {"study": STUDY, **SCENARIO, **ANALYSIS,
                                       "calibrated": CALIBRATED}
SHARED_TABLES = ("study", "scenario", "sources", "correlation", "analysis", "calibrated")


def source_specs(path: str, section: str, table, scenario: Scenario, kind) -> dict:
    """``{name: SourceSpec}`` of a sources table (``[sources]``, a variant's)."""
    return parse_sources(path, section, table, scenario, kind)


@dataclasses.dataclass(frozen=True)
class Study:
    """A validated study: what to run, on which scenario, with which sources.

    ``analysis`` holds every ``[analysis]`` key the kind reads, at its value or default
    (``thresholds``: {output: [t, ...]}); ``config`` is the kind's own typed config
    (``Analysis.parse``); ``notes`` are one-line remarks for the user (old names)."""

    path: str
    name: str
    kind: str
    description: str
    scenario: Scenario
    sources: dict  # {name: SourceSpec}
    correlation: Correlation | None
    analysis: dict
    config: Any
    raw: str  # the file's text, copied into the output
    notes: tuple = ()
    laterality: str = "right"  # scenario.eye.laterality (the scenario is mirrored for left)

    def distributions(self) -> dict:
        return {n: s.distribution for n, s in self.sources.items()}

    @property
    def n_targets(self) -> int:
        return int(np.asarray(self.scenario.targets_deg).shape[0])

    @property
    def analysis_kind(self):
        """The ``errorlab.analyses.Analysis`` of this study's kind."""
        from ..analyses.interface import get

        return get(self.kind)


class Context(NamedTuple):
    """What a kind's ``parse`` gets: the document and the shared tables, validated."""

    path: str
    data: dict
    analysis_kind: Any  # the kind's Analysis
    scenario: Scenario
    sources: dict
    correlation: Correlation | None
    analysis: dict
    overrides: dict | None
    notes: list  # one-line remarks for the user (old names); a kind may add to them

    def table(self, name: str) -> Any:
        """The raw TOML table ``name`` ({} if absent)."""
        return self.data.get(name, {})


# --- reading -----------------------------------------------------------------------------

def load_study(path: str | Path, overrides: dict | None = None, *,
               allow_long: bool = False) -> Study:
    """Read and validate a study file; ``overrides`` replace analysis keys (CLI flags,
    named '--KEY' in errors). A run estimated above LONG_RUN_S is refused unless
    ``allow_long``."""
    path = Path(path)
    shown_path = shown_text(str(path))
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise InputError(f"{shown_path}: no such study file") from None
    except OSError as exc:
        raise InputError(f"{shown_path}: cannot read the study file ({exc.strerror})") from None
    if stat.S_ISDIR(mode):
        raise InputError(f"{shown_path}: is a folder, not a study file (allowed: a .toml file)")
    if not stat.S_ISREG(mode):  # a FIFO or a device would block or never end
        raise InputError(f"{shown_path}: is not a regular file (allowed: a .toml file)")
    try:
        with open(path, "rb") as f:
            raw = f.read(MAX_STUDY_BYTES + 1)
    except OSError as exc:
        raise InputError(f"{shown_path}: cannot read the study file ({exc.strerror})") from None
    if len(raw) > MAX_STUDY_BYTES:
        raise InputError(f"{shown_path}: is larger than {MAX_STUDY_BYTES // 2**20} MiB "
                         "(allowed: a study file; the largest table it may hold is "
                         f"{MAX_TARGETS} targets)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{shown_path}: not a UTF-8 text file (byte {exc.start}: a study "
                         "is UTF-8 TOML)") from None
    text = text.removeprefix("\ufeff")  # a byte-order mark is not TOML, but harmless
    if "\x00" in text:
        raise InputError(f"{shown_path}: not a text file (it holds NUL bytes; a study is "
                         "UTF-8 TOML)")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{shown_path}: not valid TOML ({exc})") from None
    except RecursionError:
        raise InputError(f"{shown_path}: not valid TOML for a study (arrays or tables "
                         "nested too deeply)") from None
    return parse_study(data, shown_path, text, overrides, allow_long=allow_long)


def parse_study(data: dict, path: str = "<study>", text: str = "",
                overrides: dict | None = None, *, allow_long: bool = True) -> Study:
    """Validate a parsed TOML document into a ``Study`` (see ``load_study``)."""
    from ..analyses import interface

    kinds = interface.kinds()
    st = check_table(path, "study", data.get("study", {}), SCHEMA["study"])
    if st["kind"] not in kinds:
        raise reject(path, "study.kind", st["kind"],
                     suggest(st["kind"], list(kinds)) + " / ".join(kinds))
    top = list(dict.fromkeys(list(SHARED_TABLES) + [t for k in kinds.values()
                                                    for t in k.tables]))
    for k, v in data.items():
        if k not in top:
            raise unknown_key(path, k, v, k, top)
    kind = kinds[st["kind"]]
    _check_kind_tables(path, kind, kinds, data)
    notes: list[str] = []
    scenario = parse_scenario(path, as_table(path, "scenario", data.get("scenario", {})))
    sources = parse_sources(path, "sources", data.get("sources", {}), scenario, kind)
    sources = apply_calibrated(path, data.get("calibrated"), sources, notes)
    correlation = parse_correlation(path, data, sources)
    analysis = parse_analysis(path, kind, data.get("analysis", {}), overrides, scenario, notes)
    if "sources" in kind.uses and not any(s.distribution.random for s in sources.values()):
        raise InputError(f"{path}: sources: no random source for kind = {kind.kind} "
                         "(allowed: at least one source with sd > 0 or a range)")
    ctx = Context(path, data, kind, scenario, sources, correlation, analysis, overrides, notes)
    config = kind.parse(ctx)
    # Without study.name, the file name in the characters a folder name takes.
    name = st["name"] or re.sub(r"[^A-Za-z0-9._-]", "_", Path(path).stem).strip("._-")[:100]
    name = name or "study"
    study = Study(path=path, name=name, kind=kind.kind, description=st["description"],
                  scenario=scenario, sources=sources, correlation=correlation, analysis=analysis,
                  config=config, raw=text, notes=tuple(notes),
                  laterality=laterality_of(data.get("scenario", {})))
    check_resources(study, kind.estimate(study), overrides, allow_long=allow_long)
    return study


def _check_kind_tables(path: str, kind, kinds: dict, data: dict) -> None:
    for section, value in data.items():
        if section in ("study", "scenario", "analysis") or section in kind.uses:
            continue
        users = [k.kind for k in kinds.values() if section in k.uses]
        raise InputError(f"{path}: {section} = {shown(value)} is not used by kind = "
                         f"{kind.kind} (allowed: only with kind = {' / '.join(users)}; "
                         "remove it)")
    analysis = data.get("analysis", {})
    if isinstance(analysis, dict):
        for key, value in analysis.items():
            known = key in ANALYSIS["analysis"] or key == "thresholds"
            if known and key not in kind.analysis_keys:
                users = [k.kind for k in kinds.values() if key in k.analysis_keys]
                raise InputError(
                    f"{path}: analysis.{key} = {shown(value)} is not used by kind = "
                    f"{kind.kind} (allowed: only with kind = {' / '.join(users) or 'none'};"
                    " remove it)")


# --- scenario ----------------------------------------------------------------------------


__all__ = ["BYTES_PER_ROW", "CORRELATION_SCHEMA", "DISTRIBUTION_KEYS", "FUNCTION1_SOURCES",
           "LONG_RUN_S", "MAX_CHUNK", "MAX_SAMPLES", "MAX_TARGETS", "MEMORY_LIMIT_BYTES",
           "NAME_TEXT", "ROWS_PER_S", "SCHEMA", "Context", "SourceSpec", "Study",
           "analysis_key", "check_resources", "load_study", "parse_study", "source_specs",
           "unknown_source", "unused_without_image", "valid_name"]


def schema_markdown() -> str:
    from .docs import schema_markdown as md

    return md()


def kinds_markdown() -> str:
    from .docs import kinds_markdown as md

    return md()
