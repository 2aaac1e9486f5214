"""The design kind's study tables, checked at parse time: ``[design]`` and its
``variables``, ``objective``, ``region`` and ``constraints`` (README, "Study files").

Design variables are scenario parameters, named as in ``[scenario]`` and given as
bounds [low, high] in the parameter's unit; every value inside the bounds must be a valid
scenario (the scenario table's ranges and its cross-key rules, and every error source's
range at the bounds), the scenario's own value (the baseline, where the optimisation
starts) must lie inside them, and the trocars' offset boxes must not overlap.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from ..errors import InputError
from ..model.workflow import make_scenario
from ..outputs import BY_NAME, FLAG_NAMES, OUTPUT_NAMES
from ..propagate.margins import MARGIN_FLAGS
from ..propagate.optimise import (
    MEASURES,
    Cases,
    Objective,
    Variable,
    discrete_chunk,
    scenario_value,
)
from ..schema import (
    Choice,
    Field,
    Integer,
    Names,
    Number,
    Numbers,
    Pair,
    Pairs,
    as_table,
    check_table,
    reject,
    shown,
    suggest,
    unknown_key,
)
from ..sources import distribution_reach, value_range
from ..study import BYTES_PER_ROW, Study
from ..study.scenario import MIN_SEPARATION_DEG, SCENARIO
from .interface import Cost

DESIGN = {
    "samples": Integer("common random draws per temperature stage", 2048, low=64,
                       high=10**6),
    "verify_samples": Integer("fresh Monte Carlo samples that verify the baseline and the "
                              "optimum", 20000, low=1024, high=10**7),
    "iterations": Integer("Adam steps per temperature stage", 15, low=1, high=1000),
    "learning_rate": Number("Adam's step, as a fraction of each variable's range", 0.08,
                            low=0.0, high=1.0, low_open=True),
    "temperatures": Numbers("temperature of each stage, a fraction of the limit "
                            "(probability) or of the baseline's quantile (quantile); "
                            "decreasing", [0.2, 0.1, 0.05], low=0.0, high=1.0,
                            low_open=True, max_length=10),
    "penalty": Number("weight of a constraint's squared rate excess", 1000.0, low=0.0,
                      low_open=True, high=1e9),
}
OBJECTIVE = {
    "measure": Choice("what is optimised: P(spec) (maximised), a quantile or mean + k SD "
                      "of |output| (minimised)", "probability", options=MEASURES),
    "outputs": Names("the outputs (probability: all must meet their limits; quantile, "
                     "mean_sd: one)", options=OUTPUT_NAMES, max_length=len(OUTPUT_NAMES)),
    "limits": Numbers("probability: |output| <= limit, one per output, in its unit",
                      low=0.0, low_open=True, max_length=len(OUTPUT_NAMES)),
    "level": Number("quantile: its level", low=0.0, high=1.0, low_open=True, high_open=True),
    "k": Number("mean_sd: the objective is mean + k SD", low=0.0, high=100.0),
}
REGION = {
    "pole_angle_max_deg": Number("targets up to this angle from the posterior pole", 30.0,
                                 "deg", low=0.0, high=90.0, low_open=True),
    "pole_angle_step_deg": Number("grid step of that angle", 10.0, "deg", low=0.0, high=90.0,
                                  low_open=True),
    "phi_step_deg": Number("grid step of the clock angle phi", 45.0, "deg", low=0.0,
                           high=360.0, low_open=True),
    "weighting": Choice("area: uniform over the region's surface; uniform: every grid "
                        "point alike", "area", options=("area", "uniform")),
}
CONSTRAINTS = {flag: Number(f"largest allowed rate of {flag} (weighted over the targets)",
                            low=0.0, high=1.0, high_open=True) for flag in MARGIN_FLAGS}
MAX_CASES = 500  # region grid points


def _bounds_field(section: str, key: str) -> Pair:
    """[low, high] of a scenario key: each bound within the key's own range."""
    f = SCENARIO[section][key]
    return Pair(f"[low, high] bounds of the {f.meaning}", unit=f.unit,
                first=dataclasses.replace(f, meaning="low"),
                second=dataclasses.replace(f, meaning="high"), pair_text="[low, high]")


