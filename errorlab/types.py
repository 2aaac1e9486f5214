"""Types of the model's arrays: named-axis aliases and the (sin, cos) pair.

Convention. An alias is ``typing.Annotated[jax.Array, "axes"]``: the string names the
array's axes, outermost first, as jaxtyping writes them (``"... targets 3"``), and the
unit is in the variable's name (``_mm``, ``_deg``, ``_rad``), not in the type. ``...``
stands for any leading (batch) axes: the model is written for one sample and vmapped,
so inside it ``...`` is usually empty. The annotations document; nothing checks them at
run time (jaxtyping is not a dependency). Axis names:

* ``targets``: the targets of a scenario (T), in the order of ``targets_deg``;
* ``points``: targets and the centre (T + 1, the centre last);
* ``trocars``: the trocars of a layout (N), in the order of ``offsets_deg``;
* ``grid``: the initial positions of the seed's grid search;
* ``3``: x, y, z of a frame; ``2``: an image pixel (x, y) or (theta, phi).

``ArrayLike`` (re-exported from ``jax.typing``) is a number or an array of any shape,
what the checked, non-traced entry points accept.

``SinCos`` is the (sin, cos) pair by which the hot path carries an angle it never
evaluates (docs/model.md sections 8, 9 and D10). It is a NamedTuple, hence a pytree:
it passes through ``jit``, ``vmap`` and ``grad`` and unpacks as ``s, c = pair``.
"""

from __future__ import annotations

from typing import Annotated, NamedTuple

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

__all__ = ["ArrayLike", "Grid", "Matrix3", "Pixels", "PerTarget", "Points", "PolarDeg",
           "Scalar", "SinCos", "SourceVector", "StackedSinCos", "TargetPoints", "TrocarPoints",
           "TrocarWeights", "Vec3"]

#: A scalar, or one value per leading (batch) axis.
Scalar = Annotated[jax.Array, "..."]
#: A vector in a frame of docs/model.md section 2 [mm], or a direction.
Vec3 = Annotated[jax.Array, "... 3"]
#: A rotation matrix or a frame (columns are axes).
Matrix3 = Annotated[jax.Array, "... 3 3"]
#: One value per target.
PerTarget = Annotated[jax.Array, "... targets"]
#: One point per target.
TargetPoints = Annotated[jax.Array, "... targets 3"]
#: The targets followed by the centre (Function 1's output for a scenario).
Points = Annotated[jax.Array, "... points 3"]
#: One point per trocar.
TrocarPoints = Annotated[jax.Array, "... trocars 3"]
#: One weight per trocar.
TrocarWeights = Annotated[jax.Array, "... trocars"]
#: Pixel coordinates (x, y) on the fundus image [px].
Pixels = Annotated[jax.Array, "... 2"]
#: Polar angles (theta, phi) [deg], one row per target or point.
PolarDeg = Annotated[jax.Array, "... 2"]
#: The seed's grid of initial positions [mm].
Grid = Annotated[jax.Array, "grid"]
#: One value per error source, in the order of ``PERTURBATION_FIELDS``.
SourceVector = Annotated[jax.Array, "... 21"]
#: (sin, cos) pairs stacked on a last axis of size 2, as a record such as ``Plan`` keeps
#: them (one array per field); ``SinCos.stack`` and ``SinCos.unstack`` convert.
StackedSinCos = Annotated[jax.Array, "... 2"]


class SinCos(NamedTuple):
    """(sin a, cos a) of an angle a that the model does not evaluate.

    Both have the shape of the angle. ``sin**2 + cos**2 == 1`` to rounding for every
    pair the model makes (from ``fastmath.sincos``, a unit vector or the addition
    theorem).
    """

    sin: jax.Array
    cos: jax.Array

    def stack(self) -> StackedSinCos:
        """The pair as one array, sin and cos along a new last axis."""
        return jnp.stack(self, axis=-1)

    @classmethod
    def unstack(cls, pairs: StackedSinCos) -> SinCos:
        """The pair of an array made by ``stack``."""
        return cls(pairs[..., 0], pairs[..., 1])
