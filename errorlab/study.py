"""Study files: the TOML schema, validated once at the boundary into frozen objects.

Every error names the file, the key, the value and what is allowed, in one line
(``InputError``). The schema (with every key's unit and default) is documented in
the README, section "Study files"; ``SCHEMA`` below is the single source of truth the
validator and the README table are checked against.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from .errors import InputError
from .execute import Instrument
from .eye import EyeGeometry, FundusImage
from .plan import PlannerConfig
from .robot import RobotModel
from .scene import TrocarLayout
from .sources import REGISTRY, Correlation, Distribution
from .workflow import Scenario, make_scenario

KINDS = ("montecarlo", "linear", "sweep", "sobol", "tolerance", "map")
OUTPUT_NAMES = ("theta2_deg", "theta4_deg", "depth_mm", "tip_error_mm", "tip_gap_mm",
                "visible_centre_error_mm")
EXPERIMENTS = ("function5", "whole_workflow", "silicon_phantom")

# key -> (type, default, unit/allowed, meaning). "section.key" for nested tables.
_NUM = (int, float)
SCHEMA: dict[str, dict[str, tuple]] = {
    "study": {
        "name": (str, None, "", "study name (defaults to the file name)"),
        "kind": (str, "montecarlo", "|".join(KINDS), "the analysis to run"),
        "description": (str, "", "", "one paragraph for the report"),
    },
    "scenario": {
        "targets_deg": (list, None, "deg", "[[theta, phi], ...] on the posterior retina"),
        "centre_deg": (list, None, "deg", "[theta, phi] the planner centres on "
                       "(default: mean direction of the targets)"),
        "side": (int, 3, "3|9", "o'clock side of the robot and the main trocar"),
        "through_image": (bool, False, "", "targets are clicks that go through Function 1"),
        "compensate_kappa": (bool, True, "", "planner applies the fovea compensation"),
    },
    "scenario.eye": {
        "radius_mm": (_NUM, 12.1, "mm", "eyeball radius r"),
        "kappa_deg": (_NUM, 5.0, "deg", "angle kappa"),
        "nodal_mm": (_NUM, 16.4, "mm", "nodal point from the posterior pole"),
    },
    "scenario.image": {
        "d_pixel": (_NUM, 1000.0, "px", "image disc diameter D_pixel"),
        "fov_deg": (_NUM, 45.0, "deg", "angle of view psi_view"),
    },
    "scenario.trocars": {
        "ring_radius_mm": (_NUM, float(TrocarLayout().ring_radius_mm), "mm",
                           "trocar ring radius rho"),
        "offsets_deg": (list, [-20.0, 0.0, 20.0], "deg", "clock offsets of the trocars"),
    },
    "scenario.planner": {
        "tilt_limit_deg": (_NUM, 10.0, "deg", "eye tilt limit"),
        "theta_ini_deg": (_NUM, 23.0, "deg", "centre of the robot's initial tilt range"),
        "theta_ini_range_deg": (_NUM, 8.0, "deg", "half-width of that range"),
        "visible_half_angle_deg": (_NUM, 20.0, "deg", "half-angle of the visible area"),
        "max_depth_mm": (_NUM, 30.0, "mm", "deepest insertion"),
        "trocar_selection": (str, "nearest", "nearest|soft", "trocar choice"),
        "selection_temperature_mm": (_NUM, 0.3, "mm", "temperature of the soft choice"),
    },
    "scenario.robot": {
        "lever_mm": (_NUM, RobotModel().lever_mm, "mm", "actuator lever L (calibrated)"),
        "stroke_mm": (_NUM, 13.5, "mm", "actuator half stroke S"),
        "stroke_offset_mm": (_NUM, RobotModel().stroke_offset_mm, "mm",
                             "stroke centre offset b (calibrated)"),
        "grid_step_mm": (_NUM, 0.1, "mm", "grid step of the initial-position search"),
        "initial_position": (str, "grid", "grid|exact", "initial-position search"),
    },
    "scenario.instrument": {
        "length_mm": (_NUM, 35.0, "mm", "instrument length (Eq. (error2))"),
        "insert_mm": (_NUM, 20.0, "mm", "insertion depth at the bend (Eq. (error2))"),
    },
    "analysis": {
        "samples": (int, 100_000, "", "Monte Carlo samples (sobol: base samples N)"),
        "seed": (int, 0, "0 <= seed < 2**63", "random seed"),
        "sampler": (str, "random", "random|sobol|lhs", "sampling method"),
        "chunk_size": (int, 16384, "", "samples per compiled call"),
        "quantiles": (list, [0.05, 0.5, 0.95], "", "reported quantiles"),
        "keep_samples": (bool, False, "", "write every sample (samples.csv; <= 2e6 rows)"),
        "compare_linear": (bool, True, "", "also run the linearised propagation"),
        "bootstrap": (int, 200, "", "bootstrap resamples (sobol)"),
        "convergence": (bool, False, "", "error of the mean vs N for random/sobol/lhs"),
    },
    "analysis.thresholds": {name: (list, None, "output unit", f"P(|{name}| <= t)")
                            for name in OUTPUT_NAMES},
    "compare": {
        "experiment": (str, None, "|".join(EXPERIMENTS), "seed experiment to set beside"),
    },
    "map": {
        "theta_max_deg": (_NUM, 40.0, "deg", "largest angle from the posterior pole"),
        "theta_step_deg": (_NUM, 5.0, "deg", "grid step of that angle"),
        "phi_step_deg": (_NUM, 15.0, "deg", "grid step of the clock angle phi"),
        "threshold_mm": (_NUM, 1.0, "mm", "tip error tolerance for P(reach)"),
    },
    "tolerance": {
        "output": (str, "tip_error_mm", "|".join(OUTPUT_NAMES), "the output the spec bounds"),
        "outputs": (list, None, "", "several outputs bounded together (all must hold)"),
        "limit": (_NUM, 1.0, "output unit", "|output| <= limit ..."),
        "limits": (list, None, "", "one limit per entry of outputs"),
        "probability": (_NUM, 0.95, "", "... with at least this probability"),
        "allocation": (str, "equal", "equal|cost", "how to share the budget"),
        "verify_samples": (int, 20000, "", "Monte Carlo samples per verification"),
        "specs": (list, None, "", "[[limit, probability], ...] several specs to allocate"),
    },
}
_SOURCE_KEYS = {"distribution", "mean", "sd", "low", "high", "value", "cost"}
_TOP = {"study", "scenario", "sources", "correlation", "analysis", "sweep", "compare",
        "tolerance", "map", "variants"}


def _err(path, key, value, allowed) -> InputError:
    return InputError(f"{path}: {key} = {value!r} is not allowed (allowed: {allowed})")


def _typename(t) -> str:
    if t is _NUM:
        return "a number"
    return {str: "a string", int: "an integer", bool: "true or false", list: "a list"}[t]


def _check_table(path, section: str, table: dict) -> dict:
    spec = SCHEMA[section]
    out = {}
    for key, value in table.items():
        full = f"{section}.{key}"
        if key not in spec:
            if isinstance(value, dict) and f"{section}.{key}" in SCHEMA:
                continue
            raise _err(path, full, value, "one of " + ", ".join(sorted(spec)))
        t = spec[key][0]
        ok = isinstance(value, t) and not (t in (_NUM, int) and isinstance(value, bool))
        if t is int and isinstance(value, float) and value.is_integer():
            value, ok = int(value), True
        if not ok:
            raise _err(path, full, value, _typename(t))
        if t is _NUM and not math.isfinite(float(value)):
            raise _err(path, full, value, "a finite number")
        allowed = spec[key][2]
        if t is str and "|" in allowed and value not in allowed.split("|"):
            raise _err(path, full, value, ", ".join(allowed.split("|")))
        if t is int and "|" in allowed and str(value) not in allowed.split("|"):
            raise _err(path, full, value, ", ".join(allowed.split("|")))
        out[key] = value
    return out


@dataclasses.dataclass(frozen=True)
class SourceSpec:
    distribution: Distribution
    cost: float = 1.0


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


def _source_spec(path, name: str, table) -> SourceSpec:
    key = f"sources.{name}"
    if name not in REGISTRY:
        raise _err(path, key, name, "a source listed by 'errorlab sources'")
    if table == "default":
        return SourceSpec(REGISTRY[name].default)
    if not isinstance(table, dict):
        raise _err(path, key, table, "a table {distribution = ..., ...} or \"default\"")
    for k, v in table.items():
        if k not in _SOURCE_KEYS:
            raise _err(path, f"{key}.{k}", v, "one of " + ", ".join(sorted(_SOURCE_KEYS)))
        if k != "distribution" and (isinstance(v, bool) or not isinstance(v, _NUM)
                                    or not math.isfinite(float(v))):
            raise _err(path, f"{key}.{k}", v, "a finite number")
    kind = table.get("distribution", "normal")
    needed = {"normal": {"sd"}, "uniform": {"low", "high"},
              "truncnormal": {"sd", "low", "high"}, "fixed": {"value"}}
    if kind not in needed:
        raise _err(path, f"{key}.distribution", kind, "normal, uniform, truncnormal, fixed")
    missing = needed[kind] - set(table)
    if missing:
        raise InputError(f"{path}: {key} needs {', '.join(sorted(missing))} for a {kind} "
                         "distribution")
    if "sd" in table and table["sd"] < 0:
        raise _err(path, f"{key}.sd", table["sd"], "sd >= 0 (in " + REGISTRY[name].unit + ")")
    if "cost" in table and table["cost"] <= 0:
        raise _err(path, f"{key}.cost", table["cost"], "a cost > 0")
    args = {k: float(v) for k, v in table.items() if k not in ("distribution", "cost")}
    try:
        dist = Distribution(kind, **args)
    except ValueError as exc:
        raise InputError(f"{path}: {key}: {exc}") from None
    return SourceSpec(dist, float(table.get("cost", 1.0)))


def _scenario(path, data: dict) -> Scenario:
    sc = _check_table(path, "scenario", data)
    sub = {s: _check_table(path, f"scenario.{s}", data.get(s, {}))
           for s in ("eye", "image", "trocars", "planner", "robot", "instrument")
           if isinstance(data.get(s, {}), dict)}
    if "targets_deg" not in sc:
        raise InputError(f"{path}: scenario.targets_deg is missing "
                         "(allowed: [[theta, phi], ...] in deg)")
    tgt = sc["targets_deg"]
    try:
        arr = np.asarray(tgt, dtype=float)
    except (TypeError, ValueError):
        raise _err(path, "scenario.targets_deg", tgt, "[[theta, phi], ...] numbers") from None
    if arr.ndim != 2 or arr.shape[1] != 2 or len(arr) == 0:
        raise _err(path, "scenario.targets_deg", tgt, "a non-empty list of [theta, phi]")
    for i, (th, ph) in enumerate(arr):
        if not 90.0 <= th <= 180.0:
            raise _err(path, f"scenario.targets_deg[{i}]", [float(th), float(ph)],
                       "theta in [90, 180] deg (the posterior retina)")
    centre = sc.get("centre_deg")
    if centre is not None:
        c = np.asarray(centre, dtype=float)
        if c.shape != (2,) or not 90.0 <= c[0] <= 180.0:
            raise _err(path, "scenario.centre_deg", centre, "[theta, phi] with theta in "
                       "[90, 180] deg")
    im = sub.get("image", {})
    pl = dict(sub.get("planner", {}))
    kw = dict(
        eye=EyeGeometry(**{k: float(v) for k, v in sub.get("eye", {}).items()}),
        image=FundusImage(d_pixel=float(im.get("d_pixel", 1000.0)),
                          fov_deg=float(im.get("fov_deg", 45.0))),
        layout=TrocarLayout(
            ring_radius_mm=float(sub.get("trocars", {}).get("ring_radius_mm",
                                                            TrocarLayout().ring_radius_mm)),
            offsets_deg=tuple(float(v) for v in sub.get("trocars", {}).get(
                "offsets_deg", (-20.0, 0.0, 20.0))),
            side=int(sc.get("side", 3))),
        planner=PlannerConfig(compensate_kappa=bool(sc.get("compensate_kappa", True)),
                              **{k: (v if isinstance(v, str) else float(v))
                                 for k, v in pl.items()}),
        robot=RobotModel(**{k: (v if isinstance(v, str) else float(v))
                            for k, v in sub.get("robot", {}).items()}),
        instrument=Instrument(**{k: float(v) for k, v in sub.get("instrument", {}).items()}),
        through_image=bool(sc.get("through_image", False)),
    )
    if kw["instrument"].length_mm <= kw["instrument"].insert_mm:
        raise _err(path, "scenario.instrument.insert_mm", kw["instrument"].insert_mm,
                   f"less than length_mm = {kw['instrument'].length_mm:g}")
    return make_scenario(arr, centre, **kw)


def load_study(path: str | Path, overrides: dict | None = None) -> Study:
    """Read and validate a study file; ``overrides`` replace analysis keys (CLI flags)."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: no such study file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read the study file ({exc.strerror})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None
    return parse_study(data, str(path), text, overrides)


