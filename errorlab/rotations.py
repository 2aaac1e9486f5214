"""Right-handed rotation matrices (active rotations, angles in radians).

``rotx(a) @ v`` rotates the vector ``v`` by ``a`` about +X following the right-hand
rule; the same for ``roty`` and ``rotz``. These are the seed's ``rotx``/``roty``
(its Eq. (RCMshift) expansion is consistent with exactly these matrices).
All functions broadcast over leading axes of ``a``.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._fastmath import sincos


def _stack(rows):
    return jnp.stack([jnp.stack(r, axis=-1) for r in rows], axis=-2)


def rotx(a):
    """Rotation by ``a`` [rad] about +X: [[1,0,0],[0,c,-s],[0,s,c]]."""
    s, c = sincos(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return _stack([[o, z, z], [z, c, -s], [z, s, c]])


def roty(a):
    """Rotation by ``a`` [rad] about +Y: [[c,0,s],[0,1,0],[-s,0,c]]."""
    s, c = sincos(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return _stack([[c, z, s], [z, o, z], [-s, z, c]])


def rotz(a):
    """Rotation by ``a`` [rad] about +Z: [[c,-s,0],[s,c,0],[0,0,1]]."""
    s, c = sincos(a)
    o, z = jnp.ones_like(a), jnp.zeros_like(a)
    return _stack([[c, -s, z], [s, c, z], [z, z, o]])


def axis_angle(axis, a):
    """Rotation by ``a`` [rad] about the unit vector ``axis`` (Rodrigues' formula)."""
    axis = jnp.asarray(axis)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = jnp.zeros_like(x)
    k = _stack([[zero, -z, y], [z, zero, -x], [-y, x, zero]])
    a = jnp.asarray(a)[..., None, None]
    eye = jnp.eye(3, dtype=k.dtype)
    s, c = sincos(a)
    return eye + s * k + (1.0 - c) * (k @ k)

