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


class Source(NamedTuple):
    name: str
    unit: str
    side: str  # "world", "belief" or "both"
    seed_error: int  # the seed's error number (Discussion, (1)-(7))
    meaning: str
    default: Distribution
    default_why: str
    # The values the model is valid for, in the source's unit (see ``value_range``; the
    # eye radius and kappa are bounded through the true eye instead).
    bounds: tuple[float, float] = (-30.0, 30.0)


# Per-axis SD for the trocar pose detector: the seed's 3.06 +- 2.36 deg is the
# magnitude of a 2D angular error; a Rayleigh magnitude with mean 3.06 deg has a
# per-axis sigma of 3.06 / sqrt(pi / 2) = 2.44 deg.
TROCAR_POSE_SD_DEG = 3.06 / np.sqrt(np.pi / 2)

REGISTRY: dict[str, Source] = {s.name: s for s in [
    Source("robot_alignment_z_deg", "deg", "world", 1,
       "rotation of the robot about the microscope axis (Z) relative to the eye",
       normal(1.0), "assumed: manual robot set-up"),
    Source("instrument_offset_x_mm", "mm", "world", 2,
       "instrument-trocar offset x_error along the robot's X, bending theta2 (Eq. (error2))",
       normal(0.2), "assumed: manual alignment", (-5.0, 5.0)),
    Source("instrument_offset_y_mm", "mm", "world", 2,
       "instrument-trocar offset along the robot's Y, bending theta4 (Eq. (error2))",
       normal(0.2), "assumed: manual alignment", (-5.0, 5.0)),
    Source("joint_offset_theta2_deg", "deg", "world", 3,
       "kinematic error of joint theta2 (executed minus commanded)",
       normal(0.2), "seed: 0.2 deg encoder accuracy"),
    Source("joint_offset_theta4_deg", "deg", "world", 3,
       "kinematic error of joint theta4 (executed minus commanded)",
       normal(0.2), "seed: 0.2 deg encoder accuracy"),
    Source("joint_offset_depth_mm", "mm", "world", 3,
       "kinematic error of the depth joint Z (executed minus commanded)",
       normal(0.1), "assumed", (-10.0, 10.0)),
    Source("trocar_roll_deg", "deg", "world", 4,
       "error of the trocar frame the robot registers to, about the ring tangent",
       normal(float(TROCAR_POSE_SD_DEG)), "seed: trocar pose error 3.06 +- 2.36 deg (Rayleigh)"),
    Source("trocar_yaw_deg", "deg", "world", 4,
       "error of the trocar frame the robot registers to, about the sclera normal",
       normal(float(TROCAR_POSE_SD_DEG)), "seed: trocar pose error 3.06 +- 2.36 deg (Rayleigh)"),
    Source("trocar_placement_ring_mm", "mm", "both", 4,
       "trocar planted off its layout position along the limbal ring",
       normal(0.5), "assumed: trocars planted by hand", (-5.0, 5.0)),
    Source("trocar_placement_meridian_mm", "mm", "both", 4,
       "trocar planted off its layout position along the meridian (+ = posterior)",
       normal(0.5), "assumed: trocars planted by hand", (-5.0, 5.0)),
    Source("trocar_detection_ring_mm", "mm", "belief", 4,
       "error of the detected trocar position along the ring",
       normal(0.2), "assumed", (-5.0, 5.0)),
    Source("trocar_detection_meridian_mm", "mm", "belief", 4,
       "error of the detected trocar position along the meridian",
       normal(0.2), "assumed", (-5.0, 5.0)),
    Source("eye_tilt_x_deg", "deg", "both", 5,
       "eye tilted off the commanded alpha (about X)",
       uniform(-0.1, 0.1), "seed: manual tilting within +-0.1 deg", (-20.0, 20.0)),
    Source("eye_tilt_y_deg", "deg", "both", 5,
       "eye tilted off the commanded beta (about Y)",
       uniform(-0.1, 0.1), "seed: manual tilting within +-0.1 deg", (-20.0, 20.0)),
    Source("eye_detection_x_deg", "deg", "belief", 5,
       "error of the detected eye pose about X",
       normal(0.2), "seed: 0.2 deg encoder accuracy"),
    Source("eye_detection_y_deg", "deg", "belief", 5,
       "error of the detected eye pose about Y",
       normal(0.2), "seed: 0.2 deg encoder accuracy"),
    Source("kappa_deg", "deg", "world", 6,
       "true angle kappa minus the planner's 5 deg (acts through Function 1)",
       normal(1.5), "assumed: inter-subject spread", (-30.0, 30.0)),
    Source("eye_radius_mm", "mm", "world", 6,
       "true eyeball radius minus the planner's 12.1 mm",
       normal(0.5), "assumed: axial length SD about 1 mm", (-8.0, 8.0)),
    Source("d_pixel_percent", "%", "belief", 6,
       "error of the detected image diameter D_pixel (pixel scale), percent",
       normal(0.02), "docs/image.md: detection SD 0.008 % at noise 0.05, doubled",
       (-50.0, 50.0)),
    Source("microscope_level_x_deg", "deg", "world", 7,
       "tilt of the microscope image plane about X (moves the view centre)",
       normal(0.5), "assumed"),
    Source("microscope_level_y_deg", "deg", "world", 7,
       "tilt of the microscope image plane about Y (moves the view centre)",
       normal(0.5), "assumed"),
]}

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