_OFFSET = Number("", unit="deg", low=-180.0, high=180.0, low_open=True)


@dataclasses.dataclass(frozen=True)
class Sides(Field):
    """A list of distinct o'clock sides to evaluate (the discrete design variable)."""

    type_name = "a list"

    def allowed(self) -> str:
        return "a list of 1 or 2 distinct sides from 3 / 9"

    def check(self, path, key, value):
        if (not isinstance(value, list) or not 1 <= len(value) <= 2
                or any(isinstance(v, bool) or v not in (3, 9) for v in value)
                or len(set(value)) != len(value)):
            raise reject(path, key, value, self.allowed())
        return [int(v) for v in value]


VARIABLES: dict[str, Field] = {
    "trocars.ring_radius_mm": _bounds_field("scenario.trocars", "ring_radius_mm"),
    "trocars.offsets_deg": Pairs("[[low, high], ...] bounds of each trocar's clock offset "
                                 "(one pair per trocar)", unit="deg",
                                 first=dataclasses.replace(_OFFSET, meaning="low"),
                                 second=dataclasses.replace(_OFFSET, meaning="high"),
                                 pair_text="[low, high]", max_length=12),
    "planner.theta_ini_deg": _bounds_field("scenario.planner", "theta_ini_deg"),
    "planner.tilt_limit_deg": _bounds_field("scenario.planner", "tilt_limit_deg"),
    "planner.visible_half_angle_deg": _bounds_field("scenario.planner",
                                                    "visible_half_angle_deg"),
    "robot.lever_mm": _bounds_field("scenario.robot", "lever_mm"),
    "robot.stroke_mm": _bounds_field("scenario.robot", "stroke_mm"),
    "side": Sides("o'clock sides of the robot and main trocar to evaluate (each is "
                  "optimised; the best is kept)"),
}

class Config(NamedTuple):
    samples: int
    verify_samples: int
    iterations: int
    learning_rate: float
    temperatures: tuple
    penalty: float
    variables: tuple  # (Variable, ...)
    sides: tuple  # o'clock sides to evaluate
    objective: Objective
    cases: Cases
    region: dict | None  # the [design.region] keys, or None: the scenario's targets


# --- parse ---------------------------------------------------------------------------------

def _flat_variables(path: str, table) -> dict:
    """{'trocars.ring_radius_mm': value, ...} of [design.variables] (dotted keys nest)."""
    table = as_table(path, "design.variables", table, "a table of scenario parameters "
                     "with bounds, e.g. trocars.ring_radius_mm = [8.3, 9.0]")
    flat = {}
    for key, value in table.items():
        if isinstance(value, dict):
            for sub, v in value.items():
                flat[f"{key}.{sub}"] = v
        else:
            flat[key] = value
    for key, value in flat.items():
        if key not in VARIABLES:
            raise unknown_key(path, f"design.variables.{key}", value, key, list(VARIABLES))
    if not flat:
        raise reject(path, "design.variables", table, "at least one design variable: "
                     + ", ".join(VARIABLES))
    return flat


def _variable(path, key, lo, hi, start, unit) -> Variable:
    if not lo < hi:
        raise reject(path, key, [lo, hi], "[low, high] with low < high")
    if not lo <= start <= hi:
        raise reject(path, key, [lo, hi], f"bounds that contain the scenario's value "
                     f"{start:g} {unit} (the baseline, where the optimisation starts)")
    return Variable(key.removeprefix("design.variables."), unit, lo, hi, start)


