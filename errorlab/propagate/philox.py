"""Counter-based standard normals: Philox4x32-10 bits, Box-Muller transform.

Why not ``jax.random.normal``: on XLA's CPU backend its threefry bits cost about
22 ns per 64-bit value and the inverse-error-function transform another 24 ns, so
the 21 draws of one sample took 1.2 us on one core, a third of the whole Monte Carlo
step (``errorlab bench`` measures both generators side by side). Philox4x32-10
(Salmon, Moraes, Dror and Shaw, "Parallel random numbers: as easy as 1, 2, 3",
SC'11; one of the generators of cuRAND and Random123) is a counter-based generator
built from 32 x 32 -> 64-bit multiplies, which XLA vectorises; Box-Muller turns two
uniforms into two normals with one log, one square root and one sincos, all
vectorised. Statistical quality: Philox4x32-10 passes TestU01's BigCrush (Salmon et
al.); ``tests/test_philox.py`` checks the Random123 known-answer vectors bit for bit
and the normals' distribution.

Every output is a pure function of (seed, stream, counter), with no state:

* the key is the seed (below 2**63) split in two 32-bit words;
* the counter is (pair index low word, pair index high word, stream, 0), where pair
  m holds samples 2m and 2m + 1 of the stream.

Uniforms take 52 random mantissa bits: u1 in (0, 1] (so log u1 is finite and the
largest |z| is sqrt(-2 ln 2^-52) = 8.49), u2 in [0, 1). Then
z0 = r cos(2 pi u2), z1 = r sin(2 pi u2) with r = sqrt(-2 ln u1), exactly (not an
approximation of the normal CDF, unlike a rational inverse).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..model.fastmath import sincos_reduced

_M0, _M1 = 0xD2511F53, 0xCD9E8D57  # Random123's multipliers
_W0, _W1 = 0x9E3779B9, 0xBB67AE85  # Weyl key increments (golden ratio, sqrt(3) - 1)
ROUNDS = 10
_ONE = 0x3FF0000000000000  # exponent bits of 1.0


def _mulhilo(a, m: int):
    p = a.astype(jnp.uint64) * jnp.uint64(m)
    return (p >> 32).astype(jnp.uint32), p.astype(jnp.uint32)


def philox4x32(counter, key, rounds: int = ROUNDS):
    """Philox4x32-R of a counter (4 uint32 arrays, broadcast) under a key (2 uint32).

    Random123's philox4x32 with R rounds: each round multiplies words 0 and 2 by the
    constants and mixes the high halves with words 1, 3 and the key; the key is
    bumped by the Weyl constants between rounds.
    """
    c0, c1, c2, c3 = (jnp.asarray(c, dtype=jnp.uint32) for c in counter)
    k0, k1 = (jnp.asarray(k, dtype=jnp.uint32) for k in key)
    for r in range(rounds):
        if r:
            k0 = k0 + jnp.uint32(_W0)
            k1 = k1 + jnp.uint32(_W1)
        hi0, lo0 = _mulhilo(c0, _M0)
        hi1, lo1 = _mulhilo(c2, _M1)
        c0, c1, c2, c3 = hi1 ^ c1 ^ k0, lo1, hi0 ^ c3 ^ k1, lo0
    return c0, c1, c2, c3


def _unit_from_words(hi, lo):
    """A float64 in [1, 2) whose 52 mantissa bits are the top bits of (hi, lo)."""
    bits = (hi.astype(jnp.uint64) << 20) | (lo.astype(jnp.uint64) >> 12)
    return (bits | jnp.uint64(_ONE)).view(jnp.float64)


def sincos_turn(u):
    """(sin, cos) of 2 pi u for u in [0, 1), without a general range reduction:
    2 pi u = (q + 1/2) pi/2 + g pi/2 with the quadrant q = floor(4u) and
    g in [-1/2, 1/2), so only the polynomials on [-pi/4, pi/4] and a rotation by
    the quadrant's mid-angle (components +-sqrt(1/2)) remain."""
    t = 4.0 * u
    q = jnp.floor(t)
    s, c = sincos_reduced((t - q - 0.5) * (0.5 * jnp.pi))
    h = np.sqrt(0.5)
    sb = jnp.where(q >= 2.0, -h, h)  # sin of (q + 1/2) pi/2
    cb = jnp.where((q == 1.0) | (q == 2.0), -h, h)
    return sb * c + cb * s, cb * c - sb * s


def seed_key(seed) -> tuple:
    """The Philox key of a seed in [0, 2**63): its low and high 32-bit words. A traced
    seed is fine (one compiled draw serves every seed)."""
    if isinstance(seed, int | np.integer) and not 0 <= int(seed) < 2**63:
        raise ValueError(f"seed = {seed} is not allowed (allowed: 0 <= seed < 2**63)")
    s = jnp.asarray(seed, dtype=jnp.int64).astype(jnp.uint64)
    return s.astype(jnp.uint32), (s >> 32).astype(jnp.uint32)


def block_normals(key, blocks, streams, block_size: int):
    """Standard normals of samples in whole blocks: shape (len(blocks) * block_size,
    len(streams)); column j is stream ``streams[j]``, row i sample
    ``blocks[i // block_size] * block_size + i % block_size``.

    key : two uint32 words (``seed_key``); blocks : int array (traced is fine);
    streams : sequence of ints below 2**32; block_size : even.
    Sample k of a stream is z0 (k even) or z1 (k odd) of pair k // 2, whose counter is
    (low, high word of k // 2, stream, 0): the value depends on nothing else.
    """
    if block_size % 2:
        raise ValueError(f"block_size = {block_size} is not allowed (allowed: even)")
    half = block_size // 2
    b = jnp.asarray(blocks).astype(jnp.uint64)[:, None, None]
    pair = b * jnp.uint64(half) + jnp.arange(half, dtype=jnp.uint64)[None, :, None]
    lo, hi = pair.astype(jnp.uint32), (pair >> 32).astype(jnp.uint32)
    st = jnp.asarray(np.asarray(streams, dtype=np.uint32))[None, None, :]
    lo, hi, st = jnp.broadcast_arrays(lo, hi, st)
    x0, x1, x2, x3 = philox4x32((lo, hi, st, jnp.zeros_like(lo)), key)
    u1 = 2.0 - _unit_from_words(x0, x1)  # (0, 1]
    u2 = _unit_from_words(x2, x3) - 1.0  # [0, 1)
    r = jnp.sqrt(-2.0 * jnp.log(u1))
    s, c = sincos_turn(u2)
    # (B, half, 2, d): samples 2m, 2m + 1. A select on the parity, not a stack: XLA
    # fuses a stack's producers into each of its operands, so the bits and the sincos
    # were computed once per normal instead of once per pair (27 % of the draws).
    odd = jnp.arange(2)[None, None, :, None] == 1
    z = r[:, :, None, :] * jnp.where(odd, s[:, :, None, :], c[:, :, None, :])
    # Materialised once: fused into each consumer, XLA would redo the bits for each.
    return jax.lax.optimization_barrier(z.reshape(-1, len(streams)))
