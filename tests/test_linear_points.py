"""The linearisation's normal points (``propagate.linear.GAUSS3_FILE``): shipped as data,
the scrambled Sobol' set they were made from, and no scipy.stats in a run."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from errorlab.propagate import linear


def test_the_shipped_points_are_the_scrambled_sobol_normals_bit_for_bit():
    # made from scipy.stats.qmc here: a file of other points (or another scrambling in a
    # new scipy, which would then need a decision, not a silent new table) fails
    shipped = linear._gauss3()
    assert shipped.dtype == np.float64 and shipped.shape == (2**16, 3)
    assert shipped.tobytes() == linear.make_gauss3(16).tobytes()
    # and the points are standard normals: QMC moments far closer than 2^16 random draws
    # would give (about 4e-3 for the mean)
    assert np.abs(shipped.mean(axis=0)).max() < 1e-4
    assert np.abs(np.cov(shipped.T) - np.eye(3)).max() < 1e-3


def test_the_expected_norm_of_a_standard_normal_vector():
    # E|d| for d ~ N(0, I_3) is the chi distribution's mean with 3 degrees of freedom,
    # 2 sqrt(2 / pi); E|d|^2 = 3 exactly
    mean, sd = linear.norm_moments(np.zeros(3), np.eye(3))
    assert abs(mean / (2 * np.sqrt(2 / np.pi)) - 1) < 1e-4
    assert abs(mean**2 + sd**2 - 3.0) < 1e-12


def test_a_linearisation_imports_no_scipy_stats():
    code = ("import sys, numpy as np; import errorlab; errorlab.enable_x64(); "
            "from errorlab.propagate import linear; "
            "linear.norm_moments(np.array([0.1, 0.0, 0.2]), np.eye(3)); "
            "print('scipy.stats' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False"]
