"""Study files: the TOML schema, validated once at the boundary into frozen objects.

Everything is checked here, before any work: the shape and type of every table and key,
physical ranges of the geometry (and of every sweep value and distribution that changes
it), the keys each kind uses, and the resources a run would take. Every error is one line
(``InputError``) naming the file, the full key, the value and what is allowed. ``SCHEMA``
is the single source of truth: the README's table of keys is ``schema_markdown()``, and a
test checks that the README holds it.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .errors import InputError
from .model.execute import Instrument
from .model.eye import EyeGeometry, FundusImage
from .model.plan import PlannerConfig
from .model.robot import RobotModel
from .model.scene import TrocarLayout
from .model.workflow import Scenario, make_scenario
from .schema import (
    Choice,
    Field,
    Flag,
    Integer,
    Matrix,
    Names,
    Number,
    Numbers,
    Pair,
    Pairs,
    Text,
    as_table,
    check_table,
    is_number,
    markdown_rows,
    reject,
    shown,
    suggest,
    unknown_key,
)
from .sources import (
    REGISTRY,
    Correlation,
    Distribution,
    check_correlation,
    distribution_reach,
    value_range,
)

KINDS = ("montecarlo", "linear", "sweep", "sobol", "tolerance", "map")
OUTPUT_NAMES = ("theta2_deg", "theta4_deg", "depth_mm", "tip_error_mm", "tip_gap_mm",
                "visible_centre_error_mm")
EXPERIMENTS = ("function5", "whole_workflow", "silicon_phantom")

# Resource limits (README, "Study files"). Memory: a Monte Carlo chunk holds about
# BYTES_PER_ROW per sample and target on the device (measured with ru_maxrss, chunks of
# 2^14-2^18 samples x 4 targets: 630-1840 B); QMC designs and the Sobol' design are held
# in memory whole. Time: sample-targets per second of a whole run on the 2-core machine
# (``errorlab bench``: montecarlo_samples_per_s 451 000 x 4 targets, rounded down).
MAX_SAMPLES = 10**10
MAX_CHUNK = 2**20
MAX_TARGETS = 1000
MAX_MAP_POINTS = 5000
BYTES_PER_ROW = 1024
MEMORY_LIMIT_BYTES = 4 * 2**30
ROWS_PER_S = 1.0e6
LONG_RUN_S = 1800.0
MAP_POINTS_PER_CALL = 64  # fundus_map evaluates this many grid points at once

_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,99}")


def _valid_name(s: str) -> bool:
    return bool(_NAME.fullmatch(s)) and s not in (".", "..")


_NAME_TEXT = ("a name of 1-100 letters, digits, '.', '_' or '-', starting with a letter or "
              "digit (it names the output folder)")
_THETA = Number("theta", unit="deg", low=90.0, high=180.0)
_PHI = Number("phi", unit="deg", low=-360.0, high=360.0)

SCHEMA: dict[str, dict[str, Field]] = {
    "study": {
        "name": Text("study name (defaults to the file name)", pattern=_valid_name,
                     pattern_text=_NAME_TEXT),
        "kind": Choice("the analysis to run", "montecarlo", options=KINDS),
        "description": Text("one paragraph for the report", ""),
    },
    "scenario": {
        "targets_deg": Pairs("[[theta, phi], ...] on the posterior retina", unit="deg",
                             first=_THETA, second=_PHI, pair_text="[theta, phi]",
                             max_length=MAX_TARGETS),
        "centre_deg": Pair("[theta, phi] the planner centres on (default: mean direction "
                           "of the targets)", unit="deg", first=_THETA, second=_PHI,
                           pair_text="[theta, phi]"),
        "side": Choice("o'clock side of the robot and the main trocar", 3, options=(3, 9)),
        "through_image": Flag("targets are clicks that go through Function 1", False),
        "compensate_kappa": Flag("planner applies the fovea compensation", True),
    },
    "scenario.eye": {
        "radius_mm": Number("eyeball radius r", 12.1, "mm", low=8.0, high=16.0),
        "kappa_deg": Number("angle kappa", 5.0, "deg", low=-15.0, high=15.0),
        "nodal_mm": Number("nodal point from the posterior pole (< 2 radius_mm: inside "
                           "the eye)", 16.4, "mm", low=0.0, high=32.0, low_open=True),
    },
    "scenario.image": {
        "d_pixel": Number("image disc diameter D_pixel", 1000.0, "px", low=10.0, high=1e5),
        "fov_deg": Number("angle of view psi_view", 45.0, "deg", low=0.0, high=180.0,
                          low_open=True, high_open=True),
    },
    "scenario.trocars": {
        "ring_radius_mm": Number("trocar ring radius rho (< eye.radius_mm)",
                                 float(TrocarLayout().ring_radius_mm), "mm", low=0.0,
                                 high=16.0, low_open=True, high_open=True),
        "offsets_deg": Numbers("clock offsets of the trocars", [-20.0, 0.0, 20.0], "deg",
                               low=-180.0, high=180.0, low_open=True, max_length=12,
                               distinct=True),
    },
    "scenario.planner": {
        "tilt_limit_deg": Number("eye tilt limit", 10.0, "deg", low=0.0, high=45.0),
        "theta_ini_deg": Number("centre of the robot's initial tilt range", 23.0, "deg",
                                low=0.0, high=89.0),
        "theta_ini_range_deg": Number("half-width of that range", 8.0, "deg", low=0.0,
                                      high=89.0),
        "visible_half_angle_deg": Number("half-angle of the visible area", 20.0, "deg",
                                         low=0.0, high=90.0, low_open=True),
        "max_depth_mm": Number("deepest insertion", 30.0, "mm", low=0.0, high=100.0,
                               low_open=True),
        "trocar_selection": Choice("trocar choice", "nearest", options=("nearest", "soft")),
        "selection_temperature_mm": Number("temperature of the soft choice", 0.3, "mm",
                                           low=0.0, high=100.0, low_open=True),
    },
    "scenario.robot": {
        "lever_mm": Number("actuator lever L (calibrated)", RobotModel().lever_mm, "mm",
                           low=0.0, high=1000.0, low_open=True),
        "stroke_mm": Number("actuator half stroke S", 13.5, "mm", low=0.0, high=100.0,
                            low_open=True),
        "stroke_offset_mm": Number("stroke centre offset b (calibrated; |b| < stroke_mm)",
                                   RobotModel().stroke_offset_mm, "mm", low=-100.0,
                                   high=100.0, low_open=True, high_open=True),
        "grid_step_mm": Number("grid step of the initial-position search (<= stroke_mm)",
                               0.1, "mm", low=0.0, high=100.0, low_open=True),
        "initial_position": Choice("initial-position search", "grid",
                                   options=("grid", "exact")),
    },
    "scenario.instrument": {
        "length_mm": Number("instrument length (Eq. (error2))", 35.0, "mm", low=0.0,
                            high=200.0, low_open=True),
        "insert_mm": Number("insertion depth at the bend (Eq. (error2); < length_mm)",
                            20.0, "mm", low=0.0, high=200.0, low_open=True),
    },
    "analysis": {
        "samples": Integer("Monte Carlo samples (sobol: base samples N; map: per point)",
                           100_000, low=2, high=MAX_SAMPLES),
        "seed": Integer("random seed", 0, low=0, high=2**63 - 1),
        "sampler": Choice("sampling method", "random", options=("random", "sobol", "lhs")),
        "chunk_size": Integer("samples per compiled call (chunk_size x targets <= 2^22: "
                              "about 1 kB each)", 16384, low=1, high=MAX_CHUNK),
        "quantiles": Numbers("reported quantiles", [0.05, 0.5, 0.95], low=0.0, high=1.0,
                             low_open=True, high_open=True, max_length=99, distinct=True),
        "keep_samples": Flag("write every sample (samples.csv; <= 2e6 rows)", False),
        "compare_linear": Flag("also run the linearised propagation", True),
        "bootstrap": Integer("bootstrap resamples (sobol; 0: no intervals)", 200, low=0,
                             high=10_000),
        "convergence": Flag("error of the mean vs N for random/sobol/lhs", False),
    },
    "analysis.thresholds": {
        name: Numbers(f"P(|{name}| <= t), t in the output's unit", low=0.0, low_open=True,
                      max_length=20)
        for name in OUTPUT_NAMES},
    "compare": {
        "experiment": Choice("seed experiment to set beside", options=EXPERIMENTS),
    },
    "map": {
        "theta_max_deg": Number("largest angle from the posterior pole", 40.0, "deg",
                                low=0.0, high=90.0, low_open=True),
        "theta_step_deg": Number("grid step of that angle", 5.0, "deg", low=0.0, high=90.0,
                                 low_open=True),
        "phi_step_deg": Number("grid step of the clock angle phi", 15.0, "deg", low=0.0,
                               high=360.0, low_open=True),
        "threshold_mm": Number("tip error tolerance for P(reach)", 1.0, "mm", low=0.0,
                               low_open=True),
    },
    "tolerance": {
        "output": Choice("the output the spec bounds", "tip_error_mm", options=OUTPUT_NAMES),
        "outputs": Names("several outputs bounded together (all must hold; instead of "
                         "output)", options=OUTPUT_NAMES, max_length=len(OUTPUT_NAMES)),
        "limit": Number("|output| <= limit, in the output's unit ...", 1.0, low=0.0,
                        low_open=True),
        "limits": Numbers("one limit per entry of outputs (instead of limit)", low=0.0,
                          low_open=True, max_length=len(OUTPUT_NAMES)),
        "probability": Number("... with at least this probability", 0.95, low=0.0,
                              high=1.0, low_open=True, high_open=True),
        "allocation": Choice("how to share the budget", "equal", options=("equal", "cost")),
        "verify_samples": Integer("Monte Carlo samples per verification", 20000, low=1024,
                                  high=10**8),
        "specs": Pairs("[[limit, probability], ...] several specs to allocate (instead of "
                       "limit(s) and probability)",
                       first=Number("limit", low=0.0, low_open=True),
                       second=Number("probability", low=0.0, high=1.0, low_open=True,
                                     high_open=True),
                       pair_text="[limit, probability]", max_length=10),
    },
}
CORRELATION_SCHEMA: dict[str, Field] = {
    "sources": Names("random sources of the study", options=tuple(REGISTRY), min_length=2,
                     max_length=len(REGISTRY), options_text="source names"),
    "matrix": Matrix("symmetric, unit diagonal, positive definite (a Gaussian copula)"),
}
DISTRIBUTION_KEYS = {"normal": ("mean", "sd"), "uniform": ("low", "high"),
                     "truncnormal": ("mean", "sd", "low", "high"), "fixed": ("value",)}
_TOP = ("study", "scenario", "sources", "correlation", "analysis", "sweep", "compare",
        "tolerance", "map", "variants")
_SCENARIO_SUBTABLES = ("eye", "image", "trocars", "planner", "robot", "instrument")

# The tables and analysis keys each kind reads; anything else in a study is an error,
# so that no key is silently ignored.
_MC_KEYS = ("samples", "seed", "sampler", "chunk_size", "quantiles", "keep_samples",
            "compare_linear", "convergence", "thresholds")
KIND_USES: dict[str, tuple[frozenset, frozenset]] = {
    "montecarlo": (frozenset({"sources", "correlation", "compare", "variants"}),
                   frozenset(_MC_KEYS)),
    "linear": (frozenset({"sources", "correlation", "compare"}), frozenset()),
    "sweep": (frozenset({"sweep"}), frozenset()),
    "sobol": (frozenset({"sources", "correlation"}),
              frozenset({"samples", "seed", "bootstrap"})),
    "tolerance": (frozenset({"sources", "correlation", "compare", "tolerance"}),
                  frozenset(_MC_KEYS)),
    "map": (frozenset({"sources", "correlation", "map"}), frozenset({"samples", "seed"})),
}


@dataclasses.dataclass(frozen=True)
class SourceSpec:
    distribution: Distribution
    cost: float = 1.0  # relative cost of tightening (tolerance.allocation = "cost")
    cost_given: bool = False


@dataclasses.dataclass(frozen=True)
class Study:
    """A validated study: what to run, on which scenario, with which sources."""

    path: str
    name: str
    kind: str
    description: str
    scenario: Scenario
    sources: dict  # {name: SourceSpec}
    correlation: Correlation | None
    analysis: dict
    thresholds: dict
    sweep: dict  # {source: [values]}
    compare: str | None
    tolerance: dict
    fundus_map: dict
    variants: dict  # {name: {"experiment": str | None, "sources": {name: SourceSpec}}}
    raw: str  # the file's text, copied into the output

    def distributions(self) -> dict:
        return {n: s.distribution for n, s in self.sources.items()}


# --- reading -----------------------------------------------------------------------------

def load_study(path: str | Path, overrides: dict | None = None, *,
               allow_long: bool = False) -> Study:
    """Read and validate a study file; ``overrides`` replace analysis keys (CLI flags,
    named '--KEY' in errors). A run estimated above LONG_RUN_S is refused unless
    ``allow_long``."""
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not a study file (allowed: a .toml file)")
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such study file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read the study file ({exc.strerror})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file (byte {exc.start}: a study is "
                         "UTF-8 TOML)") from None
    text = text.removeprefix("\ufeff")  # a byte-order mark is not TOML, but harmless
    if "\x00" in text:
        raise InputError(f"{path}: not a text file (it holds NUL bytes; a study is UTF-8 "
                         "TOML)")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    return parse_study(data, str(path), text, overrides, allow_long=allow_long)


def parse_study(data: dict, path: str = "<study>", text: str = "",
                overrides: dict | None = None, *, allow_long: bool = True) -> Study:
    """Validate a parsed TOML document into a ``Study`` (see ``load_study``)."""
    for k, v in data.items():
        if k not in _TOP:
            raise unknown_key(path, k, v, k, _TOP)
    st = check_table(path, "study", data.get("study", {}), SCHEMA["study"])
    kind = st["kind"]
    _check_kind_tables(path, kind, data)
    scenario = _scenario(path, as_table(path, "scenario", data.get("scenario", {})))
    sources = _sources(path, "sources", data.get("sources", {}), scenario, kind)
    correlation = _correlation(path, data, sources)
    an, thresholds = _analysis(path, kind, data.get("analysis", {}), overrides, scenario)
    sweep = _sweep(path, data.get("sweep", {}), scenario)
    cmp = check_table(path, "compare", data.get("compare", {}), SCHEMA["compare"])
    tol = _tolerance(path, data.get("tolerance", {}), sources, kind)
    fmap = _map(path, data.get("map", {}))
    variants = _variants(path, data.get("variants", {}), sources, correlation, scenario, kind)

    if kind == "sweep" and not sweep:
        raise InputError(f"{path}: sweep is missing (allowed: a [sweep] table of "
                         "source = [values, ...] for kind = sweep)")
    if kind != "sweep" and not any(s.distribution.random for s in sources.values()):
        raise InputError(f"{path}: sources: no random source for kind = {kind} (allowed: "
                         "at least one source with sd > 0 or a range)")
    if kind == "sobol" and an["samples"] & (an["samples"] - 1):
        raise reject(path, _an_key("samples", overrides), an["samples"],
                     "a power of two for kind = sobol")
    # Without study.name, the file name in the characters a folder name takes.
    name = st["name"] or re.sub(r"[^A-Za-z0-9._-]", "_", Path(path).stem).strip("._-")[:100]
    name = name or "study"
    study = Study(path=path, name=name, kind=kind, description=st["description"],
                  scenario=scenario, sources=sources, correlation=correlation, analysis=an,
                  thresholds=thresholds, sweep=sweep, compare=cmp["experiment"],
                  tolerance=tol, fundus_map=fmap, variants=variants, raw=text)
    check_resources(study, overrides, allow_long=allow_long)
    return study


def _check_kind_tables(path: str, kind: str, data: dict) -> None:
    tables, an_keys = KIND_USES[kind]
    for section in ("sources", "correlation", "sweep", "compare", "tolerance", "map",
                    "variants"):
        if section in data and section not in tables:
            users = [k for k, (t, _) in KIND_USES.items() if section in t]
            raise InputError(f"{path}: {section} = {shown(data[section])} is not used by "
                             f"kind = {kind} (allowed: only with kind = {' / '.join(users)};"
                             " remove it)")
    analysis = data.get("analysis", {})
    if isinstance(analysis, dict):
        for key, value in analysis.items():
            if (key in SCHEMA["analysis"] or key == "thresholds") and key not in an_keys:
                users = [k for k, (_, a) in KIND_USES.items() if key in a]
                raise InputError(
                    f"{path}: analysis.{key} = {shown(value)} is not used by kind = {kind} "
                    f"(allowed: only with kind = {' / '.join(users)}; remove it)")


# --- scenario ----------------------------------------------------------------------------

def _scenario(path: str, data: dict) -> Scenario:
    sc = check_table(path, "scenario", data, SCHEMA["scenario"], subtables=_SCENARIO_SUBTABLES)
    sub = {s: check_table(path, f"scenario.{s}", data.get(s, {}), SCHEMA[f"scenario.{s}"])
           for s in _SCENARIO_SUBTABLES}
    if sc["targets_deg"] is None:
        raise InputError(f"{path}: scenario.targets_deg is missing (allowed: "
                         f"{SCHEMA['scenario']['targets_deg'].allowed()})")
    if not sc["through_image"]:
        given = [k for k in ("compensate_kappa", "image") if k in data] + [
            f"eye.{k}" for k in ("kappa_deg", "nodal_mm")
            if isinstance(data.get("eye"), dict) and k in data["eye"]]
        if given:
            raise _unused_without_image(path, f"scenario.{given[0]}")
    eye, tro, rob, ins = sub["eye"], sub["trocars"], sub["robot"], sub["instrument"]
    # Cross-key physical ranges (the single-key ones are in SCHEMA).
    if not eye["nodal_mm"] < 2 * eye["radius_mm"]:
        raise reject(path, "scenario.eye.nodal_mm", eye["nodal_mm"],
                     f"< 2 radius_mm = {2 * eye['radius_mm']:g} mm: the nodal point lies "
                     "inside the eye")
    if not tro["ring_radius_mm"] < eye["radius_mm"]:
        raise reject(path, "scenario.trocars.ring_radius_mm", tro["ring_radius_mm"],
                     f"< scenario.eye.radius_mm = {eye['radius_mm']:g} mm: the trocar ring "
                     "lies on the eye")
    if not abs(rob["stroke_offset_mm"]) < rob["stroke_mm"]:
        raise reject(path, "scenario.robot.stroke_offset_mm", rob["stroke_offset_mm"],
                     f"|b| < stroke_mm = {rob['stroke_mm']:g} mm")
    if not rob["grid_step_mm"] <= rob["stroke_mm"]:
        raise reject(path, "scenario.robot.grid_step_mm", rob["grid_step_mm"],
                     f"<= stroke_mm = {rob['stroke_mm']:g} mm")
    if not ins["insert_mm"] < ins["length_mm"]:
        raise reject(path, "scenario.instrument.insert_mm", ins["insert_mm"],
                     f"< length_mm = {ins['length_mm']:g} mm")
    planner = dict(sub["planner"])
    kw = dict(
        eye=EyeGeometry(**eye),
        image=FundusImage(d_pixel=sub["image"]["d_pixel"], fov_deg=sub["image"]["fov_deg"]),
        layout=TrocarLayout(ring_radius_mm=tro["ring_radius_mm"],
                            offsets_deg=tuple(tro["offsets_deg"]), side=sc["side"]),
        planner=PlannerConfig(compensate_kappa=sc["compensate_kappa"], **planner),
        robot=RobotModel(**rob),
        instrument=Instrument(**ins),
        through_image=sc["through_image"],
    )
    try:
        return make_scenario(np.asarray(sc["targets_deg"]), sc["centre_deg"], **kw)
    except ValueError as exc:  # targets imaged outside the fundus image
        raise InputError(f"{path}: scenario.targets_deg: {exc}") from None


# --- sources -----------------------------------------------------------------------------

def _sources(path: str, section: str, table, scenario: Scenario, kind: str) -> dict:
    table = as_table(path, section, table, "a table of sources (names from "
                     "'errorlab sources')")
    if len(table) > len(REGISTRY):  # pragma: no cover - names are unique keys
        raise reject(path, section, list(table), "each source at most once")
    return {n: _source_spec(path, f"{section}.{n}", n, t, scenario, kind)
            for n, t in table.items()}


def _source_spec(path: str, key: str, name: str, table, scenario: Scenario,
                 kind: str) -> SourceSpec:
    if name not in REGISTRY:
        raise _unknown_source(path, key, name)
    if name in FUNCTION1_SOURCES and not scenario.through_image:
        raise _unused_without_image(path, key)
    cost = None
    if table == "default":
        dist = REGISTRY[name].default
    else:
        table = as_table(path, key, table, 'a table {distribution = ..., ...} or "default"')
        given = dict(table)
        dkind = given.pop("distribution", "normal")
        if not isinstance(dkind, str) or dkind not in DISTRIBUTION_KEYS:
            raise reject(path, f"{key}.distribution", dkind, " / ".join(DISTRIBUTION_KEYS))
        cost = given.pop("cost", None)
        if cost is not None:
            if kind != "tolerance":
                raise InputError(f"{path}: {key}.cost = {shown(cost)} is not used by kind = "
                                 f"{kind} (allowed: only with kind = tolerance and "
                                 "allocation = cost; remove it)")
            if not is_number(cost) or cost <= 0:
                raise reject(path, f"{key}.cost", cost, "a finite number > 0")
        keys = DISTRIBUTION_KEYS[dkind]
        for k, v in given.items():
            if k not in keys:
                allowed = ", ".join(("distribution",) + keys + ("cost",))
                raise InputError(f"{path}: {key}.{k} = {shown(v)} is not used by a {dkind} "
                                 f"distribution (allowed for {dkind}: {allowed})")
            if not is_number(v):
                raise reject(path, f"{key}.{k}", v, f"a finite number in {REGISTRY[name].unit}")
        needed = [k for k in keys if k not in given and k != "mean"]
        if needed:
            raise InputError(f"{path}: {key} needs {', '.join(needed)} for a {dkind} "
                             f"distribution (in {REGISTRY[name].unit})")
        if "sd" in given and given["sd"] < 0:
            raise reject(path, f"{key}.sd", given["sd"], f"sd >= 0 (in {REGISTRY[name].unit})")
        if dkind == "truncnormal" and given["sd"] == 0:
            raise reject(path, f"{key}.sd", 0.0, "sd > 0 for a truncnormal distribution")
        if "low" in given and not given["low"] < given["high"]:
            raise reject(path, f"{key}.low", given["low"],
                         f"less than high = {given['high']:g}")
        if dkind == "truncnormal" and not given["low"] <= given.get("mean", 0.0) <= \
                given["high"]:
            raise reject(path, f"{key}.mean", given.get("mean", 0.0),
                         f"within [low, high] = [{given['low']:g}, {given['high']:g}]")
        dist = Distribution(dkind, **{k: float(v) for k, v in given.items()})
    _check_reach(path, key, name, dist, scenario)
    return SourceSpec(dist, 1.0 if cost is None else float(cost), cost is not None)


FUNCTION1_SOURCES = ("kappa_deg", "d_pixel_percent")


def _unused_without_image(path: str, key: str) -> InputError:
    return InputError(f"{path}: {key} is not used when scenario.through_image = false (the "
                      "targets are given in polar coordinates, so Function 1, the image and "
                      "kappa do not act; allowed: set scenario.through_image = true, or "
                      "remove it)")


def _unknown_source(path: str, key: str, name: str) -> InputError:
    return InputError(f"{path}: {key}: unknown source {name!r} (allowed: "
                      f"{suggest(name, list(REGISTRY))}a source listed by 'errorlab sources')")


def _check_reach(path: str, key: str, name: str, dist: Distribution, scenario) -> None:
    """The distribution's values (a normal's mean +- 6 sd) stay where the model is valid."""
    low, high, why = value_range(name, scenario)
    lo, hi = distribution_reach(dist)
    if lo < low - 1e-12 or hi > high + 1e-12:
        reach = "mean +- 6 sd = " if dist.kind == "normal" else ""
        raise InputError(f"{path}: {key} = {dist.describe()} is not allowed: {reach}"
                         f"[{lo:g}, {hi:g}] {REGISTRY[name].unit} leaves the physical range "
                         f"(allowed: {why})")


def _correlation(path: str, data: dict, sources: dict) -> Correlation | None:
    if "correlation" not in data:
        return None
    ct = check_table(path, "correlation", data["correlation"], CORRELATION_SCHEMA)
    for k in ("sources", "matrix"):
        if ct[k] is None:
            raise InputError(f"{path}: correlation.{k} is missing (allowed: "
                             f"{CORRELATION_SCHEMA[k].allowed()})")
    for i, n in enumerate(ct["sources"]):
        if n not in sources or not sources[n].distribution.random:
            raise reject(path, f"correlation.sources[{i}]", n,
                         "a source given a random distribution in [sources]")
    corr = Correlation(tuple(ct["sources"]), np.asarray(ct["matrix"], dtype=float))
    try:
        check_correlation(corr)
    except ValueError as exc:
        raise InputError(f"{path}: correlation.matrix: {exc}") from None
    return corr


# --- analysis, sweep, tolerance, map, variants ---------------------------------------------

def _an_key(key: str, overrides) -> str:
    return f"--{key}" if overrides and overrides.get(key) is not None else f"analysis.{key}"


def _analysis(path: str, kind: str, table, overrides, scenario) -> tuple[dict, dict]:
    table = as_table(path, "analysis", table)
    an = check_table(path, "analysis", table, SCHEMA["analysis"], subtables=("thresholds",))
    for k, v in (overrides or {}).items():
        if v is not None:
            an[k] = SCHEMA["analysis"][k].check(path, f"--{k}", v)
    thresholds = {k: v for k, v in check_table(
        path, "analysis.thresholds", table.get("thresholds", {}),
        SCHEMA["analysis.thresholds"]).items() if v is not None}
    n_targets = len(scenario.targets_deg)
    if an["keep_samples"] and an["samples"] * n_targets > 2_000_000:
        raise reject(path, "analysis.keep_samples", True, "false for more than 2e6 rows "
                     "(samples x targets); the statistics do not need the samples")
    if an["chunk_size"] * n_targets > 2**22:
        raise reject(path, "analysis.chunk_size", an["chunk_size"],
                     f"chunk_size x {n_targets} targets <= 2^22 (about 1 kB of memory each)")
    return an, thresholds


def _sweep(path: str, table, scenario) -> dict:
    table = as_table(path, "sweep", table, "a table of source = [values, ...]")
    out = {}
    for n, vals in table.items():
        key = f"sweep.{n}"
        if n not in REGISTRY:
            raise _unknown_source(path, key, n)
        if n in FUNCTION1_SOURCES and not scenario.through_image:
            raise _unused_without_image(path, key)
        low, high, why = value_range(n, scenario)
        field = Numbers("", unit=REGISTRY[n].unit, max_length=1000)
        values = field.check(path, key, vals)
        for i, x in enumerate(values):
            if not low - 1e-12 <= x <= high + 1e-12:
                raise reject(path, f"{key}[{i}]", x, why)
        out[n] = values
    return out


def _tolerance(path: str, table, sources: dict, kind: str) -> dict:
    given = as_table(path, "tolerance", table)
    tol = check_table(path, "tolerance", given, SCHEMA["tolerance"])
    if "output" in given and "outputs" in given:
        raise InputError(f"{path}: tolerance.output and tolerance.outputs are both given "
                         "(allowed: one of them)")
    if "limit" in given and "limits" in given:
        raise InputError(f"{path}: tolerance.limit and tolerance.limits are both given "
                         "(allowed: one of them)")
    if "specs" in given:
        for k in ("limit", "limits", "probability"):
            if k in given:
                raise InputError(f"{path}: tolerance.{k} is given with tolerance.specs, "
                                 "which sets the limits and probabilities (allowed: one of "
                                 "them)")
    outputs = tol["outputs"] or [tol["output"]]
    if "limits" in given and len(tol["limits"]) != len(outputs):
        raise reject(path, "tolerance.limits", given["limits"],
                     f"one limit per output of {outputs} ({len(outputs)} numbers > 0)")
    if "specs" in given and len(outputs) > 1:
        raise reject(path, "tolerance.specs", given["specs"],
                     "specs with a single output (use limits and probability for several)")
    costed = [n for n, s in sources.items() if s.cost_given]
    if kind == "tolerance" and tol["allocation"] == "cost" and not costed:
        raise InputError(f"{path}: tolerance.allocation = 'cost' but no source has a cost "
                         "(allowed: give sources.NAME.cost > 0, or allocation = 'equal')")
    if costed and tol["allocation"] != "cost":
        raise InputError(f"{path}: sources.{costed[0]}.cost = {sources[costed[0]].cost:g} "
                         "is not used with "
                         f"tolerance.allocation = {tol['allocation']!r} (allowed: only with "
                         "allocation = 'cost'; remove it)")
    return tol


def map_points(fmap: Mapping) -> int:
    """Number of grid points of a fundus map (``fundus_map.grid``)."""
    rings = math.floor(fmap["theta_max_deg"] / fmap["theta_step_deg"] + 1e-9)
    spokes = math.ceil(360.0 / fmap["phi_step_deg"] - 1e-9)
    return 1 + rings * spokes


def _map(path: str, table) -> dict:
    fmap = check_table(path, "map", table, SCHEMA["map"])
    if fmap["theta_step_deg"] > fmap["theta_max_deg"]:
        raise reject(path, "map.theta_step_deg", fmap["theta_step_deg"],
                     f"<= map.theta_max_deg = {fmap['theta_max_deg']:g} deg")
    n = map_points(fmap)
    if n > MAX_MAP_POINTS:
        raise reject(path, "map.theta_step_deg", fmap["theta_step_deg"],
                     f"a grid of at most {MAX_MAP_POINTS} points; these steps give {n:,}")
    return fmap


def _variants(path: str, table, sources: dict, correlation, scenario, kind: str) -> dict:
    table = as_table(path, "variants", table, "a table of [variants.NAME] tables")
    variants = {}
    for vname, vt in table.items():
        key = f"variants.{vname}"
        if not _valid_name(vname):
            raise reject(path, key, "{...}", _NAME_TEXT)
        vt = as_table(path, key, vt, "a table with experiment and sources")
        for k in vt:
            if k not in ("experiment", "sources"):
                raise unknown_key(path, f"{key}.{k}", vt[k], k, ["experiment", "sources"])
        exp = Choice("", options=EXPERIMENTS).check(path, f"{key}.experiment",
                                                    vt["experiment"]) \
            if "experiment" in vt else None
        vs = dict(sources)
        vs.update(_sources(path, f"{key}.sources", vt.get("sources", {}), scenario, kind))
        if not any(s.distribution.random for s in vs.values()):
            raise InputError(f"{path}: {key}.sources: no random source (allowed: at least "
                             "one source with sd > 0 or a range)")
        if correlation is not None:
            for n in correlation.names:
                if not vs[n].distribution.random:
                    raise reject(path, f"{key}.sources.{n}", vs[n].distribution.describe(),
                                 "a random distribution: the source is in [correlation]")
        variants[vname] = {"experiment": exp, "sources": vs}
    if len(variants) > 20:
        raise reject(path, "variants", list(variants), "at most 20 variants")
    return variants


# --- resources ---------------------------------------------------------------------------

def estimate(study: Study) -> dict:
    """Rough cost of a study: model evaluations (sample x target), seconds at ROWS_PER_S
    (within a factor of about 2 on the 2-core machine, plus compilation) and peak memory
    [bytes] of what it holds at once."""
    an, kind = study.analysis, study.kind
    t = len(study.scenario.targets_deg)
    d = sum(s.distribution.random for s in study.sources.values())
    n = an["samples"]
    chunk_rows = min(an["chunk_size"], n) * t
    memory = chunk_rows * BYTES_PER_ROW
    if kind in ("montecarlo", "tolerance"):
        rows = n * t * (1 + len(study.variants))
        if an["sampler"] == "lhs":
            memory += n * d * 8
        if an["convergence"]:
            rows += (2**16 + 3 * 16 * (256 + 512 + 1024 + 2048 + 4096)) * t
        if kind == "tolerance":
            # single-source searches and the allocation's bisection, per spec
            n_specs = len(study.tolerance["specs"] or [None])
            rows += study.tolerance["verify_samples"] * t * (12 * d + 40) * n_specs
    elif kind == "sobol":
        rows = n * (d + 2) * t
        memory = n * d * (d + 2) * 8 + n * (d + 2) * t * 4 * 8 * 2
    elif kind == "map":
        rows = n * map_points(study.fundus_map)
        memory = MAP_POINTS_PER_CALL * n * BYTES_PER_ROW
    elif kind == "sweep":
        rows = sum(len(v) for v in study.sweep.values()) * t
    else:  # linear
        rows = t
    return {"evaluations": int(rows), "seconds": rows / ROWS_PER_S, "memory_bytes": int(memory)}


def check_resources(study: Study, overrides=None, *, allow_long: bool = False) -> None:
    """Refuse studies that would not fit in memory, or run longer than LONG_RUN_S
    without ``allow_long`` (the CLI's --allow-long)."""
    an, kind, path = study.analysis, study.kind, study.path
    est = estimate(study)
    samples_key = _an_key("samples", overrides)
    if kind in ("montecarlo", "tolerance") and an["sampler"] == "sobol" and \
            an["samples"] > 2**30:
        raise reject(path, samples_key, an["samples"], "<= 2^30 samples for the sobol "
                     "sampler (scipy's sequence length)")
    if est["memory_bytes"] > MEMORY_LIMIT_BYTES:
        what = {"sobol": "the Saltelli design and its outputs are held in memory",
                "map": f"{MAP_POINTS_PER_CALL} grid points x samples are evaluated at once",
                }.get(kind, "an lhs design is held in memory whole" if
                      an["sampler"] == "lhs" else "a chunk is held in memory")
        key = samples_key if kind != "montecarlo" or an["sampler"] == "lhs" else \
            "analysis.chunk_size"
        raise reject(path, key, an["samples"] if key == samples_key else an["chunk_size"],
                     f"a run that needs at most {MEMORY_LIMIT_BYTES / 2**30:g} GiB; this one "
                     f"needs about {est['memory_bytes'] / 2**30:.3g} GiB ({what})")
    if est["seconds"] > LONG_RUN_S and not allow_long:
        key = "tolerance.verify_samples" if kind == "tolerance" and \
            an["samples"] * len(study.scenario.targets_deg) / ROWS_PER_S < LONG_RUN_S \
            else samples_key
        value = study.tolerance["verify_samples"] if key.startswith("tolerance") \
            else an["samples"]
        raise reject(path, key, value,
                     f"a run estimated under {LONG_RUN_S / 60:g} min, or pass --allow-long; "
                     f"this one would take about {_duration(est['seconds'])} here "
                     f"({est['evaluations']:.3g} model evaluations at about "
                     f"{ROWS_PER_S:.0e}/s)")


def _duration(seconds: float) -> str:
    if seconds < 3600:
        return f"{seconds / 60:.0f} min"
    if seconds < 86400 * 2:
        return f"{seconds / 3600:.1f} h"
    if seconds < 86400 * 730:
        return f"{seconds / 86400:.0f} days"
    return f"{seconds / (86400 * 365):.0f} years"


# --- documentation -------------------------------------------------------------------------

def schema_markdown() -> str:
    """The README's table of study keys, generated from SCHEMA."""
    rows = ["| key | type | default | unit / allowed | meaning |",
            "|---|---|---|---|---|"]
    for section, fields in SCHEMA.items():
        rows += markdown_rows(section, fields)
    rows += markdown_rows("correlation", CORRELATION_SCHEMA)
    return "\n".join(rows)
