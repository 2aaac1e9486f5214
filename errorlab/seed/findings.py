"""The seed's error-source protocol (Discussion, Fig. errorsourse) and its five findings.

The seed sweeps each source alone over +-10 deg (the instrument offset over +-1 mm) at
four targets 10 deg from the posterior pole and reads the slopes of the joint errors.
``seed_findings`` turns errorlab's fitted slopes into a verdict on each finding, in three
words computed from the slopes: "agrees", "tie" or "differs". "Only" / "mainly" joint A
is read as: the mean |slope| on the other joint is below ``MAINLY`` times that on A
(agrees); a tie when the two slopes are within a factor ``TIE`` of each other (neither
joint dominates); otherwise it differs. "Larger than the others" agrees at ``TIE`` (1.1)
times the largest of the others or more, is a tie within a factor 1.1 either way, and
differs below. ``findings_by_option`` repeats the verdicts under each belief option of
docs/model.md section 9a.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from ..model.workflow import Scenario, make_scenario

if TYPE_CHECKING:  # pandas is imported where it is used (0.4 s at start-up)
    import pandas as pd
SEED_TARGETS_DEG = ((170.0, 0.0), (170.0, 90.0), (170.0, 180.0), (170.0, 270.0))
SEED_CENTRE_DEG = (180.0, 0.0)
SEED_ANGLES_DEG = (-10.0, -5.0, -2.0, -1.0, 0.0, 1.0, 2.0, 5.0, 10.0)
SEED_OFFSETS_MM = (-1.0, -0.75, -0.5, -0.25, 0.0, 0.25, 0.5, 0.75, 1.0)
# The seed's swept sources: (1) alignment, (2) instrument offset, (4a) trocar roll,
# (4b) trocar yaw, (5) eye-pose detection.
SEED_SWEEPS = {
    "robot_alignment_z_deg": SEED_ANGLES_DEG,
    "instrument_offset_x_mm": SEED_OFFSETS_MM,
    "instrument_offset_y_mm": SEED_OFFSETS_MM,
    "trocar_roll_deg": SEED_ANGLES_DEG,
    "trocar_yaw_deg": SEED_ANGLES_DEG,
    "eye_detection_x_deg": SEED_ANGLES_DEG,
    "eye_detection_y_deg": SEED_ANGLES_DEG,
}
MAINLY = 0.25
TIE = 1.1
LARGER = TIE
T2, T4 = "theta2_error_deg", "theta4_error_deg"
VERDICTS = ("agrees", "tie", "differs")


class Finding(NamedTuple):
    finding: str  # the seed's number: 1, 2, 4a, 4b, 5
    seed: str  # what the seed says
    errorlab: str  # the slopes errorlab finds
    verdict: str  # agrees / tie / differs, from the slopes
    note: str  # the mechanism

    @property
    def agrees(self) -> bool:
        return self.verdict == "agrees"


def mainly_verdict(main: float, other: float) -> str:
    """'mainly the main joint': agrees below MAINLY, a tie within a factor TIE."""
    if other < MAINLY * main:
        return "agrees"
    if max(main, other) <= TIE * min(main, other):
        return "tie"
    return "differs"


def larger_verdict(size: float, others: float) -> str:
    """'larger than the others': agrees at TIE times the largest other, a tie within a
    factor TIE either way, differs below."""
    if size >= TIE * others:
        return "agrees"
    if size * TIE >= others:
        return "tie"
    return "differs"


def seed_scenario(**kwargs) -> Scenario:
    """The seed's sweep scenario: four targets 10 deg from the posterior pole."""
    return make_scenario(SEED_TARGETS_DEG, SEED_CENTRE_DEG, **kwargs)


def has_seed_sweep(sweeps) -> bool:
    """Whether a study sweeps every source the seed's findings are about."""
    need = {"robot_alignment_z_deg", "instrument_offset_x_mm", "instrument_offset_y_mm",
            "trocar_roll_deg", "trocar_yaw_deg", "eye_detection_x_deg", "eye_detection_y_deg"}
    return need <= set(sweeps)


def mean_abs_slope(fits: pd.DataFrame, source: str, output: str) -> float:
    s = fits[(fits.source == source) & (fits.output == output)]["slope"]
    return float(np.mean(np.abs(s))) if len(s) else float("nan")


def _alignment(fits) -> Finding:
    a2, a4 = mean_abs_slope(fits, "robot_alignment_z_deg", T2), \
        mean_abs_slope(fits, "robot_alignment_z_deg", T4)
    return Finding(
        "1", "robot-eye alignment about Z causes error only in theta2",
        f"|d theta2/d input| = {a2:.3f}, |d theta4/d input| = {a4:.3f} deg/deg",
        mainly_verdict(a2, a4),
        f"theta4 gets {a4 / a2:.0%} of theta2's slope, not zero: the rotation about the "
        "vertical through the RCM moves off-axis targets across the robot's X axis mostly, "
        "but a little along Y")


