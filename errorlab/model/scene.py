"""Function 2: the 6D poses of the eye and the trocars, as the world has them and as
the planner believes them.

The seed obtains these poses from detection (Sec. Function2) or, on the phantom, from
encoders and known geometry. errorlab makes them explicit inputs so that placement
errors (which move the world *and* what a correct detector reports) and detection
errors (which move only the belief) can perturb them separately.

* Eye pose: a tilt (alpha about X, then beta about Y) of the eye about its centre,
  body -> world rotation R = roty(beta) rotx(alpha) (seed Eq. (trocarshift)).
* Trocars: points on the sclera (the sphere of radius r, as the seed models it) on a
  ring of radius rho about the optical axis, at clock offsets (default -20, 0, +20 deg)
  from the main trocar at 3 o'clock (+Y) or 9 o'clock (-Y). rho = 3 mm / sin(20 deg)
  = 8.77 mm makes the side trocars sit "about +-3 mm" along X from the main one (seed
  Sec. strategy); the ring then lies 46.5 deg from the anterior pole, about 3.5 mm
  behind the limbus (pars plana), and the nominal robot tilt toward the posterior pole
  comes out at 23.2 deg, the centre of the seed's 23 +- 8 deg.
* Trocar frame (for roll and yaw): n = outward normal p/|p|, t = ring tangent
  normalize(p x ez) (+X for the 3 o'clock trocar), and b = n x t.
"""

from __future__ import annotations

import dataclasses
import numbers

import jax
import jax.numpy as jnp
import numpy as np

from ..types import ArrayLike, Matrix3, SinCos, SourceVector, TrocarPoints, Vec3
from .checks import check_positive, is_concrete
from .fastmath import sincos
from .pytree import pytree_dataclass, static_field
from .rotations import norm3, rotate, rotate_x, rotate_y, rotate_z, rotx, roty

RING_RADIUS_MM = 3.0 / np.sin(np.radians(20.0))
SIDES = (3, 9)


def side_azimuth_rad(side: int) -> float:
    """Clock angle phi of the main trocar: pi/2 for 3 o'clock (+Y), 3 pi/2 for 9 (-Y)."""
    if side not in SIDES:
        raise ValueError(f"trocar side = {side!r} is not allowed (allowed: 3, 9 o'clock)")
    return float(np.pi / 2) if side == 3 else float(3 * np.pi / 2)


def side_rotation_rad(side: int) -> float:
    """Rotation about Z that takes the 3 o'clock set-up to ``side`` (0 or pi)."""
    return side_azimuth_rad(side) - float(np.pi / 2)


@pytree_dataclass
class TrocarLayout:
    """Where the trocars are planted (seed Sec. strategy).

    ring_radius_mm : rho, distance of the trocar ring from the optical axis.
    offsets_deg : clock angle of each trocar relative to the main one [deg] (positive =
        clockwise on the image, toward +X for the 3 o'clock side).
    side : 3 or 9 (o'clock) - the side the robot stands on.
    """

    ring_radius_mm: float = float(RING_RADIUS_MM)
    offsets_deg: tuple = (-20.0, 0.0, 20.0)
    side: int = static_field(default=3)

    def __post_init__(self) -> None:
        side_azimuth_rad(self.side)
        check_positive("ring_radius_mm", self.ring_radius_mm, unit="mm")
        offsets = self.offsets_deg
        numeric = all(isinstance(v, numbers.Number | np.generic | np.ndarray | jax.Array)
                      for v in (offsets if isinstance(offsets, tuple | list) else [offsets]))
        # JAX rebuilds pytrees with placeholder leaves (jit lowering, tree_map): skip then
        if numeric and is_concrete(offsets):
            values = np.atleast_1d(np.asarray(offsets, dtype=float))
            if values.size < 1:
                raise ValueError("offsets_deg is empty (allowed: at least one trocar)")
            apart = np.abs(np.subtract.outer(values, values)) + np.eye(values.size) * 1e9
            if np.any(apart < 1e-6):
                i, j = np.unravel_index(np.argmin(apart), apart.shape)
                raise ValueError(
                    f"trocars {i} and {j} coincide (offsets_deg = {values[i]:g} and "
                    f"{values[j]:g}); "
                    "allowed: distinct azimuths"
                )


