"""The one vocabulary of what a trial reports: its outputs and its flags.

Every output is an error of the workflow for one target (docs/model.md section 9), in
the order of the last axis of ``Evaluation.outputs``; every flag is a per-target
boolean of ``Evaluation.flags``. Study files, summary.json, the CSV tables, the report
and the figures all take their names, units, labels and meanings from here.

Output names say that they are errors (``theta2_error_deg``, not ``theta2_deg``, which
in ``Plan`` is the planned angle). The names of errorlab 0.1 (``theta2_deg``,
``theta4_deg``, ``depth_mm``) are accepted in study files for one version
(``canonical``) and reported as renamed.
"""

from __future__ import annotations

from typing import NamedTuple


class Output(NamedTuple):
    name: str  # key in study files, summary.json and the tables
    unit: str
    label: str  # plain words for prose and tables ("θ2 error")
    symbol: str  # short, for axes and compact tables ("θ₂")
    meaning: str
    signed: bool  # False for norms (>= 0): P(|y| <= t) is then P(y <= t)


class Flag(NamedTuple):
    name: str
    meaning: str


OUTPUTS: tuple[Output, ...] = (
    Output("theta2_error_deg", "deg", "θ2 error", "θ₂",
           "theta2 error: planned minus the command that truly reaches the target", True),
    Output("theta4_error_deg", "deg", "θ4 error", "θ₄",
           "theta4 error: planned minus the command that truly reaches the target", True),
    Output("depth_error_mm", "mm", "Z error", "Z",
           "depth Z error: planned minus the depth that truly reaches the target", True),
    Output("tip_error_mm", "mm", "tip error", "tip",
           "distance on the retina from the target to where the instrument line meets it "
           "(lateral: a depth error alone does not change it)", False),
    Output("tip_gap_mm", "mm", "tip gap", "gap",
           "commanded tip to retina along the instrument (+ short, - pierces)", True),
    Output("visible_centre_error_mm", "mm", "visible-centre error", "centre",
           "true centre of the visible area to the target centre", False),
)
OUTPUT_NAMES: tuple[str, ...] = tuple(o.name for o in OUTPUTS)
BY_NAME: dict[str, Output] = {o.name: o for o in OUTPUTS}
# The joint-space outputs (the seed's measured quantities) and the four main outputs.
JOINTS: tuple[str, ...] = ("theta2_error_deg", "theta4_error_deg", "depth_error_mm")
MAIN: tuple[str, ...] = JOINTS + ("tip_error_mm",)
# Old names (errorlab 0.1), accepted in study files for one version.
OLD_NAMES: dict[str, str] = {"theta2_deg": "theta2_error_deg",
                             "theta4_deg": "theta4_error_deg", "depth_mm": "depth_error_mm"}

FLAGS: tuple[Flag, ...] = (
    Flag("trocar_switched", "the plan chose another trocar than the nominal plan"),
    Flag("outside_working_angle", "the planned theta2 lies outside the working angle"),
    Flag("outside_visible", "the target lies outside the visible area"),
    Flag("tilt_limited", "the eye tilt hit its limit"),
    Flag("theta_ini_limited", "the robot's initial tilt hit the end of its range"),
    Flag("initial_position_at_limit", "the initial actuator position hit the stroke end"),
    Flag("misses_retina", "the instrument line misses the retina"),
    Flag("depth_out_of_range", "the insertion is deeper than max_depth_mm"),
)
FLAG_NAMES: tuple[str, ...] = tuple(f.name for f in FLAGS)


def index(name: str) -> int:
    """Position of output ``name`` on the outputs axis."""
    return OUTPUT_NAMES.index(name)


def unit(name: str) -> str:
    return BY_NAME[name].unit


def canonical(name: str) -> str:
    """The current name of an output (old names map to new ones; others pass through)."""
    return OLD_NAMES.get(name, name)


def axis_label(name: str, with_unit: bool = True) -> str:
    """'θ₂ error (deg)': the label of a plot axis."""
    o = BY_NAME[name]
    label = o.label.replace("θ2", "θ₂").replace("θ4", "θ₄")
    return f"{label} ({o.unit})" if with_unit else label
