"""Right-handed rotation matrices (active rotations, angles in radians).

``rotx(a) @ v`` rotates the vector ``v`` by ``a`` about +X following the right-hand
rule; the same for ``roty`` and ``rotz``. These are the seed's ``rotx``/``roty``
(its Eq. (RCMshift) expansion is consistent with exactly these matrices).
All functions broadcast over leading axes of ``a``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..types import ArrayLike, Matrix3, Scalar, SinCos, Vec3
from .fastmath import sincos


def _stack(rows):
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def rotx(angle_rad: ArrayLike) -> Matrix3:
    """Rotation by ``angle_rad`` about +X: [[1,0,0],[0,c,-s],[0,s,c]]."""
    s, c = sincos(angle_rad)
    ones, zeros = jnp.ones_like(angle_rad), jnp.zeros_like(angle_rad)
    return _stack([[ones, zeros, zeros], [zeros, c, -s], [zeros, s, c]])


def roty(angle_rad: ArrayLike) -> Matrix3:
    """Rotation by ``angle_rad`` about +Y: [[c,0,s],[0,1,0],[-s,0,c]]."""
    s, c = sincos(angle_rad)
    ones, zeros = jnp.ones_like(angle_rad), jnp.zeros_like(angle_rad)
    return _stack([[c, zeros, s], [zeros, ones, zeros], [-s, zeros, c]])


def rotz(angle_rad: ArrayLike) -> Matrix3:
    """Rotation by ``angle_rad`` about +Z: [[c,-s,0],[s,c,0],[0,0,1]]."""
    s, c = sincos(angle_rad)
    ones, zeros = jnp.ones_like(angle_rad), jnp.zeros_like(angle_rad)
    return _stack([[c, -s, zeros], [s, c, zeros], [zeros, zeros, ones]])


# Rotations applied to vectors without forming matrices. Under vmap a 3x3 product is
# a batched dot that XLA's CPU backend runs as many tiny GEMMs; these closed forms
# are elementwise and fuse (``errorlab bench``).
def _parts(v):
    return v[..., 0], v[..., 1], v[..., 2]


def _materialised(parts):
    # Materialise each rotated vector: left to itself XLA's CPU fusion recomputes a
    # component in every consumer, and nested rotations multiply that (each component
    # feeds three at the next level) - 100x slower in errorlab bench without this.
    return jax.lax.optimization_barrier(jnp.stack(parts, axis=-1))


# Sums over a 3-axis written out: XLA's CPU backend hands small reductions to a
# library kernel (YNNPACK) that cost a quarter of the Monte Carlo model in a profile;
# written out they fuse with their producers.
def dot3(a: Vec3, b: Vec3) -> Scalar:
    """a . b over the last axis (size 3)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def norm3(a: Vec3) -> Scalar:
    """|a| over the last axis (size 3)."""
    return jnp.sqrt(dot3(a, a))


def blend(weights: jax.Array, points: jax.Array) -> Vec3:
    """sum_i weights[..., i] points[..., i, :] over a short, static axis of points."""
    return sum(weights[..., i, None] * points[..., i, :] for i in range(points.shape[-2]))


def negated(angle: SinCos) -> SinCos:
    """(sin, cos) of -a from those of a."""
    return SinCos(-angle.sin, angle.cos)


def angle_sum(*angles: SinCos) -> SinCos:
    """(sin, cos) of the sum of angles given by their (sin, cos), by the addition
    theorem: no trigonometry (a planned joint angle known by its sin and cos plus an
    error angle costs one sincos, of the error)."""
    s, c = angles[0]
    for sa, ca in angles[1:]:
        s, c = s * ca + c * sa, c * ca - s * sa
    return SinCos(s, c)


def atan2_sincos(y: ArrayLike, x: ArrayLike) -> SinCos:
    """(sin, cos) of atan2(y, x) without inverse trigonometry: (y, x) / |(y, x)|, and
    (0, 1) at the origin (atan2(0, 0) = 0)."""
    norm = jnp.sqrt(x * x + y * y)
    zero = norm == 0.0
    safe = jnp.where(zero, 1.0, norm)
    return SinCos(jnp.where(zero, 0.0, y / safe), jnp.where(zero, 1.0, x / safe))


def rotate_x(angle: SinCos, v: Vec3) -> Vec3:
    """rotx(a) @ v for a given by its (sin, cos), broadcasting a (...) over v (..., 3)."""
    s, c = angle
    x, y, z = _parts(v)
    return _materialised([x, c * y - s * z, s * y + c * z])


def rotate_y(angle: SinCos, v: Vec3) -> Vec3:
    """roty(a) @ v for a given by its (sin, cos)."""
    s, c = angle
    x, y, z = _parts(v)
    return _materialised([c * x + s * z, y, -s * x + c * z])


def rotate_z(angle: SinCos, v: Vec3) -> Vec3:
    """rotz(a) @ v for a given by its (sin, cos)."""
    s, c = angle
    x, y, z = _parts(v)
    return _materialised([c * x - s * y, s * x + c * y, z])


def rotate(axis: Vec3, angle: SinCos, v: Vec3) -> Vec3:
    """rot(axis, a) @ v for a given by its (sin, cos), by Rodrigues (docs/model.md
    section 1): v c + (k x v) s + k (k . v)(1 - c) with k the unit ``axis``."""
    s, c = angle
    kx, ky, kz = _parts(axis)
    x, y, z = _parts(v)
    along = (kx * x + ky * y + kz * z) * (1 - c)
    return _materialised([x * c + (ky * z - kz * y) * s + kx * along,
                          y * c + (kz * x - kx * z) * s + ky * along,
                          z * c + (kx * y - ky * x) * s + kz * along])