def trocar_positions(layout: TrocarLayout, radius_mm: ArrayLike) -> TrocarPoints:
    """Trocar points in the eye (body) frame, shape (N, 3) [mm]."""
    # Offsets add to the clock angle: clockwise on the image, toward +X (6 o'clock) from
    # the 3 o'clock trocar and toward -X (12 o'clock) from the 9 o'clock one.
    phi_rad = side_azimuth_rad(layout.side) + jnp.radians(jnp.asarray(layout.offsets_deg))
    rho = layout.ring_radius_mm
    z = jnp.sqrt(jnp.maximum(radius_mm**2 - rho**2, 0.0))
    phi = sincos(phi_rad)
    return jnp.stack([-rho * phi.cos, rho * phi.sin, jnp.broadcast_to(z, phi_rad.shape)],
                     axis=-1)


def trocar_frame(p: Vec3) -> tuple[Vec3, Vec3, Vec3]:
    """(t, b, n) unit vectors of the trocar frame at sclera point(s) p (see module doc)."""
    n = p / norm3(p)[..., None]
    t = jnp.cross(p, jnp.array([0.0, 0.0, 1.0]))
    t = t / norm3(t)[..., None]
    b = jnp.cross(n, t)
    return t, b, n


def displace_on_sphere(p: Vec3, ring_mm: ArrayLike, meridian_mm: ArrayLike) -> Vec3:
    """Move sclera point(s) p along the ring (about Z, arc ``ring_mm``, toward +t) and
    along the meridian (about t, arc ``meridian_mm``, positive = away from the limbus).

    Closed forms of rotz(-ring_mm / rho) and of Rodrigues' rotation about
    t = (q x ez) / |q x ez| (t is perpendicular to q, so q' = q cos a + (t x q) sin a,
    with t x q = (ez |q|^2 - q q_z) / rho_q): elementwise, no 3x3 products.
    """
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    return _displace(x, y, z, jnp.hypot(x, y), x * x + y * y + z * z, ring_mm, meridian_mm)


def displaced_trocars(layout: TrocarLayout, radius_mm: ArrayLike, ring_mm: ArrayLike,
                      meridian_mm: ArrayLike) -> TrocarPoints:
    """``displace_on_sphere(trocar_positions(layout, radius_mm), ring_mm, meridian_mm)``
    with the trigonometry evaluated once: every trocar of a layout lies at the same
    distance rho from the Z axis and |p| from the centre, so both arcs are the same
    angle for all of them."""
    points = trocar_positions(layout, radius_mm)
    rho = jnp.asarray(layout.ring_radius_mm, dtype=points.dtype)
    q2 = rho * rho + points[0, 2] * points[0, 2]
    return _displace(points[..., 0], points[..., 1], points[..., 2], rho, q2, ring_mm,
                     meridian_mm)


def _displace(x, y, z, rho, q2, ring_mm, meridian_mm) -> Vec3:
    """The two rotations of ``displace_on_sphere`` for points at distance rho from the Z
    axis and q2 = |p|^2 from the centre."""
    ring = sincos(ring_mm / rho)
    # rotz(-b) (x, y) = (x cos b + y sin b, -x sin b + y cos b) moves toward +t = p x ez
    qx, qy = x * ring.cos + y * ring.sin, -x * ring.sin + y * ring.cos
    # d/da of a rotation about t is t x q, which points to +Z (anterior); the posterior
    # direction (away from the limbus) is the negative angle.
    meridian = sincos(-meridian_mm / jnp.sqrt(q2))
    sin_over_rho = meridian.sin / rho
    return jnp.stack([qx * meridian.cos - sin_over_rho * qx * z,
                      qy * meridian.cos - sin_over_rho * qy * z,
                      z * meridian.cos + sin_over_rho * (q2 - z * z)], axis=-1)


TROCAR_POSITIONS = ("eye_pose", "tracked")
RCM_PLACEMENTS = ("true_trocar", "believed_trocar")
EYE_REFERENCES = ("centre", "limbus")
TROCAR_ANGLE_READINGS = ("registration", "placement")