def _offset(fits) -> Finding:
    sub = fits[(fits.source == "instrument_offset_x_mm") & (fits.output == T2)]
    r2 = float(sub["r2"].min()) if len(sub) else float("nan")
    ox2 = mean_abs_slope(fits, "instrument_offset_x_mm", T2)
    oy4 = mean_abs_slope(fits, "instrument_offset_y_mm", T4)
    ox4 = mean_abs_slope(fits, "instrument_offset_x_mm", T4)
    return Finding(
        "2", "instrument offset is almost linear and affects theta2 and theta4",
        f"x offset: {ox2:.3f} deg/mm on theta2 (min R^2 {r2:.5f}), {ox4:.3f} on theta4; "
        f"y offset: {oy4:.3f} deg/mm on theta4",
        "agrees" if r2 > 0.999 and oy4 > 0.5 * ox2 else "differs",
        "Eq. (error2) is an arctan, nearly linear for |x| <= 1 mm; an offset along X bends "
        "theta2 and one along Y bends theta4, so a general offset affects both")


def _trocar(fits, belief) -> list[Finding]:
    r2, r4 = mean_abs_slope(fits, "trocar_roll_deg", T2), mean_abs_slope(fits,
                                                                         "trocar_roll_deg", T4)
    y2, y4 = mean_abs_slope(fits, "trocar_yaw_deg", T2), mean_abs_slope(fits,
                                                                        "trocar_yaw_deg", T4)
    return [
        Finding("4a", "trocar roll mainly affects theta4",
                f"theta2 {r2:.3f}, theta4 {r4:.3f} deg/deg", mainly_verdict(r4, r2),
                "roll turns the registered robot frame about the ring tangent (the robot's X)"
                if belief.trocar_angles == "registration" else
                "roll moves the trocar along the meridian about the eye centre (placement "
                "reading); the target sees the move under about half its central angle"),
        Finding("4b", "trocar yaw mainly affects theta2",
                f"theta2 {y2:.3f}, theta4 {y4:.3f} deg/deg", mainly_verdict(y2, y4),
                "yaw turns the registered robot frame about the sclera normal, which is "
                "tilted from the robot's Z, so part of it also reaches theta4"
                if belief.trocar_angles == "registration" else
                "yaw moves the trocar along the ring about the eye centre (placement "
                "reading), across the robot's Y-Z plane: theta2")]


def _eye_pose(fits, belief) -> Finding:
    def joint_size(src):
        return max(mean_abs_slope(fits, src, T2), mean_abs_slope(fits, src, T4))

    eye = max(joint_size("eye_detection_x_deg"), joint_size("eye_detection_y_deg"))
    others = {s: joint_size(s) for s in ("robot_alignment_z_deg", "trocar_roll_deg",
                                        "trocar_yaw_deg")}
    largest = max(others, key=others.get)
    ratio = eye / others[largest]
    return Finding(
        "5", "eye-pose detection error causes larger joint error than the others",
        f"eye detection {eye:.3f} deg/deg vs "
        + ", ".join(f"{k} {v:.3f}" for k, v in others.items()),
        larger_verdict(eye, others[largest]),
        f"the eye-pose error gives {ratio:.2f} times the slope of {largest}. "
        + _eye_pose_mechanism(belief))


def _eye_pose_mechanism(belief) -> str:
    """How an eye-pose detection error reaches the joints under ``belief`` (section 9a)."""
    together = (belief.trocar_position == "eye_pose" and belief.rcm == "true_trocar")
    if together:
        return ("The believed trocar comes from the eye pose and the robot docks on the "
                "true trocar: the error rotates the believed targets and trocar together "
                "about the eye centre, i.e. it rotates the robot frame, about 1 deg/deg")
    if belief.eye_reference == "limbus":
        return ("The believed eye turns about the limbus, so its centre moves too; with a "
                "tracked trocar or an RCM placed from the belief this restores about "
                "1 deg/deg")
    return ("With a tracked trocar (or the RCM placed from the belief) only the targets "
            "turn about the eye centre relative to the pivot: seen from the trocar on the "
            "far side, about half the error")


def seed_findings(fits: pd.DataFrame, belief=None) -> list[Finding]:
    """Verdict on each of the seed's findings from the fitted slopes (mean |slope| over
    the targets, in output units per input unit); the notes name the mechanism under
    ``belief`` (a ``BeliefModel``; default errorlab 0.1's)."""
    if belief is None:
        from ..model.scene import BeliefModel

        belief = BeliefModel()
    return [_alignment(fits), _offset(fits), *_trocar(fits, belief), _eye_pose(fits, belief)]


class OptionFindings(NamedTuple):
    """The seed's findings under one belief option value (docs/model.md section 9a)."""

    option: str  # a BeliefModel field
    value: object  # its value in this run
    is_study_choice: bool  # the study's own value (the main verdicts)
    findings: list  # [Finding]


def option_alternatives(belief) -> list:
    """(option, value) pairs: each belief option at each value other than ``belief``'s,
    the others kept (a combination the model refuses is left out)."""
    from ..model.scene import (
        EYE_REFERENCES,
        RCM_PLACEMENTS,
        TROCAR_ANGLE_READINGS,
        TROCAR_POSITIONS,
        BeliefModel,
    )

    values = {"trocar_position": TROCAR_POSITIONS, "placement_known": (True, False),
              "rcm": RCM_PLACEMENTS, "eye_reference": EYE_REFERENCES,
              "trocar_angles": TROCAR_ANGLE_READINGS}
    out = []
    for option, choices in values.items():
        for v in choices:
            if v == getattr(belief, option):
                continue
            try:
                BeliefModel(**{**belief.__dict__, option: v})
            except ValueError:
                continue
            out.append((option, v))
    return out
