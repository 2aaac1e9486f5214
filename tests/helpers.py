"""NumPy rotations of docs/model.md section 1, shared by the model tests.

Written from the document, not imported from errorlab, so that the tests check the
model against an independent statement of the conventions. Each broadcasts over the
leading axes of the angle: a scalar angle gives one (3, 3) matrix, an angle of shape
(...) a stack of shape (..., 3, 3).
"""

import numpy as np


def _matrix(rows):
    return np.stack([np.stack(row, axis=-1) for row in rows], axis=-2)


def rotx(a):
    """[[1, 0, 0], [0, c, -s], [0, s, c]] for an angle a [rad]."""
    c, s, one, zero = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return _matrix([[one, zero, zero], [zero, c, -s], [zero, s, c]])


def roty(a):
    """[[c, 0, s], [0, 1, 0], [-s, 0, c]] for an angle a [rad]."""
    c, s, one, zero = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return _matrix([[c, zero, s], [zero, one, zero], [-s, zero, c]])


def rotz(a):
    """[[c, -s, 0], [s, c, 0], [0, 0, 1]] for an angle a [rad]."""
    c, s, one, zero = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return _matrix([[c, -s, zero], [s, c, zero], [zero, zero, one]])


def rodrigues(n, a):
    """rot(n, a) = I + sin(a) K + (1 - cos(a)) K^2, K the cross-product matrix of the
    unit vector along n (n need not be unit)."""
    n = np.asarray(n, dtype=float) / np.linalg.norm(n)
    k = np.array([[0, -n[2], n[1]], [n[2], 0, -n[0]], [-n[1], n[0], 0]])
    return np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k


# A small calibration study that passes validation (test_calibration runs it;
# test_bad_input breaks it one key at a time).
CALIBRATION_STUDY = """\
[study]
kind = "calibration"
[scenario]
targets_deg = [[160, 80], [170, 100]]
centre_deg = [165, 90]
[sources.robot_alignment_z_deg]
sd = 1.0
scope = "session"
[sources.joint_offset_theta2_deg]
sd = 0.2
scope = "target"
[sources.joint_offset_theta4_deg]
sd = 0.2
scope = "target"
[calibration]
experiment = "function5"
outputs = ["theta2_error_deg", "theta4_error_deg"]
seed = 3
chains = 2
warmup = 100
samples = 200
predictive_draws = 100
[parameters.kinematics_scale]
kind = "scale"
sources = ["joint_offset_theta2_deg", "joint_offset_theta4_deg"]
prior = "lognormal"
median = 1.0
sd_log = 1.0
[parameters.alignment_mean_deg]
kind = "mean"
source = "robot_alignment_z_deg"
prior = "normal"
mean = 0.0
sd = 1.0
[variants.other]
experiment = "whole_workflow"
"""