@pytree_dataclass
class BeliefModel:
    """What the planner knows and where the robot docks (docs/model.md section 9a).

    trocar_position : "eye_pose" (the believed eye pose applied to the known layout) or
        "tracked" (a tracker sees the trocar: the true trocar + its detection error).
    placement_known : the planner knows where the trocars were planted (3D-printed
        phantom) or not (hand-planted); only with trocar_position = "eye_pose".
    rcm : "true_trocar" (the robot docks on the true trocar) or "believed_trocar" (it
        puts its RCM where the planner believes the chosen trocar is).
    eye_reference : "centre" or "limbus": the point the detected eye pose turns about.
    trocar_angles : "registration" (roll, yaw turn the robot's registered frame) or
        "placement" (they move the trocar on the sphere about the eye centre).

    The defaults are errorlab 0.1's model. All static: each choice is its own program.
    """

    trocar_position: str = static_field(default="eye_pose")
    placement_known: bool = static_field(default=True)
    rcm: str = static_field(default="true_trocar")
    eye_reference: str = static_field(default="centre")
    trocar_angles: str = static_field(default="registration")

    def __post_init__(self) -> None:
        for name, options in (("trocar_position", TROCAR_POSITIONS), ("rcm", RCM_PLACEMENTS),
                              ("eye_reference", EYE_REFERENCES),
                              ("trocar_angles", TROCAR_ANGLE_READINGS)):
            value = getattr(self, name)
            if value not in options:
                raise ValueError(f"{name} = {value!r} is not allowed (allowed: "
                                 f"{', '.join(options)})")
        if not isinstance(self.placement_known, bool):
            raise ValueError(f"placement_known = {self.placement_known!r} is not allowed "
                             "(allowed: true or false)")
        if self.trocar_position == "tracked" and not self.placement_known:
            raise ValueError("placement_known = false is not allowed with trocar_position = "
                             "'tracked' (a tracker sees the planted trocar; allowed: true, or "
                             "trocar_position = 'eye_pose')")

    def switch(self, name: str) -> bool:
        """The choice named by a ``BeliefSwitches`` field, as a bool."""
        return {"limbus": self.eye_reference == "limbus",
                "placement_angles": self.trocar_angles == "placement",
                "tracked": self.trocar_position == "tracked",
                "placement_known": self.placement_known,
                "believed_rcm": self.rcm == "believed_trocar"}[name]


@pytree_dataclass
class BeliefSwitches:
    """A ``BeliefModel``'s five choices as traced booleans (docs/model.md section 9a), in
    the scenario's ``belief`` field: one compiled program then serves every belief,
    where a ``BeliefModel`` (static) makes each choice a program of its own. The model
    computes both branches of each choice and selects one, value by value
    (``jnp.where``), so it takes more work per sample; the sweep kind uses it for the
    belief options it compares (a few hundred runs), not for sampling. Only for values:
    a derivative through an unselected branch that is not finite is not finite."""

    limbus: jax.Array  # eye_reference = "limbus"
    placement_angles: jax.Array  # trocar_angles = "placement"
    tracked: jax.Array  # trocar_position = "tracked"
    placement_known: jax.Array
    believed_rcm: jax.Array  # rcm = "believed_trocar"

    @classmethod
    def of(cls, belief: BeliefModel) -> BeliefSwitches:
        """The switches of ``belief`` (a checked ``BeliefModel``)."""
        return cls(**{f.name: np.bool_(belief.switch(f.name))
                      for f in dataclasses.fields(cls)})

    def switch(self, name: str) -> jax.Array:
        return getattr(self, name)


def turn_about_centre(p: Vec3, roll: SinCos, yaw: SinCos) -> Vec3:
    """rot(b, yaw) rot(t, roll) p with (t, b, n) the trocar frame at p: sclera point(s) p
    turned about axes through the eye centre (the placement reading of trocar roll and
    yaw, docs/model.md section 9a). Roll moves p along the meridian, yaw along the ring;
    both keep |p|."""
    tangent, binormal, _ = trocar_frame(p)
    return rotate(binormal, yaw, rotate(tangent, roll, p))


