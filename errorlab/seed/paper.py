"""``errorlab paper``: the seed's computable figures next to errorlab's values."""

from __future__ import annotations

import numpy as np

from .. import seed
from ..model.execute import Instrument, bend_angle_rad
from ..model.eye import fovea_angle_deg
from ..model.robot import RobotModel, calibrate_robot, initial_position, working_angle_rad
from ..model.workflow import make_scenario, nominal_plan


def paper_rows() -> list[dict]:
    """Rows with keys quantity, seed, errorlab, unit, difference, how."""
    robot = RobotModel()
    sc = make_scenario([seed.EXAMPLE_TARGET_DEG], seed.EXAMPLE_TARGET_DEG)
    plan = nominal_plan(sc)
    pos_seed_gamma = initial_position(robot, np.radians(seed.GAMMA_DEG)).position_mm
    before = [float(np.degrees(v)) for v in working_angle_rad(robot, 0.0)]
    after = [float(np.degrees(v)) for v in working_angle_rad(robot, seed.INITIAL_POSITION_MM)]
    rows = [
        ("kappa2, fovea angle from the optical axis", seed.KAPPA2_DEG,
         float(fovea_angle_deg()), "deg", "Eqs. (foveaconpensate1-2), not fitted"),
        ("theta_error for x_error = 0.5 mm", seed.THETA_ERROR_DEG,
         float(np.degrees(bend_angle_rad(0.5, Instrument()))), "deg",
         "Eq. (error2), not fitted"),
        ("gamma for the target centre (150, 140) deg", seed.GAMMA_DEG,
         float(plan.gamma_deg), "deg", "Functions 3-4 on errorlab's geometry, not fitted"),
        ("initial position for that target", seed.INITIAL_POSITION_MM,
         float(plan.initial_position_mm), "mm", "grid search with errorlab's gamma"),
        ("initial position for gamma = -4.19 deg", seed.INITIAL_POSITION_MM,
         float(pos_seed_gamma), "mm", "grid search with the seed's gamma (calibrated row)"),
        ("theta2 working angle min, default position", seed.WORKING_ANGLE_BEFORE_DEG[0],
         before[0], "deg", "calibrated row"),
        ("theta2 working angle max, default position", seed.WORKING_ANGLE_BEFORE_DEG[1],
         before[1], "deg", "calibrated row"),
        ("theta2 working angle centre, default position", seed.WORKING_ANGLE_BEFORE_DEG[2],
         0.5 * (before[0] + before[1]), "deg", "from the calibrated rows"),
        ("theta2 working angle min at 5.90 mm", seed.WORKING_ANGLE_AFTER_DEG[0], after[0],
         "deg", "calibrated row"),
        ("theta2 working angle max at 5.90 mm", seed.WORKING_ANGLE_AFTER_DEG[1], after[1],
         "deg", "calibrated row"),
        ("theta2 working angle centre at 5.90 mm", seed.WORKING_ANGLE_AFTER_DEG[2],
         0.5 * (after[0] + after[1]), "deg", "from the calibrated rows"),
        ("robot initial tilt toward the posterior pole", 23.0,
         float(nominal_plan(make_scenario([[180.0, 0.0]], [180.0, 0.0])).theta_ini_deg),
         "deg", "centre of the seed's 23 +- 8 deg; not fitted"),
    ]
    out = []
    for q, s, e, u, how in rows:
        out.append({"quantity": q, "seed": s, "errorlab": round(e, 6), "unit": u,
                    "difference": round(e - s, 6), "how": how})
    return out


def calibration_note() -> str:
    fit = calibrate_robot()
    res = ", ".join(f"{r:+.3f}" for r in fit.residuals_deg)
    return (f"Calibrated: lever L = {fit.lever_mm:.4f} mm and stroke offset b = "
            f"{fit.stroke_offset_mm:.5f} mm, least squares to the five theta2 rows "
            f"(residuals {res} deg, RMS {fit.rms_deg:.3f} deg). Everything else is "
            "computed from the seed's constants and errorlab's stated geometry.")


def format_table(rows: list[dict]) -> str:
    w = max(len(r["quantity"]) for r in rows)
    lines = [f"{'quantity':<{w}}  {'seed':>9}  {'errorlab':>9}  {'diff':>8}  unit  how",
             "-" * (w + 60)]
    for r in rows:
        lines.append(f"{r['quantity']:<{w}}  {r['seed']:>9.3f}  {r['errorlab']:>9.3f}  "
                     f"{r['difference']:>+8.3f}  {r['unit']:<4}  {r['how']}")
    return "\n".join(lines)
