"""The registry of error sources and their distributions.

Each source is one field of ``errorlab.model.scene.Perturbation``: a name with its unit,
the side of the model it perturbs (the world, the planner's belief, or both), its
meaning, the seed's number for it (Discussion, errors (1)-(7)) and a default
distribution. ``docs/model.md`` section 9 gives the mechanism of each.

Distributions map a uniform u in (0, 1) (or, for the normal, a standard normal z)
to the source's value; correlated sources share a Gaussian copula (``Correlation``).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np
from jax.scipy.special import ndtri

from .model.fastmath import ndtr
from .model.scene import PERTURBATION_FIELDS

KINDS = ("normal", "uniform", "truncnormal", "fixed")


@dataclasses.dataclass(frozen=True)
class Distribution:
    """A marginal distribution in the source's unit.

    normal(mean, sd); uniform(low, high); truncnormal(mean, sd, low, high) - the normal
    restricted to [low, high]; fixed(value) - no randomness (sweeps use it).
    """

    kind: str
    mean: float = 0.0
    sd: float = 0.0
    low: float = -np.inf
    high: float = np.inf
    value: float = 0.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"distribution = {self.kind!r} is not allowed "
                             f"(allowed: {', '.join(KINDS)})")
        if self.kind in ("normal", "truncnormal") and not self.sd >= 0:
            raise ValueError(f"sd = {self.sd:g} is negative (allowed: sd >= 0)")
        if self.kind in ("uniform", "truncnormal") and not self.low < self.high:
            raise ValueError(f"low = {self.low:g} is not below high = {self.high:g} "
                             "(allowed: low < high)")
        if self.kind == "uniform" and not (np.isfinite(self.low) and np.isfinite(self.high)):
            raise ValueError("uniform bounds must be finite (allowed: finite low < high)")
        if self.kind == "truncnormal" and self.sd == 0:
            raise ValueError("truncnormal needs sd > 0")

    @property
    def random(self) -> bool:
        return self.kind in ("uniform", "truncnormal") or (self.kind == "normal" and self.sd > 0)

    def from_normal(self, z):
        """Value for a standard-normal copula variable z (exact for the normal)."""
        if self.kind == "fixed":
            return jnp.full_like(z, self.value)
        if self.kind == "normal":
            return self.mean + self.sd * z
        return self.from_unit(ndtr(z))

    def from_unit(self, u):
        """Inverse CDF at u in (0, 1)."""
        if self.kind == "fixed":
            return jnp.full_like(u, self.value)
        if self.kind == "normal":
            return self.mean + self.sd * ndtri(u)
        if self.kind == "uniform":
            return self.low + (self.high - self.low) * u
        a = ndtr((self.low - self.mean) / self.sd)
        b = ndtr((self.high - self.mean) / self.sd)
        return jnp.clip(self.mean + self.sd * ndtri(a + u * (b - a)), self.low, self.high)

    @property
    def variance(self) -> float:
        """Variance of the marginal (used by the linear propagation)."""
        if self.kind == "fixed":
            return 0.0
        if self.kind == "normal":
            return self.sd**2
        if self.kind == "uniform":
            return (self.high - self.low) ** 2 / 12.0
        from scipy.stats import truncnorm

        a, b = (self.low - self.mean) / self.sd, (self.high - self.mean) / self.sd
        return float(truncnorm.var(a, b, loc=self.mean, scale=self.sd))

    @property
    def expectation(self) -> float:
        if self.kind == "fixed":
            return self.value
        if self.kind == "normal":
            return self.mean
        if self.kind == "uniform":
            return 0.5 * (self.low + self.high)
        from scipy.stats import truncnorm

        a, b = (self.low - self.mean) / self.sd, (self.high - self.mean) / self.sd
        return float(truncnorm.mean(a, b, loc=self.mean, scale=self.sd))

    @property
    def sd_equivalent(self) -> float:
        return float(np.sqrt(self.variance))

    def scaled(self, factor: float) -> Distribution:
        """The same shape with its spread about the centre multiplied by ``factor``."""
        if self.kind == "fixed":
            return self
        if self.kind == "normal":
            return dataclasses.replace(self, sd=self.sd * factor)
        if self.kind == "uniform":
            c, h = 0.5 * (self.low + self.high), 0.5 * (self.high - self.low)
            return dataclasses.replace(self, low=c - h * factor, high=c + h * factor)
        return dataclasses.replace(self, sd=self.sd * factor,
                                   low=self.mean + (self.low - self.mean) * factor,
                                   high=self.mean + (self.high - self.mean) * factor)

    def shifted(self, delta: float) -> Distribution:
        """The same shape moved by ``delta`` (its expectation moves by ``delta``)."""
        if self.kind == "fixed":
            return dataclasses.replace(self, value=self.value + delta)
        if self.kind == "uniform":
            return dataclasses.replace(self, low=self.low + delta, high=self.high + delta)
        if self.kind == "normal":
            return dataclasses.replace(self, mean=self.mean + delta)
        return dataclasses.replace(self, mean=self.mean + delta, low=self.low + delta,
                                   high=self.high + delta)

    def describe(self) -> str:
        if self.kind == "fixed":
            return f"fixed {self.value:g}"
        if self.kind == "normal":
            return f"normal(mean {self.mean:g}, sd {self.sd:g})"
        if self.kind == "uniform":
            return f"uniform({self.low:g}, {self.high:g})"
        return f"truncnormal(mean {self.mean:g}, sd {self.sd:g}, [{self.low:g}, {self.high:g}])"


def normal(sd, mean=0.0):
    return Distribution("normal", mean=mean, sd=sd)


def uniform(low, high):
    return Distribution("uniform", low=low, high=high)


SCOPES = ("session", "trial", "target")
ORIGINS = ("seed", "derived", "assumed")


class Source(NamedTuple):
    name: str
    unit: str
    side: str  # "world", "belief" or "both"
    seed_error: int  # the seed's error number (Discussion, (1)-(7))
    meaning: str
    default: Distribution
    default_why: str  # where the default comes from, in words
    # The values the model is valid for, in the source's unit (see ``value_range``; the
    # eye radius and kappa are bounded through the true eye instead).
    bounds: tuple[float, float] = (-30.0, 30.0)
    # How often the error is drawn anew in an experiment (docs/model.md section 11):
    # once per session (the robot set up, the instrument attached once), per trial
    # (each repeat of the whole process) or per target.
    scope: str = "trial"
    # seed: a number the seed states; derived: computed from one (the conversion in
    # default_why); assumed: errorlab's assumption, no number in the seed.
    origin: str = "assumed"


# The trocar tracker of the seed's group (Colibri5, seed Sec. Function2): 3.06 +- 2.36 deg
# mean +- SD of the angular error of the cannula axis, a magnitude over two tangent axes.
# Its RMS is sqrt(3.06^2 + 2.36^2) = 3.86 deg; an isotropic 2D normal error with that
# second moment has sigma = RMS / sqrt(2) = 2.73 deg per axis. (A Rayleigh fit to the
# mean alone gives 2.44 deg, but the stated SD/mean 0.77 is not a Rayleigh's 0.52: the
# second moment is the number that fixes sigma.)
TROCAR_TRACKER_RMS_DEG = float(np.hypot(3.06, 2.36))
TROCAR_POSE_SD_DEG = TROCAR_TRACKER_RMS_DEG / np.sqrt(2.0)
_TRACKER_WHY = ("derived: the seed's trocar tracker 3.06 +- 2.36 deg (Sec. Function2), RMS "
                "3.86 deg over two tangent axes -> 2.73 deg per axis; not used in the seed's "
                "experiments (poses came from encoders and known geometry)")
_NO_JOINT = ("assumed: a few tenths of a degree for a calibrated robot; the seed states no "
             "joint accuracy (its 0.2 deg is the phantom's tilt-axis encoders)")

REGISTRY: dict[str, Source] = {s.name: s for s in [
    Source("robot_alignment_z_deg", "deg", "world", 1,
       "rotation of the robot about the microscope axis (Z) relative to the eye",
       normal(1.0), "assumed: manual robot set-up; no number in the seed", scope="session"),
    Source("instrument_offset_x_mm", "mm", "world", 2,
       "instrument-trocar offset x_error along the robot's X, bending theta2 (Eq. (error2))",
       normal(0.2), "assumed: manual alignment; no number in the seed", (-5.0, 5.0)),
    Source("instrument_offset_y_mm", "mm", "world", 2,
       "instrument-trocar offset along the robot's Y, bending theta4 (Eq. (error2))",
       normal(0.2), "assumed: manual alignment; no number in the seed", (-5.0, 5.0)),
    Source("joint_offset_theta2_deg", "deg", "world", 3,
       "kinematic error of joint theta2 (executed minus commanded)",
       normal(0.2), _NO_JOINT, scope="target"),
    Source("joint_offset_theta4_deg", "deg", "world", 3,
       "kinematic error of joint theta4 (executed minus commanded)",
       normal(0.2), _NO_JOINT, scope="target"),
    Source("joint_offset_depth_mm", "mm", "world", 3,
       "kinematic error of the depth joint Z (executed minus commanded)",
       normal(0.1), "assumed: no number in the seed", (-10.0, 10.0), scope="target"),
    Source("trocar_roll_deg", "deg", "world", 4,
       "trocar roll (seed 4a): registered robot frame turned about the ring tangent t, or "
       "(placement reading) the trocar moved along the meridian about the eye centre",
       normal(float(TROCAR_POSE_SD_DEG)), _TRACKER_WHY, origin="derived"),
    Source("trocar_yaw_deg", "deg", "world", 4,
       "trocar yaw (seed 4b): registered robot frame spun about the sclera normal n, or "
       "(placement reading) the trocar moved along the ring about the eye centre",
       normal(1.0), "assumed: the holder's marking thorn fixes the spin (seed Discussion: "
       "the yaw error is smaller than the roll); a cannula-axis tracker does not see it"),
    Source("trocar_placement_ring_mm", "mm", "both", 4,
       "trocar planted off its layout position along the limbal ring",
       normal(0.5), "assumed: trocars planted by hand; no number in the seed", (-5.0, 5.0)),
    Source("trocar_placement_meridian_mm", "mm", "both", 4,
       "trocar planted off its layout position along the meridian (+ = posterior)",
       normal(0.5), "assumed: trocars planted by hand; no number in the seed", (-5.0, 5.0)),
    Source("trocar_detection_ring_mm", "mm", "belief", 4,
       "error of the detected (or tracked) trocar position along the ring",
       normal(0.2), "assumed: no number in the seed", (-5.0, 5.0)),
    Source("trocar_detection_meridian_mm", "mm", "belief", 4,
       "error of the detected (or tracked) trocar position along the meridian",
       normal(0.2), "assumed: no number in the seed", (-5.0, 5.0)),
    Source("eye_tilt_x_deg", "deg", "both", 5,
       "eye tilted off the commanded alpha (about X)",
       uniform(-0.1, 0.1), "seed: the phantom tilted by hand within +-0.1 deg",
       (-20.0, 20.0), origin="seed"),
    Source("eye_tilt_y_deg", "deg", "both", 5,
       "eye tilted off the commanded beta (about Y)",
       uniform(-0.1, 0.1), "seed: the phantom tilted by hand within +-0.1 deg",
       (-20.0, 20.0), origin="seed"),
    Source("eye_detection_x_deg", "deg", "belief", 5,
       "error of the detected eye pose about X",
       normal(1.0), "assumed: eye-pose tracking from images in surgery, far worse than the "
       "0.2 deg encoders of the phantom's tilt axes (which the seed's experiments used)"),
    Source("eye_detection_y_deg", "deg", "belief", 5,
       "error of the detected eye pose about Y",
       normal(1.0), "assumed: eye-pose tracking from images in surgery, far worse than the "
       "0.2 deg encoders of the phantom's tilt axes (which the seed's experiments used)"),
    Source("kappa_deg", "deg", "world", 6,
       "true angle kappa minus the planner's 5 deg (acts through Function 1)",
       normal(1.5), "assumed: inter-subject spread", (-30.0, 30.0), scope="session"),
    Source("eye_radius_mm", "mm", "world", 6,
       "true eyeball radius minus the planner's 12.1 mm",
       normal(0.5), "assumed: axial length SD about 1 mm", (-8.0, 8.0), scope="session"),
    Source("d_pixel_percent", "%", "belief", 6,
       "error of the detected image diameter D_pixel (pixel scale), percent",
       normal(0.02), "derived: docs/image.md detection SD 0.008 % at noise 0.05, doubled",
       (-50.0, 50.0), origin="derived"),
    Source("microscope_level_x_deg", "deg", "world", 7,
       "tilt of the microscope image plane about X (moves the view centre)",
       normal(0.5), "assumed: no number in the seed", scope="session"),
    Source("microscope_level_y_deg", "deg", "world", 7,
       "tilt of the microscope image plane about Y (moves the view centre)",
       normal(0.5), "assumed: no number in the seed", scope="session"),
    Source("trocar_pitch_deg", "deg", "world", 4,
       "tilt of the cannula axis about b = n x t (the second sclera tangent): registered "
       "robot frame turned about b (with roll, the tracker's 2-DOF axis tilt)",
       normal(float(TROCAR_POSE_SD_DEG)), _TRACKER_WHY, origin="derived"),
    *[Source(f"eye_centre_{a}_mm", "mm", "world", 5,
             f"true eye centre displaced along world {a.upper()}, unknown to the planner",
             normal(0.2), "assumed: the eye held by a jig or the head fixed; no number in the "
             "seed", (-5.0, 5.0), scope="session") for a in "xyz"],
    *[Source(f"eye_centre_detection_{a}_mm", "mm", "belief", 5,
             f"error of the believed eye centre along world {a.upper()}",
             normal(0.2), "assumed: no number in the seed", (-5.0, 5.0)) for a in "xyz"],
    Source("rcm_offset_axial_mm", "mm", "world", 3,
       "robot's RCM off the dock along the cannula axis (sclera normal; + = out of the eye)",
       normal(0.3), "assumed: RCM calibration of the robot; no number in the seed",
       (-5.0, 5.0), scope="session"),
    Source("rcm_offset_ring_mm", "mm", "world", 3,
       "robot's RCM off the dock across the cannula, along the ring tangent t",
       normal(0.1), "assumed: RCM calibration of the robot; no number in the seed",
       (-5.0, 5.0), scope="session"),
    Source("rcm_offset_meridian_mm", "mm", "world", 3,
       "robot's RCM off the dock across the cannula, along b (+ = posterior)",
       normal(0.1), "assumed: RCM calibration of the robot; no number in the seed",
       (-5.0, 5.0), scope="session"),
    Source("instrument_attachment_mm", "mm", "world", 3,
       "instrument tip further along the instrument than the robot's kinematics assume "
       "(tool length or attachment depth; seed error 3, 'attaching the instrument')",
       normal(0.5), "assumed: attached by hand once per session; no number in the seed (a "
       "study may give it a mean)", (-10.0, 10.0), scope="session"),
    Source("target_theta_deg", "deg", "belief", 6,
       "direct error of Function 1 in theta (believed minus true; theta from the anterior "
       "pole)",
       normal(0.5), "seed: Function 1 measured theta -1.65 +- 0.50 deg (5 targets x 4 "
       "repeats); the SD here, the mean belongs to that set-up (kappa not compensated; "
       "+1.65 deg in errorlab's theta, D4)", scope="target", origin="seed"),
    Source("target_phi_deg", "deg", "belief", 6,
       "direct error of Function 1 in the clock angle phi (believed minus true)",
       normal(1.44), "seed: Function 1 measured phi 0.81 +- 1.44 deg; the SD here, the mean "
       "belongs to that set-up", scope="target", origin="seed"),
]}

for _s in REGISTRY.values():
    assert _s.scope in SCOPES and _s.origin in ORIGINS, _s.name
    # the origin and the text agree: "seed: ...", "derived: ..." or "assumed: ..."
    assert _s.default_why.startswith(_s.origin + ":"), _s.name

assert tuple(REGISTRY) == PERTURBATION_FIELDS, "registry and Perturbation must agree"
SOURCE_INDEX = {name: i for i, name in enumerate(REGISTRY)}

# The true eye the model is valid for (docs/model.md, "Physical ranges").
EYE_RADIUS_RANGE_MM = (8.0, 16.0)
KAPPA_RANGE_DEG = (-15.0, 15.0)
# A normal source's values are checked over mean +- NORMAL_REACH sd: a draw falls outside
# with probability 2e-9, so a run of 10^8 samples meets about one such draw.
NORMAL_REACH = 6.0


def value_range(name: str, scenario) -> tuple[float, float, str]:
    """(low, high, why): the values of source ``name`` the model is valid for in
    ``scenario``. The eye radius error keeps the true eye in EYE_RADIUS_RANGE_MM, outside
    the trocar ring and around the nodal point; the kappa error keeps the true kappa in
    KAPPA_RANGE_DEG; the others have fixed bounds (``Source.bounds``)."""
    src = get_source(name)
    low, high = src.bounds
    if name == "eye_radius_mm":
        r = float(scenario.eye.radius_mm)
        ring = float(scenario.layout.ring_radius_mm)
        nodal = float(scenario.eye.nodal_mm)
        floor = max(EYE_RADIUS_RANGE_MM[0], ring + 0.05, nodal / 2 + 0.05)
        return (floor - r, EYE_RADIUS_RANGE_MM[1] - r,
                f"a true radius {r:g} mm + error in [{floor:g}, {EYE_RADIUS_RANGE_MM[1]:g}] mm: "
                f"{EYE_RADIUS_RANGE_MM[0]:g}-{EYE_RADIUS_RANGE_MM[1]:g} mm, outside the trocar "
                f"ring ({ring:g} mm) and beyond half the nodal distance ({nodal / 2:g} mm)")
    if name == "kappa_deg":
        k = float(scenario.eye.kappa_deg)
        return (KAPPA_RANGE_DEG[0] - k, KAPPA_RANGE_DEG[1] - k,
                f"a true kappa {k:g} deg + error in [{KAPPA_RANGE_DEG[0]:g}, "
                f"{KAPPA_RANGE_DEG[1]:g}] deg")
    return low, high, f"values in [{low:g}, {high:g}] {src.unit}"


def range_text(name: str) -> str:
    """The allowed values of a source, in words (``errorlab sources``)."""
    src = get_source(name)
    if name == "eye_radius_mm":
        return (f"true radius in [{EYE_RADIUS_RANGE_MM[0]:g}, {EYE_RADIUS_RANGE_MM[1]:g}] mm, "
                "beyond the trocar ring and half the nodal distance")
    if name == "kappa_deg":
        return f"true kappa in [{KAPPA_RANGE_DEG[0]:g}, {KAPPA_RANGE_DEG[1]:g}] deg"
    return f"[{src.bounds[0]:g}, {src.bounds[1]:g}] {src.unit}"


def distribution_reach(dist: Distribution) -> tuple[float, float]:
    """The interval of values a distribution is checked over (see NORMAL_REACH)."""
    if dist.kind == "fixed":
        return dist.value, dist.value
    if dist.kind == "normal":
        return dist.mean - NORMAL_REACH * dist.sd, dist.mean + NORMAL_REACH * dist.sd
    return dist.low, dist.high


def get_source(name: str) -> Source:
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown source {name!r} (allowed: see 'errorlab sources')") from None


class Correlation(NamedTuple):
    """Correlation matrix between named sources (Gaussian copula)."""

    names: tuple[str, ...]
    matrix: np.ndarray


def check_correlation(corr: Correlation) -> np.ndarray:
    """Validate and return the Cholesky factor of the correlation matrix."""
    m = np.asarray(corr.matrix, dtype=float)
    k = len(corr.names)
    if m.shape != (k, k):
        raise ValueError(f"correlation matrix has shape {m.shape}; allowed: ({k}, {k}) "
                         f"for sources {list(corr.names)}")
    for n in corr.names:
        get_source(n)
    if len(set(corr.names)) != k:
        raise ValueError(f"correlation names repeat a source: {list(corr.names)}")
    for i in range(k):
        if m[i, i] != 1.0:
            raise ValueError(f"entry [{i}][{i}] = {float(m[i, i])!r} is not allowed (allowed: "
                             "1, the unit diagonal of a correlation matrix)")
        for j in range(k):
            if abs(m[i, j]) > 1.0:
                raise ValueError(f"entry [{i}][{j}] = {float(m[i, j])!r} is not allowed "
                                 "(allowed: a correlation in [-1, 1])")
            if abs(m[i, j] - m[j, i]) > 1e-12:
                raise ValueError(f"entry [{i}][{j}] = {float(m[i, j])!r} differs from [{j}][{i}] = "
                                 f"{float(m[j, i])!r} (allowed: a symmetric matrix)")
    try:
        return np.linalg.cholesky(m)
    except np.linalg.LinAlgError:
        raise ValueError("correlation matrix is not positive definite "
                         "(allowed: a valid correlation matrix)") from None
