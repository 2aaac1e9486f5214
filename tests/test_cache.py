"""Tables kept in the cache folder (``errorlab.cache.stored_table``): read back bit for
bit, computed again when the file is damaged or the cache is off."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from errorlab.cache import stored_table
from errorlab.propagate import linear


@pytest.fixture()
def cache_folder(tmp_path):
    before = jax.config.jax_compilation_cache_dir
    jax.config.update("jax_compilation_cache_dir", str(tmp_path))
    try:
        yield tmp_path
    finally:
        jax.config.update("jax_compilation_cache_dir", before)


def _counting(table):
    calls = []

    def compute():
        calls.append(1)
        return table.copy()

    return compute, calls


def test_a_table_is_computed_once_and_read_back_bit_for_bit(cache_folder):
    table = np.random.default_rng(1).standard_normal((50, 3))
    compute, calls = _counting(table)
    first = stored_table("t", compute, (50, 3))
    second = stored_table("t", compute, (50, 3))
    assert len(calls) == 1
    assert first.tobytes() == table.tobytes() == second.tobytes()
    assert len(list((cache_folder / "tables").glob("t-scipy*.npy"))) == 1


@pytest.mark.parametrize("damage", [b"not a table", b""])
def test_a_damaged_or_foreign_file_is_computed_again(cache_folder, damage):
    table = np.arange(12.0).reshape(4, 3)
    compute, calls = _counting(table)
    stored_table("t", compute, (4, 3))
    path, = (cache_folder / "tables").glob("t-*.npy")
    path.write_bytes(damage)
    assert stored_table("t", compute, (4, 3)).tobytes() == table.tobytes()
    assert len(calls) == 2
    np.save(path, np.zeros((5, 3)))  # a table of another shape
    assert stored_table("t", compute, (4, 3)).tobytes() == table.tobytes()
    assert len(calls) == 3 and np.load(path).shape == (4, 3)


def test_without_a_cache_the_table_is_computed_each_time(cache_folder):
    jax.config.update("jax_compilation_cache_dir", None)
    compute, calls = _counting(np.ones((2, 3)))
    stored_table("t", compute, (2, 3))
    stored_table("t", compute, (2, 3))
    assert len(calls) == 2


def test_the_linearisation_points_are_the_scrambled_sobol_normals(cache_folder):
    from scipy.stats import norm, qmc

    u = qmc.Sobol(3, scramble=True, rng=np.random.default_rng(0)).random_base2(8)
    expected = norm.ppf(np.clip(u, 1e-15, 1 - 1e-15))
    assert linear._gauss3(8).tobytes() == expected.tobytes()  # computed
    assert linear._gauss3(8).tobytes() == expected.tobytes()  # read back
    assert np.allclose(expected.mean(axis=0), 0.0, atol=0.05)
