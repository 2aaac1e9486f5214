"""The seed paper's stated numbers: measured errors and computable figures.

Values are copied from the seed (``../shared/seed-numbers.md``); errorlab compares its
predictions with the measured rows and reproduces the computable ones (``paper``).
"""

from __future__ import annotations

from typing import NamedTuple


class Measured(NamedTuple):
    label: str
    section: str
    theta2_error_deg: tuple[float, float] | None  # (mean, sd) of the measured errors
    theta4_error_deg: tuple[float, float] | None
    depth_error_mm: tuple[float, float] | None
    note: str
    trials: int = 4  # repeats of the whole process, each at every target (seed-numbers.md)


MEASURED = {
    "function5": Measured(
        "Function 5 (targets in polar coordinates, 4 x 4)", "exfunction3-5",
        (0.23, 0.99), (-0.91, 1.07), (0.68, 0.87),
        "eye pose from encoders, trocar holes known: sources (1)-(3) only"),
    "whole_workflow": Measured(
        "whole workflow, Functions 1, 3-5 (4 trials)", "exfunction1,3-5",
        (0.13, 1.65), (-1.40, 1.13), (1.80, 1.51),
        "adds Function 1 (cornea as pixel reference, kappa not compensated)"),
    "silicon_phantom": Measured(
        "silicon phantom eye, trocars planted by hand (4 repeats)", "exphantomeye",
        (1.07, 2.98), (-0.90, 1.42), (2.05, 1.67),
        "adds manual trocar placement"),
}

FUNCTION1_MEASURED = {"theta_deg": (-1.65, 0.50), "phi_deg": (0.81, 1.44)}
FUNCTION3_MEASURED_MM = (0.45, 0.21)

# Computable figures of the seed (seed-numbers.md, "Computable figures").
KAPPA2_DEG = 6.77
THETA_ERROR_DEG = 1.91  # Eq. (error2) at x_error = 0.5 mm, 35 mm instrument, 20 mm inserted
GAMMA_DEG = -4.19  # target centre (150, 140) deg
INITIAL_POSITION_MM = 5.90
WORKING_ANGLE_BEFORE_DEG = (-9.86, 9.51, -0.18)  # min, max, centre at the default position
WORKING_ANGLE_AFTER_DEG = (-13.88, 5.39, -4.25)  # after moving to 5.90 mm
EXAMPLE_TARGET_DEG = (150.0, 140.0)
