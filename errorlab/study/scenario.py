"""``[scenario]``: the targets and the nominal geometry of eye, image, trocars, planner,
robot and instrument, checked against physical ranges (README, "Study files"), into a
``Scenario``."""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..model.execute import Instrument
from ..model.eye import EyeGeometry, FundusImage
from ..model.plan import PlannerConfig
from ..model.robot import RobotModel
from ..model.scene import (
    EYE_REFERENCES,
    RCM_PLACEMENTS,
    TROCAR_ANGLE_READINGS,
    TROCAR_POSITIONS,
    BeliefModel,
    TrocarLayout,
)
from ..model.workflow import Scenario, make_scenario
from ..schema import Choice, Field, Flag, Number, Numbers, Pair, Pairs, check_table, reject

MAX_TARGETS = 1000
_THETA = Number("theta", unit="deg", low=90.0, high=180.0)
_PHI = Number("phi", unit="deg", low=-360.0, high=360.0)
SUBTABLES = ("eye", "image", "trocars", "planner", "robot", "instrument", "belief")
# Sources that act only through Function 1 (targets clicked on the image).
FUNCTION1_SOURCES = ("kappa_deg", "d_pixel_percent")

SCENARIO: dict[str, dict[str, Field]] = {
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
        "laterality": Choice("which eye; left mirrors the study across the 12-6 o'clock "
                             "meridian: kappa, every clock angle phi, the side and the "
                             "trocar offsets (docs/model.md section 13)", "right",
                             options=("right", "left")),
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
        "selection_temperature_mm": Number("temperature of the soft choice (below 1e-3 mm "
                                           "the softmax weights underflow)", 0.3, "mm",
                                           low=1e-3, high=100.0),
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
    "scenario.belief": {
        "trocar_position": Choice("how the planner knows the trocar position (eye_pose: "
                                  "the believed eye pose on the known layout; tracked: "
                                  "its own detection; docs/model.md 9a)", "eye_pose",
                                  options=TROCAR_POSITIONS),
        "placement_known": Flag("the planner knows where the trocars were planted (a "
                                "phantom's known holes; false: hand-planted; needs "
                                "trocar_position = eye_pose)", True),
        "rcm": Choice("where the robot puts its RCM: on the true trocar or where the "
                      "planner believes the trocar is", "true_trocar", options=RCM_PLACEMENTS),
        "eye_reference": Choice("the point the detected eye pose turns about", "centre",
                                options=EYE_REFERENCES),
        "trocar_angles": Choice("reading of trocar roll and yaw: a registration error of "
                                "the robot's frame, or the trocar's placement on the sphere",
                                "registration", options=TROCAR_ANGLE_READINGS),
    },
    "scenario.instrument": {
        "length_mm": Number("instrument length (Eq. (error2))", 35.0, "mm", low=0.0,
                            high=200.0, low_open=True),
        "insert_mm": Number("insertion depth at the bend (Eq. (error2); < length_mm)",
                            20.0, "mm", low=0.0, high=200.0, low_open=True),
    },
}


def unused_without_image(path: str, key: str) -> InputError:
    """The error for a key that only Function 1 reads, in a study with polar targets."""
    return InputError(f"{path}: {key} is not used when scenario.through_image = false (the "
                      "targets are given in polar coordinates, so Function 1, the image and "
                      "kappa do not act; allowed: set scenario.through_image = true, or "
                      "remove it)")


MIN_SEPARATION_DEG = 0.01


def _angle_gap_deg(a: float, b: float) -> float:
    d = abs(a - b) % 360.0
    return min(d, 360.0 - d)


def _check_distinct_directions(path: str, targets, offsets) -> None:
    """No two trocars at one azimuth (offsets are clock angles, modulo 360 deg) and no
    target twice (a duplicate would count twice in the pooled statistics)."""
    for i in range(len(offsets)):
        for j in range(i):
            if _angle_gap_deg(offsets[i], offsets[j]) < MIN_SEPARATION_DEG:
                raise reject(path, f"scenario.trocars.offsets_deg[{i}]", offsets[i],
                             f"an azimuth at least {MIN_SEPARATION_DEG:g} deg from every other "
                             f"trocar (offsets_deg[{j}] = {offsets[j]:g}, modulo 360)")
    unit = []
    for i, (theta, phi) in enumerate(targets):
        th, ph = np.radians(theta), np.radians(phi)
        v = np.array([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)])
        for j, w in enumerate(unit):
            if np.degrees(np.arccos(np.clip(v @ w, -1.0, 1.0))) < 1e-6:
                raise reject(path, f"scenario.targets_deg[{i}]", [theta, phi],
                             f"a direction different from targets_deg[{j}] (a target given "
                             "twice counts twice in the pooled statistics)")
        unit.append(v)