def _variables(path: str, flat: dict, scenario) -> tuple:
    out = []
    for key, value in flat.items():
        if key == "side":
            continue
        full = f"design.variables.{key}"
        field = VARIABLES[key]
        bounds = field.check(path, full, value)
        unit = field.unit
        if key == "trocars.offsets_deg":
            n = len(scenario.layout.offsets_deg)
            if len(bounds) != n:
                raise reject(path, full, value, f"one [low, high] per trocar ({n} pairs, as "
                             "scenario.trocars.offsets_deg)")
            for i, (lo, hi) in enumerate(bounds):
                name = f"trocars.offsets_deg[{i}]"
                out.append(_variable(path, f"{full}[{i}]", lo, hi,
                                     scenario_value(scenario, name), unit)._replace(name=name))
            _check_offset_boxes(path, full, bounds)
        else:
            out.append(_variable(path, full, *bounds, scenario_value(scenario, key), unit))
    return tuple(out)


def _check_offset_boxes(path: str, key: str, bounds) -> None:
    """No two trocars may meet anywhere in their boxes (offsets are modulo 360 deg)."""
    sep = MIN_SEPARATION_DEG
    for i in range(len(bounds)):
        for j in range(i):
            (a1, b1), (a2, b2) = bounds[i], bounds[j]
            if any(a1 < b2 + s + sep and a2 + s < b1 + sep for s in (-360.0, 0.0, 360.0)):
                raise reject(path, f"{key}[{i}]", bounds[i], f"a box at least {sep:g} deg "
                             f"from every other trocar's ({key}[{j}] = {bounds[j]}, modulo 360)")


def _check_physics(path: str, variables: tuple, scenario, sources: dict) -> None:
    """Cross-key ranges at the bounds: the ring on the eye with every source's range
    valid, the stroke above its offset and grid step."""
    by = {v.name: v for v in variables}
    ring = by.get("trocars.ring_radius_mm")
    if ring is not None:
        key = "design.variables.trocars.ring_radius_mm[1]"
        radius = float(scenario.eye.radius_mm)
        if not ring.high < radius:
            raise reject(path, key, ring.high, f"< scenario.eye.radius_mm = {radius:g} mm: "
                         "the trocar ring lies on the eye")
        at_high = dataclasses.replace(
            scenario, layout=dataclasses.replace(scenario.layout, ring_radius_mm=ring.high))
        for name, spec in sources.items():
            low, high, why = value_range(name, at_high)
            reach = distribution_reach(spec.distribution)
            if not (low - 1e-12 <= reach[0] and reach[1] <= high + 1e-12):
                raise reject(path, key, ring.high, f"a ring radius that keeps sources.{name} "
                             f"({spec.distribution.describe()}) valid: {why}")
    stroke = by.get("robot.stroke_mm")
    if stroke is not None:
        key = "design.variables.robot.stroke_mm[0]"
        b, step = float(scenario.robot.stroke_offset_mm), float(scenario.robot.grid_step_mm)
        if not stroke.low > abs(b):
            raise reject(path, key, stroke.low, f"> |scenario.robot.stroke_offset_mm| = "
                         f"{abs(b):g} mm")
        if not stroke.low >= step:
            raise reject(path, key, stroke.low, f">= scenario.robot.grid_step_mm = {step:g} mm")


def _objective(path: str, table, constraints: tuple, penalty: float) -> Objective:
    if table is None:
        raise InputError(f"{path}: design.objective is missing (allowed: a table with "
                         f"measure = {' / '.join(MEASURES)}, outputs and limits, level or k)")
    given = as_table(path, "design.objective", table)
    o = check_table(path, "design.objective", given, OBJECTIVE)
    if o["outputs"] is None:
        raise reject(path, "design.objective.outputs", "missing", OBJECTIVE["outputs"].allowed())
    needs = {"probability": "limits", "quantile": "level", "mean_sd": "k"}
    for measure, key in needs.items():
        if measure == o["measure"] and key not in given:
            raise reject(path, f"design.objective.{key}", "missing",
                         f"{OBJECTIVE[key].allowed()} (measure = {measure!r} needs it)")
        if measure != o["measure"] and key in given:
            raise InputError(f"{path}: design.objective.{key} = {shown(given[key])} is not "
                             f"used with measure = {o['measure']!r} (allowed: only with "
                             f"measure = {measure!r}; remove it)")
    outputs = tuple(o["outputs"])
    if o["measure"] == "probability":
        if len(o["limits"]) != len(outputs):
            raise reject(path, "design.objective.limits", given["limits"],
                         f"one limit per output of {list(outputs)} ({len(outputs)} numbers > 0)")
    elif len(outputs) != 1:
        raise reject(path, "design.objective.outputs", given["outputs"],
                     f"one output for measure = {o['measure']!r}")
    return Objective(o["measure"], outputs, tuple(o["limits"] or ()),
                     float(o["level"] or 0.0), float(o["k"] or 0.0), constraints, penalty)