def parse_study(data: dict, path: str = "<study>", text: str = "",
                overrides: dict | None = None) -> Study:
    for k, v in data.items():
        if k not in _TOP:
            raise _err(path, k, v if not isinstance(v, dict) else "{...}",
                       "one of " + ", ".join(sorted(_TOP)))
    st = _check_table(path, "study", data.get("study", {}))
    kind = st.get("kind", "montecarlo")
    try:
        scenario = _scenario(path, data.get("scenario", {}))
    except InputError:
        raise
    except ValueError as exc:
        raise InputError(f"{path}: scenario: {exc}") from None

    sources_t = data.get("sources", {})
    if not isinstance(sources_t, dict):
        raise _err(path, "sources", sources_t, "a table of sources")
    sources = {n: _source_spec(path, n, t) for n, t in sources_t.items()}

    correlation = None
    if "correlation" in data:
        ct = data["correlation"]
        for k in ct:
            if k not in ("sources", "matrix"):
                raise _err(path, f"correlation.{k}", ct[k], "sources, matrix")
        names = tuple(ct.get("sources", ()))
        for n in names:
            if n not in sources or not sources[n].distribution.random:
                raise _err(path, "correlation.sources", n,
                           "sources given a random distribution in [sources]")
        try:
            correlation = Correlation(names, np.asarray(ct.get("matrix"), dtype=float))
            from .sources import check_correlation

            check_correlation(correlation)
        except (ValueError, TypeError) as exc:
            raise InputError(f"{path}: correlation.matrix: {exc}") from None

    an = {k: v[1] for k, v in SCHEMA["analysis"].items()}
    an.update(_check_table(path, "analysis", data.get("analysis", {})))
    for k, v in (overrides or {}).items():
        if v is not None:
            an[k] = v
    if an["samples"] < 2:
        raise _err(path, "analysis.samples", an["samples"], "an integer >= 2")
    if an["chunk_size"] < 1:
        raise _err(path, "analysis.chunk_size", an["chunk_size"], "an integer >= 1")
    if not 0 <= an["seed"] < 2**63:
        raise _err(path, "analysis.seed", an["seed"], "an integer in [0, 2**63)")
    if an["keep_samples"] and an["samples"] * len(scenario.targets_deg) > 2_000_000:
        raise _err(path, "analysis.keep_samples", True, "false for more than 2e6 rows "
                   "(samples x targets); the statistics do not need the samples")
    q = an["quantiles"]
    if not all(isinstance(x, _NUM) and 0 < x < 1 for x in q):
        raise _err(path, "analysis.quantiles", q, "numbers in (0, 1)")
    if kind == "sobol" and an["samples"] & (an["samples"] - 1):
        raise _err(path, "analysis.samples", an["samples"], "a power of two for sobol")
    thr = _check_table(path, "analysis.thresholds",
                       data.get("analysis", {}).get("thresholds", {}))
    for k, v in thr.items():
        if not all(isinstance(x, _NUM) and x > 0 for x in v):
            raise _err(path, f"analysis.thresholds.{k}", v, "a list of numbers > 0")

    sweep = {}
    if "sweep" in data:
        for n, vals in data["sweep"].items():
            if n not in REGISTRY:
                raise _err(path, f"sweep.{n}", vals, "a source listed by 'errorlab sources'")
            if not isinstance(vals, list) or not vals or not all(
                    isinstance(x, _NUM) and not isinstance(x, bool) for x in vals):
                raise _err(path, f"sweep.{n}", vals, "a non-empty list of numbers")
            sweep[n] = [float(x) for x in vals]
    if kind == "sweep" and not sweep:
        raise InputError(f"{path}: a sweep study needs a [sweep] table "
                         "(source = [values, ...])")
    if kind in ("montecarlo", "sobol", "tolerance") and not any(
            s.distribution.random for s in sources.values()):
        raise InputError(f"{path}: sources: no random source (allowed: at least one source "
                         "with sd > 0 or a range)")

    cmp = _check_table(path, "compare", data.get("compare", {})).get("experiment")
    tol = {k: v[1] for k, v in SCHEMA["tolerance"].items()}
    tol.update(_check_table(path, "tolerance", data.get("tolerance", {})))
    if not 0 < tol["probability"] < 1:
        raise _err(path, "tolerance.probability", tol["probability"], "a number in (0, 1)")
    if tol["limit"] <= 0:
        raise _err(path, "tolerance.limit", tol["limit"], "a number > 0")
    fmap = {k: v[1] for k, v in SCHEMA["map"].items()}
    fmap.update(_check_table(path, "map", data.get("map", {})))
    if not 0 < fmap["theta_max_deg"] <= 90:
        raise _err(path, "map.theta_max_deg", fmap["theta_max_deg"], "a number in (0, 90]")
    for k in ("theta_step_deg", "phi_step_deg", "threshold_mm"):
        if fmap[k] <= 0:
            raise _err(path, f"map.{k}", fmap[k], "a number > 0")
    if kind == "map" and not any(s.distribution.random for s in sources.values()):
        raise InputError(f"{path}: sources: no random source for the map")
    variants = {}
    for vname, vt in data.get("variants", {}).items():
        if not isinstance(vt, dict):
            raise _err(path, f"variants.{vname}", vt, "a table with experiment and sources")
        for k in vt:
            if k not in ("experiment", "sources"):
                raise _err(path, f"variants.{vname}.{k}", vt[k], "experiment, sources")
        exp = vt.get("experiment")
        if exp is not None and exp not in EXPERIMENTS:
            raise _err(path, f"variants.{vname}.experiment", exp, ", ".join(EXPERIMENTS))
        vs = dict(sources)
        for n, t in vt.get("sources", {}).items():
            vs[n] = _source_spec(path, n, t)
        variants[vname] = {"experiment": exp, "sources": vs}
    if variants and kind != "montecarlo":
        raise _err(path, "variants", list(variants), "variants only with kind = montecarlo")
    name = st.get("name") or Path(path).stem
    return Study(path=path, name=name, kind=kind, description=st.get("description", ""),
                 scenario=scenario, sources=sources, correlation=correlation, analysis=an,
                 thresholds=thr, sweep=sweep, compare=cmp, tolerance=tol,
                 fundus_map=fmap, variants=variants, raw=text)


def schema_rows() -> list[tuple[str, str, Any, str, str]]:
    """(key, type, default, unit/allowed, meaning) for the README's table."""
    rows = []
    for section, spec in SCHEMA.items():
        for key, (t, default, unit, meaning) in spec.items():
            rows.append((f"{section}.{key}", _typename(t), default, unit, meaning))
    return rows