def mirrored(targets, centre, side: int, offsets, kappa_deg: float):
    """A left eye: the right eye's study mirrored across the 12-6 o'clock meridian
    (the body frame's X-Z plane, Y -> -Y; docs/model.md section 13). Every clock angle
    phi -> -phi (targets, centre), the side 3 <-> 9 o'clock, the trocar offsets
    -> -offset (180 stays 180, the same azimuth as -180) and kappa -> -kappa."""
    def phi(p):
        return [p[0], -p[1] if p[1] != 0 else 0.0]

    return ([phi(t) for t in targets], None if centre is None else phi(centre),
            9 if side == 3 else 3, [-o if abs(o) != 180.0 else 180.0 for o in offsets],
            -kappa_deg)


def laterality_of(data: dict) -> str:
    """The ``scenario.eye.laterality`` of a validated [scenario] table."""
    eye = data.get("eye", {}) if isinstance(data, dict) else {}
    return eye.get("laterality", "right") if isinstance(eye, dict) else "right"


def parse_scenario(path: str, data: dict) -> Scenario:
    """The validated ``Scenario`` of a ``[scenario]`` table."""
    sc = check_table(path, "scenario", data, SCENARIO["scenario"], subtables=SUBTABLES)
    sub = {s: check_table(path, f"scenario.{s}", data.get(s, {}), SCENARIO[f"scenario.{s}"])
           for s in SUBTABLES}
    if sc["targets_deg"] is None:
        raise InputError(f"{path}: scenario.targets_deg is missing (allowed: "
                         f"{SCENARIO['scenario']['targets_deg'].allowed()})")
    if not sc["through_image"]:
        given = [k for k in ("compensate_kappa", "image") if k in data] + [
            f"eye.{k}" for k in ("kappa_deg", "nodal_mm")
            if isinstance(data.get("eye"), dict) and k in data["eye"]]
        if given:
            raise unused_without_image(path, f"scenario.{given[0]}")
    eye, tro, rob, ins = dict(sub["eye"]), sub["trocars"], sub["robot"], sub["instrument"]
    laterality = eye.pop("laterality")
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
    _check_distinct_directions(path, sc["targets_deg"], tro["offsets_deg"])
    targets, centre, side = sc["targets_deg"], sc["centre_deg"], sc["side"]
    offsets = tro["offsets_deg"]
    if laterality == "left":
        targets, centre, side, offsets, eye["kappa_deg"] = mirrored(
            targets, centre, side, offsets, eye["kappa_deg"])
    bel = sub["belief"]
    if bel["trocar_position"] == "tracked" and not bel["placement_known"]:
        raise reject(path, "scenario.belief.placement_known", False,
                     "true with trocar_position = 'tracked' (a tracker sees the planted "
                     "trocar), or trocar_position = 'eye_pose'")
    planner = dict(sub["planner"])
    kw = dict(
        eye=EyeGeometry(**eye),
        image=FundusImage(d_pixel=sub["image"]["d_pixel"], fov_deg=sub["image"]["fov_deg"]),
        layout=TrocarLayout(ring_radius_mm=tro["ring_radius_mm"],
                            offsets_deg=tuple(offsets), side=side),
        planner=PlannerConfig(compensate_kappa=sc["compensate_kappa"], **planner),
        robot=RobotModel(**rob),
        instrument=Instrument(**ins),
        belief=BeliefModel(**bel),
        through_image=sc["through_image"],
    )
    try:
        return make_scenario(np.asarray(targets), centre, **kw)
    except ValueError as exc:  # targets imaged outside the fundus image
        raise InputError(f"{path}: scenario.targets_deg: {' '.join(str(exc).split())}") \
            from None
