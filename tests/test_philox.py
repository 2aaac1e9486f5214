"""The Monte Carlo generator: Philox4x32-10 bits and Box-Muller normals."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from errorlab.propagate.philox import block_normals, philox4x32, seed_key, sincos_turn

# Random123's kat_vectors (counter[4], key[2] -> output[4]) for philox4x32 with 10 rounds.
KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


@pytest.mark.parametrize("counter, key, want", KAT)
def test_philox_known_answers(counter, key, want):
    out = philox4x32([np.uint32(c) for c in counter], [np.uint32(k) for k in key])
    assert tuple(int(o) for o in out) == want


def test_philox_vectorised_equals_scalar():
    rng = np.random.default_rng(4)
    c = rng.integers(0, 2**32, size=(4, 50), dtype=np.uint64).astype(np.uint32)
    k = (np.uint32(123456789), np.uint32(987654321))
    vec = np.asarray(jax.jit(lambda c: jnp.stack(philox4x32(tuple(c), k)))(jnp.asarray(c)))
    for i in (0, 17, 49):
        one = philox4x32(tuple(c[:, i]), k)
        assert [int(o) for o in one] == [int(v) for v in vec[:, i]]


_draw = jax.jit(lambda seed, b: block_normals(seed_key(seed), b, range(6), 1024))


@pytest.fixture(scope="module")
def normals():
    return np.asarray(_draw(7, jnp.arange(64)))  # 65536 x 6


def test_normals_are_standard_normal(normals):
    n = normals.shape[0]
    assert np.all(np.isfinite(normals))
    for col in normals.T:
        assert abs(col.mean()) < 5 / np.sqrt(n)
        assert abs(col.var() - 1) < 5 * np.sqrt(2 / n)
        assert stats.kstest(col, "norm").pvalue > 1e-4
    # Third and fourth moments of a normal: 0 and 3.
    z = normals.ravel()
    assert abs(stats.skew(z)) < 5 * np.sqrt(6 / z.size)
    assert abs(stats.kurtosis(z)) < 5 * np.sqrt(24 / z.size)


def test_streams_and_neighbours_uncorrelated(normals):
    n = normals.shape[0]
    r = np.corrcoef(normals.T)
    assert np.abs(r - np.eye(6)).max() < 5 / np.sqrt(n)
    for col in normals.T:  # the two normals of a Box-Muller pair, and the next pair
        assert abs(np.corrcoef(col[0::2], col[1::2])[0, 1]) < 5 / np.sqrt(n / 2)
        assert abs(np.corrcoef(col[:-2], col[2:])[0, 1]) < 5 / np.sqrt(n)
    # Box-Muller pairs are independent, so their squared radius is exponential(2).
    r2 = normals[0::2, 0] ** 2 + normals[1::2, 0] ** 2
    assert stats.kstest(r2, "expon", args=(0, 2)).pvalue > 1e-4


def test_blocks_and_seeds_are_independent_of_the_batch():
    whole = np.asarray(_draw(3, jnp.arange(5, 9)))
    part = np.asarray(_draw(3, jnp.array([7])))
    np.testing.assert_array_equal(part, whole[2 * 1024:3 * 1024])
    other = np.asarray(_draw(4, jnp.array([7])))
    assert abs(np.corrcoef(other.ravel(), part.ravel())[0, 1]) < 5 / np.sqrt(part.size)
    high = np.asarray(_draw(3 + 2**40, jnp.array([7])))  # the seed's high word counts
    assert not np.allclose(high, part)


def test_block_index_beyond_32_bits_of_pairs():
    # Pair indices above 2**32 (more than 8.6e9 samples) use the counter's second word.
    b = 2**23 + 5
    z = np.asarray(_draw(0, jnp.array([b, 5])))
    assert not np.allclose(z[:1024], z[1024:])


def testsincos_turn_matches_numpy():
    u = np.concatenate([np.random.default_rng(1).random(20000),
                        [0.0, 0.25, 0.5, 0.75, 1 - 2**-52, 0.125]])
    s, c = sincos_turn(jnp.asarray(u))
    np.testing.assert_allclose(np.asarray(s), np.sin(2 * np.pi * u), rtol=0, atol=2e-15)
    np.testing.assert_allclose(np.asarray(c), np.cos(2 * np.pi * u), rtol=0, atol=2e-15)


@pytest.mark.parametrize("seed", [-1, 2**63])
def test_seed_out_of_range(seed):
    with pytest.raises(ValueError, match="seed"):
        seed_key(seed)


def test_draws_follow_the_documented_counter_layout():
    # docs/model.md section 11, evaluated in NumPy for a few (seed, source, sample).
    from errorlab.model.workflow import make_scenario
    from errorlab.propagate.montecarlo import BLOCK, normal_draws
    from errorlab.propagate.problem import Problem
    from errorlab.sources import REGISTRY, SOURCE_INDEX

    names = ("trocar_roll_deg", "kappa_deg", "microscope_level_y_deg")
    problem = Problem(make_scenario([[150.0, 140.0]]), {n: REGISTRY[n].default for n in names})
    seed = 2**33 + 12345
    # compiled, as a run draws them (op by op: about 60 one-operation programs)
    draws = jax.jit(normal_draws, static_argnums=(0,))
    z = np.asarray(draws(problem.random_names, seed, jnp.array([3])))  # 3072..4095
    key = (np.uint32(seed & 0xFFFFFFFF), np.uint32(seed >> 32))
    for col, name in enumerate(problem.random_names):
        for k in (3 * BLOCK, 3 * BLOCK + 1, 3 * BLOCK + 777):
            m = k // 2
            x = [int(w) for w in philox4x32(
                (np.uint32(m & 0xFFFFFFFF), np.uint32(m >> 32),
                 np.uint32(SOURCE_INDEX[name]), np.uint32(0)), key)]
            u1 = 1.0 - ((x[0] << 20) | (x[1] >> 12)) * 2.0**-52
            u2 = ((x[2] << 20) | (x[3] >> 12)) * 2.0**-52
            r = np.sqrt(-2.0 * np.log(u1))
            want = r * (np.cos(2 * np.pi * u2) if k % 2 == 0 else np.sin(2 * np.pi * u2))
            assert z[k - 3 * BLOCK, col] == pytest.approx(want, abs=1e-14)