def region_grid(region: dict) -> Cases:
    """Each grid point of the region planned as its own target; weights by area (the
    ring of solid angle a grid point stands for, cut at the region's edge) or uniform."""
    top, step, dphi = (region["pole_angle_max_deg"], region["pole_angle_step_deg"],
                       region["phi_step_deg"])
    pole = np.arange(0.0, top + 1e-9, step)
    phis = np.arange(0.0, 360.0 - 1e-9, dphi)
    pts = [(180.0, 0.0)] + [(180.0 - a, p) for a in pole[1:] for p in phis]
    weights = [1.0] * len(pts)
    if region["weighting"] == "area":
        def cap(a):  # solid angle of the cap within a of the pole (per 2 pi)
            return 1.0 - math.cos(math.radians(min(max(a, 0.0), top)))
        weights = [cap(step / 2)] + [(cap(a + step / 2) - cap(a - step / 2)) / len(phis)
                                     for a in pole[1:] for _ in phis]
    pts = np.asarray(pts)
    w = np.asarray(weights)[:, None]
    return Cases(pts[:, None, :], pts, w / w.sum())


def _region(path: str, ctx, table) -> tuple[Cases, dict | None]:
    scenario = ctx.scenario
    if table is None:
        t = np.asarray(scenario.targets_deg)
        return Cases(t[None], np.asarray(scenario.centre_deg)[None],
                     np.full((1, len(t)), 1.0 / len(t))), None
    region = check_table(path, "design.region", table, REGION)
    if region["pole_angle_step_deg"] > region["pole_angle_max_deg"]:
        raise reject(path, "design.region.pole_angle_step_deg", region["pole_angle_step_deg"],
                     f"<= design.region.pole_angle_max_deg = {region['pole_angle_max_deg']:g} deg")
    scen = ctx.data.get("scenario", {})
    if isinstance(scen, dict) and "centre_deg" in scen:
        raise InputError(f"{path}: scenario.centre_deg = {shown(scen['centre_deg'])} is not "
                         "used with [design.region] (each grid point is planned as its own "
                         "centre; allowed: remove it)")
    cases = region_grid(region)
    if len(cases.centres_deg) > MAX_CASES:
        raise reject(path, "design.region.pole_angle_step_deg", region["pole_angle_step_deg"],
                     f"a grid of at most {MAX_CASES} points; these steps give "
                     f"{len(cases.centres_deg)}")
    if scenario.through_image:
        try:
            make_scenario(cases.centres_deg, [180.0, 0.0], eye=scenario.eye,
                          image=scenario.image, through_image=True)
        except ValueError as exc:
            raise reject(path, "design.region.pole_angle_max_deg",
                         region["pole_angle_max_deg"], "a region inside the fundus image ("
                         + " ".join(str(exc).split()) + ")") from None
    return cases, region


def _constraints(path: str, table) -> tuple:
    if table is None:
        return ()
    table = as_table(path, "design.constraints", table)
    for key, value in table.items():
        if key not in CONSTRAINTS:
            hint = (f"{key} has no margin to smooth; " if key in FLAG_NAMES else
                    suggest(key, list(CONSTRAINTS)))
            raise reject(path, f"design.constraints.{key}", value,
                         hint + "one of " + ", ".join(CONSTRAINTS))
    c = check_table(path, "design.constraints", table, CONSTRAINTS, fill=False)
    return tuple(c.items())


