"""sin and cos in float64 that XLA's CPU backend vectorises.

XLA computes float64 sin/cos on the CPU one element at a time (about 18 ns each on
the 2-core benchmark machine, 45 % of the workflow's run time); these polynomial
versions are plain multiply-adds that fuse and vectorise. Accuracy: Cody-Waite
reduction by pi/2 in three parts (fdlibm's constants, exact products for |x| < 2^20)
and the Cephes minimax polynomials on [-pi/4, pi/4]; the tests check them against
NumPy to 4e-16 absolute on |x| <= 1e4. The pair is normalised at the end (see
``_sincos64``: a fusion matter, not an accuracy one). Derivatives are defined analytically
(custom_jvp), so jax.grad sees d sin = cos dx exactly. float32 inputs use jnp.

Programs that evaluate the model at one point (the nominal plan, the linearisation's
Jacobian) gain nothing from vectorising, and the polynomials are most of their size:
traced inside ``native()``, these functions are XLA's own (``jnp.sin``, ``jnp.cos``,
``jnp.arctan2``), and such a program is smaller (the nominal plan's 4.4 times, the
Jacobian's by a third), so it compiles and loads from the compilation cache faster and
in less memory. The two agree to within
the polynomials' accuracy above (tests/test_fastmath.py).

The polynomial versions are compiled functions (``jax.jit`` around the custom_jvp), so
JAX traces each once per input shape and a program holds one copy of its jaxpr that
every call refers to: the vectorised model calls sincos 51 times and atan2 19 times,
and under ``vmap`` a custom_jvp is traced again at every call. Exporting (tracing and
lowering) paper_validation's model chunk took 2.2-2.3 s before, 0.9-1.0 s after; XLA
inlines the calls, and its summary.json came out the same bit for bit.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator

import jax
import jax.numpy as jnp
from jax.scipy.special import erfc

from ..types import ArrayLike, SinCos

_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # second 33 bits
_PIO2_2T = 2.02226624879595063154e-21  # pi/2 - (_PIO2_1 + _PIO2_2)
_TWO_OVER_PI = 6.36619772367581382433e-01
_SIN = (1.58962301576546568060e-10, -2.50507477628578072866e-8, 2.75573136213857245213e-6,
        -1.98412698295895385996e-4, 8.33333333332211858878e-3, -1.66666666666666307295e-1)
_COS = (-1.13585365213876817300e-11, 2.08757008419747316778e-9, -2.75573141792967388112e-7,
        2.48015872888517045348e-5, -1.38888888888730564116e-3, 4.16666666666665929218e-2)


_NATIVE: contextvars.ContextVar = contextvars.ContextVar("errorlab_native_math",
                                                       default=False)


@contextlib.contextmanager
def native() -> Iterator[None]:
    """Trace the functions of this module as XLA's own operations inside the block
    (module docstring): for programs of one point, where vectorising gains nothing.

    The choice is made when a function is traced, and JAX keeps the trace of a compiled
    function: open the block inside the body of the function that is compiled (as
    ``workflow.nominal_plan`` and ``linear.linearise`` do), not around a call of a
    function compiled elsewhere."""
    token = _NATIVE.set(True)
    try:
        yield
    finally:
        _NATIVE.reset(token)


def _poly(z, coef):
    acc = jnp.full_like(z, coef[0])
    for c in coef[1:]:
        acc = acc * z + c
    return acc


def sincos_reduced(r: ArrayLike) -> SinCos:
    """(sin r, cos r) for |r| <= pi/4 (the polynomials alone, no reduction)."""
    z = r * r
    return SinCos(r + r * z * _poly(z, _SIN), 1.0 - 0.5 * z + z * z * _poly(z, _COS))


def _sincos64(x):
    k = jnp.round(x * _TWO_OVER_PI)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_2T
    s, c = sincos_reduced(r)
    # k mod 4 by floor, not jnp.mod: XLA's remainder was the slower of the two here
    # (sincos 16 % faster in the Box-Muller loop of errorlab.propagate.philox).
    q = k - 4.0 * jnp.floor(0.25 * k)
    sin = jnp.where(q == 0, s, jnp.where(q == 1, c, jnp.where(q == 2, -s, -c)))
    cos = jnp.where(q == 0, c, jnp.where(q == 1, -s, jnp.where(q == 2, -c, s)))
    # Divided by |(sin, cos)|, which is 1 to within an ulp. The division is for XLA's
    # CPU fusion: it inlines a producer made of cheap operations (all of the above) into
    # every consumer, and recomputes it for every element of a consumer that broadcasts
    # it, so the sincos of one per-sample angle ran once per coordinate of each vector
    # it rotates. A division is an operation XLA does not duplicate; it stores the
    # result once (errorlab bench: the model 1.36 -> 0.95 us/sample on one core).
    n = jnp.sqrt(sin * sin + cos * cos)
    return SinCos(sin / n, cos / n)


def sincos(x: ArrayLike) -> SinCos:
    """(sin x, cos x) of x [rad]."""
    x = jnp.asarray(x)
    if x.dtype != jnp.float64 or _NATIVE.get():
        return SinCos(jnp.sin(x), jnp.cos(x))
    return _sincos_poly_traced_once(x)


@jax.custom_jvp
def _sincos_poly(x):
    return _sincos64(x)


@_sincos_poly.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    s, c = _sincos_poly(x)
    return SinCos(s, c), SinCos(c * dx, -s * dx)


# traced once per input shape (module docstring)
_sincos_poly_traced_once = jax.jit(_sincos_poly)


def sin(x: ArrayLike) -> jax.Array:
    """sin x of x [rad] (``sincos``)."""
    return sincos(x)[0]


def cos(x: ArrayLike) -> jax.Array:
    """cos x of x [rad] (``sincos``)."""
    return sincos(x)[1]


# Cephes atan: reduction to |x| <= 0.66 and a (4, 5) rational minimax approximation.
_ATAN_P = (-8.750608600031904122785e-1, -1.615753718733365076637e1,
           -7.500855792314704667340e1, -1.228866684490136173410e2,
           -6.485021904942025371773e1)
_ATAN_Q = (1.0, 2.485846490142306297962e1, 1.650270098316988542046e2,
           4.328810604912902668951e2, 4.853903996359136964868e2,
           1.945506571482613964425e2)
_MOREBITS = 6.123233995736765886130e-17
_T3P8 = 2.41421356237309504880
_PI = 3.14159265358979323846
_PIO2 = 1.57079632679489661923
_PIO4 = 7.85398163397448309616e-1


def _atan64(x):
    a = jnp.abs(x)
    big = a > _T3P8
    mid = (a > 0.66) & ~big
    safe = jnp.where(big, a, 1.0)
    xr = jnp.where(big, -1.0 / safe, jnp.where(mid, (a - 1.0) / (a + 1.0), a))
    y0 = jnp.where(big, _PIO2, jnp.where(mid, _PIO4, 0.0))
    z = xr * xr
    z = z * _poly(z, _ATAN_P) / _poly(z, _ATAN_Q)
    z = xr * z + xr
    z = z + jnp.where(big, _MOREBITS, jnp.where(mid, 0.5 * _MOREBITS, 0.0))
    return jnp.sign(x) * (y0 + z)


def atan2(y: ArrayLike, x: ArrayLike) -> jax.Array:
    """atan2(y, x) in (-pi, pi]; float32 inputs use jnp."""
    y, x = jnp.asarray(y), jnp.asarray(x)
    if jnp.result_type(y, x) != jnp.float64 or _NATIVE.get():
        return jnp.arctan2(y, x)
    return _atan2_poly_traced_once(y, x)


@jax.custom_jvp
def _atan2_poly(y, x):
    y, x = jnp.broadcast_arrays(y, x)
    x_zero = x == 0.0
    ratio = jnp.where(x_zero, 0.0, y / jnp.where(x_zero, 1.0, x))
    z = _atan64(ratio)
    neg_y = jnp.signbit(y)
    w = jnp.where(x < 0.0, jnp.where(neg_y, -_PI, _PI), 0.0)
    out = w + z
    at_axis = jnp.where(y > 0, _PIO2, jnp.where(y < 0, -_PIO2, 0.0))
    return jnp.where(x_zero, at_axis, out)


@_atan2_poly.defjvp
def _atan2_jvp(primals, tangents):
    (y, x), (dy, dx) = primals, tangents
    r2 = x * x + y * y
    return _atan2_poly(y, x), (x * dy - y * dx) / r2


_atan2_poly_traced_once = jax.jit(_atan2_poly)


def atan(x: ArrayLike) -> jax.Array:
    """arctan x in (-pi/2, pi/2) (``atan2(x, 1)``)."""
    return atan2(x, jnp.ones_like(x))


def asin(x: ArrayLike) -> jax.Array:
    """arcsin via atan2(x, sqrt((1 - x)(1 + x))); |x| <= 1."""
    return atan2(x, jnp.sqrt((1.0 - x) * (1.0 + x)))


def ndtr(x: ArrayLike) -> jax.Array:
    """Standard normal CDF from one erfc: 0.5 erfc(|w|) or 1 - 0.5 erfc(|w|), w = x/sqrt 2.
    jax.scipy.special.ndtr evaluates both erf and erfc (32 against 11 ns per element
    here) for the same accuracy (2e-16 absolute; tested against SciPy)."""
    w = jnp.asarray(x) * 0.70710678118654752440
    e = erfc(jnp.abs(w))
    return 0.5 * jnp.where(w > 0.0, 2.0 - e, e)
