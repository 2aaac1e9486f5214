"""One-at-a-time sweeps following the seed's protocol (Discussion, Fig. errorsourse).

Each source in turn is set to each value of its sweep (all others zero), the workflow
is planned and executed, and a least-squares line error = slope * input + intercept
is fitted per source, target and joint. ``seed_findings`` turns the slopes into a
verdict on each of the seed's five findings. "Only" / "mainly" joint A is read as: the
mean |slope| on the other joint is below ``MAINLY`` times that on A; "larger" as at
least ``LARGER`` times the largest of the others.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pandas as pd

from ..model.scene import PERTURBATION_FIELDS
from ..model.workflow import Scenario, make_scenario
from ..sources import get_source
from .problem import OUTPUTS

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
JOINTS = ("theta2_deg", "theta4_deg", "depth_mm")
MAINLY = 0.25
LARGER = 1.1


def seed_scenario(**kwargs) -> Scenario:
    return make_scenario(SEED_TARGETS_DEG, SEED_CENTRE_DEG, **kwargs)


def run_sweep(scenario: Scenario, sweeps: dict) -> pd.DataFrame:
    """Long table: source, value, target, theta_deg, phi_deg and every output."""
    rows, names, values = [], [], []
    for name, vals in sweeps.items():
        get_source(name)
        for v in vals:
            x = np.zeros(len(PERTURBATION_FIELDS))
            x[PERTURBATION_FIELDS.index(name)] = v
            rows.append(x)
            names.append(name)
            values.append(float(v))
    xs = jnp.asarray(np.array(rows))

    from .problem import Problem

    p = Problem(scenario, {})
    outs = np.asarray(p.evaluate_jit(xs).outputs)  # (n, T, K)
    t = np.asarray(scenario.targets_deg)
    frames = []
    for j in range(outs.shape[1]):
        d = {"source": names, "value": values, "target": j, "theta_deg": t[j, 0],
             "phi_deg": t[j, 1]}
        d.update({k: outs[:, j, i] for i, k in enumerate(OUTPUTS)})
        frames.append(pd.DataFrame(d))
    return pd.concat(frames, ignore_index=True)


def fit_lines(table: pd.DataFrame, outputs=JOINTS) -> pd.DataFrame:
    """Least-squares line per (source, target, output): slope, intercept, R^2, and the
    largest deviation from the line (a measure of nonlinearity)."""
    out = []
    for (src, tgt), g in table.groupby(["source", "target"], sort=False):
        x = g["value"].to_numpy()
        for k in outputs:
            y = g[k].to_numpy()
            slope, intercept = np.polyfit(x, y, 1)
            resid = y - (slope * x + intercept)
            ss = np.sum((y - y.mean()) ** 2)
            # a joint the source does not move (|y| ~ 1e-16) is fitted exactly by a
            # flat line: R^2 = 1 rather than the ratio of two rounding errors
            flat = np.max(np.abs(y - y.mean())) < 1e-9
            r2 = 1.0 if flat else 1.0 - np.sum(resid**2) / ss
            if flat:
                slope = 0.0
            out.append({"source": src, "target": tgt, "output": k, "slope": slope,
                        "intercept": intercept, "r2": r2,
                        "max_deviation": float(np.max(np.abs(resid)))})
    return pd.DataFrame(out)


def _mean_abs_slope(fits, source, output):
    s = fits[(fits.source == source) & (fits.output == output)]["slope"]
    return float(np.mean(np.abs(s))) if len(s) else float("nan")


def seed_findings(fits: pd.DataFrame) -> list[dict]:
    """Verdict on each of the seed's findings from the fitted slopes (mean |slope| over
    the targets, in output units per input unit)."""
    m = lambda s, o: _mean_abs_slope(fits, s, o)  # noqa: E731
    res = []

    a2, a4 = m("robot_alignment_z_deg", "theta2_deg"), m("robot_alignment_z_deg", "theta4_deg")
    res.append(dict(
        finding="1", seed="robot-eye alignment about Z causes error only in theta2",
        errorlab=f"|d theta2/d input| = {a2:.3f}, |d theta4/d input| = {a4:.3f} deg/deg",
        agrees=bool(a4 < MAINLY * a2),
        note=(f"theta4 gets {a4 / a2:.0%} of theta2's slope, not zero: the rotation about "
              "the vertical through the RCM moves off-axis targets across the robot's X "
              "axis mostly, but a little along Y")))

    sub = fits[(fits.source == "instrument_offset_x_mm") & (fits.output == "theta2_deg")]
    r2 = float(sub["r2"].min()) if len(sub) else float("nan")
    ox2, oy4 = m("instrument_offset_x_mm", "theta2_deg"), m("instrument_offset_y_mm", "theta4_deg")
    ox4 = m("instrument_offset_x_mm", "theta4_deg")
    res.append(dict(
        finding="2", seed="instrument offset is almost linear and affects theta2 and theta4",
        errorlab=(f"x offset: {ox2:.3f} deg/mm on theta2 (min R^2 {r2:.5f}), {ox4:.3f} on "
                  f"theta4; y offset: {oy4:.3f} deg/mm on theta4"),
        agrees=bool(r2 > 0.999 and oy4 > 0.5 * ox2),
        note="Eq. (error2) is an arctan, nearly linear for |x| <= 1 mm; an offset along X "
             "bends theta2 and one along Y bends theta4, so a general offset affects both"))

    r2_, r4_ = m("trocar_roll_deg", "theta2_deg"), m("trocar_roll_deg", "theta4_deg")
    res.append(dict(
        finding="4a", seed="trocar roll mainly affects theta4",
        errorlab=f"theta2 {r2_:.3f}, theta4 {r4_:.3f} deg/deg", agrees=bool(r2_ < MAINLY * r4_),
        note="roll turns the registered robot frame about the ring tangent (the robot's X)"))

    y2, y4 = m("trocar_yaw_deg", "theta2_deg"), m("trocar_yaw_deg", "theta4_deg")
    res.append(dict(
        finding="4b", seed="trocar yaw mainly affects theta2",
        errorlab=f"theta2 {y2:.3f}, theta4 {y4:.3f} deg/deg", agrees=bool(y4 < MAINLY * y2),
        note="yaw turns the registered robot frame about the sclera normal, which is "
             "tilted from the robot's Z, so part of it also reaches theta4"))

    def joint_size(src):
        return max(m(src, "theta2_deg"), m(src, "theta4_deg"))

    eye = max(joint_size("eye_detection_x_deg"), joint_size("eye_detection_y_deg"))
    others = {s: joint_size(s) for s in ("robot_alignment_z_deg", "trocar_roll_deg",
                                        "trocar_yaw_deg")}
    res.append(dict(
        finding="5", seed="eye-pose detection error causes larger joint error than the others",
        errorlab=(f"eye detection {eye:.3f} deg/deg vs "
                  + ", ".join(f"{k} {v:.3f}" for k, v in others.items())),
        agrees=bool(eye > LARGER * max(others.values())),
        note=("errorlab's robot docks on the true trocar, so an eye-pose detection error, "
              "which rotates the believed target and trocar together about the eye "
              "centre, turns the RCM-to-target direction by exactly the error: 1 deg/deg, "
              "the same as a trocar roll and more than the alignment or yaw. The seed's "
              "larger effect would need the RCM itself placed from the believed pose")))
    return res