def parse(ctx) -> Config:
    path = ctx.path
    for key in ctx.data:
        if key.startswith("design."):  # a quoted "design.x" key would be ignored
            raise unknown_key(path, key, ctx.data[key], key, ["design"])
    design = as_table(path, "design", ctx.table("design"))
    sub = ("variables", "objective", "region", "constraints")
    d = check_table(path, "design", design, DESIGN, subtables=sub)
    if "variables" not in design:
        raise InputError(f"{path}: design.variables is missing (allowed: a table of scenario "
                         f"parameters with bounds: {', '.join(VARIABLES)})")
    flat = _flat_variables(path, design["variables"])
    variables = _variables(path, flat, ctx.scenario)
    if not variables:
        raise reject(path, "design.variables", design["variables"], "at least one continuous "
                     "variable besides side")
    _check_physics(path, variables, ctx.scenario, ctx.sources)
    sides = tuple(VARIABLES["side"].check(path, "design.variables.side", flat["side"])) \
        if "side" in flat else (int(ctx.scenario.layout.side),)
    temps = tuple(d["temperatures"])
    if any(b >= a for a, b in zip(temps, temps[1:], strict=False)):
        raise reject(path, "design.temperatures", design.get("temperatures"),
                     "a decreasing list of numbers in (0, 1]")
    objective = _objective(path, design.get("objective"),
                           _constraints(path, design.get("constraints")), d["penalty"])
    if objective.measure == "mean_sd" and not objective.constraints:
        if "temperatures" in design:
            raise InputError(f"{path}: design.temperatures = {shown(design['temperatures'])} "
                             "is not used with measure = 'mean_sd' and no constraints (nothing "
                             "is smoothed; allowed: remove it)")
        temps = (0.0,) * len(temps)  # the stages still draw fresh samples
    cases, region = _region(path, ctx, design.get("region"))
    return Config(d["samples"], d["verify_samples"], d["iterations"], d["learning_rate"],
                  temps, d["penalty"], variables, sides, objective, cases, region)


def estimate(study: Study) -> Cost:
    """Model evaluations: each gradient (forward mode) costs about 1 + D evaluations of
    every sample x case x target; the sensitivity adds 2 D gradients; the verification
    evaluates the two designs on fresh draws."""
    cfg = study.config
    per_sample = int(np.prod(cfg.cases.weights.shape))
    dim = len(cfg.variables)
    steps = len(cfg.temperatures) * cfg.iterations + 2 + 2 * dim
    optimise = len(cfg.sides) * steps * cfg.samples * per_sample * (1 + dim)
    verify = 2 * cfg.verify_samples * per_sample
    key = "design.samples" if optimise >= verify else "design.verify_samples"
    cases, targets = cfg.cases.weights.shape
    grid = f"{cases} case(s) x {targets} target(s)"
    shapes = (f"for each of {len(cfg.sides)} side(s): the smoothed objective and its "
              f"forward-mode gradient in the {dim} design variables on {cfg.samples:,} "
              f"draws x {grid} (the soft planner); the model with the study's own planner "
              f"on chunks of {discrete_chunk(per_sample):,} draws x {grid} (the discrete "
              "path and the verification); Adam's step")
    return Cost(optimise + verify, cfg.samples * per_sample * (1 + dim) * BYTES_PER_ROW,
                "the draws of a stage are held with their derivatives", "design.samples", key,
                shapes=shapes)


def objective_label(objective: Objective) -> str:
    """'P(tip_error_mm <= 1 mm)', 'q0.95 of |theta2_error_deg|', ..."""
    if objective.measure == "probability":
        parts = [f"{o} <= {lim:g} {BY_NAME[o].unit}" if not BY_NAME[o].signed
                 else f"|{o}| <= {lim:g} {BY_NAME[o].unit}"
                 for o, lim in zip(objective.outputs, objective.limits, strict=True)]
        return "P(" + " and ".join(parts) + ")"
    o = objective.outputs[0]
    if objective.measure == "quantile":
        return f"q{objective.level:g} of |{o}|"
    return f"mean + {objective.k:g} SD of |{o}|"