def reconstruction_error(points: Vec3, phi_rad: ArrayLike, dtheta_rad: ArrayLike,
                         dphi_rad: ArrayLike) -> Vec3:
    """rot(a, -dtheta) rotz(-dphi) p, a = (sin(phi + dphi), cos(phi + dphi), 0): the
    believed target moved by (dtheta, dphi) in polar angles about its nominal clock angle
    phi (docs/model.md section 9; exact for a point at (theta, phi))."""
    clock = sincos(dphi_rad)
    turned = rotate_z(SinCos(-clock.sin, clock.cos), points)
    meridian = sincos(phi_rad + dphi_rad)
    axis = jnp.stack([meridian.sin, meridian.cos, jnp.zeros_like(meridian.sin)], axis=-1)
    polar = sincos(dtheta_rad)
    return rotate(axis, SinCos(-polar.sin, polar.cos), turned)


def tilt_apply(alpha_rad: ArrayLike, beta_rad: ArrayLike, v: Vec3) -> Vec3:
    """roty(beta) rotx(alpha) v, elementwise (the hot-path form of ``tilt_matrix``)."""
    tilted_about_x = rotate_x(sincos(alpha_rad), v)
    return rotate_y(sincos(beta_rad), tilted_about_x)


def tilt_matrix(alpha_rad: ArrayLike, beta_rad: ArrayLike) -> Matrix3:
    """Body -> world rotation of the tilted eye, roty(beta) rotx(alpha), seed Eq. (trocarshift)."""
    return roty(beta_rad) @ rotx(alpha_rad)


@pytree_dataclass
class Perturbation:
    """One value of every error source (the units are in the names).

    All are zero in the nominal case. Sign convention: the value is what the world
    (or the detector) does relative to what the planner assumes; see errorlab.sources
    for each source's meaning and the side (world, belief, both) it acts on.
    """

    robot_alignment_z_deg: float = 0.0
    instrument_offset_x_mm: float = 0.0
    instrument_offset_y_mm: float = 0.0
    joint_offset_theta2_deg: float = 0.0
    joint_offset_theta4_deg: float = 0.0
    joint_offset_depth_mm: float = 0.0
    trocar_roll_deg: float = 0.0
    trocar_yaw_deg: float = 0.0
    trocar_placement_ring_mm: float = 0.0
    trocar_placement_meridian_mm: float = 0.0
    trocar_detection_ring_mm: float = 0.0
    trocar_detection_meridian_mm: float = 0.0
    eye_tilt_x_deg: float = 0.0
    eye_tilt_y_deg: float = 0.0
    eye_detection_x_deg: float = 0.0
    eye_detection_y_deg: float = 0.0
    kappa_deg: float = 0.0
    eye_radius_mm: float = 0.0
    d_pixel_percent: float = 0.0
    microscope_level_x_deg: float = 0.0
    microscope_level_y_deg: float = 0.0
    # Added in errorlab 0.2 (issue 12), after the first 21 so that their Philox streams
    # (numbered by position) and every earlier number stay put.
    trocar_pitch_deg: float = 0.0
    eye_centre_x_mm: float = 0.0
    eye_centre_y_mm: float = 0.0
    eye_centre_z_mm: float = 0.0
    eye_centre_detection_x_mm: float = 0.0
    eye_centre_detection_y_mm: float = 0.0
    eye_centre_detection_z_mm: float = 0.0
    rcm_offset_axial_mm: float = 0.0
    rcm_offset_ring_mm: float = 0.0
    rcm_offset_meridian_mm: float = 0.0
    instrument_attachment_mm: float = 0.0
    target_theta_deg: float = 0.0
    target_phi_deg: float = 0.0


PERTURBATION_FIELDS = tuple(Perturbation.__dataclass_fields__)


def perturbation_from_vector(x: SourceVector) -> Perturbation:
    """Perturbation from an array whose last axis follows ``PERTURBATION_FIELDS``."""
    x = jnp.asarray(x)
    return Perturbation(**{name: x[..., i] for i, name in enumerate(PERTURBATION_FIELDS)})
