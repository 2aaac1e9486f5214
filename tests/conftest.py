"""Test configuration: float64 on, as at every errorlab entry point, and the persistent
compilation cache of the test run in the repository's .cache/ (gitignored), so that a
second run of the suite, and the command-line calls inside it, load their compiled
programs instead of compiling them again. XLA is configured as on the command line
(``errorlab.devices.configure_xla``), but with one device."""

import contextlib
import logging
import os
from pathlib import Path

from errorlab.devices import configure_xla

# XLA's emitters as the command line has them (one device: the tests compile for one)
if not configure_xla(n_devices=1):
    raise RuntimeError("JAX was imported before tests/conftest.py could configure XLA")

import jax  # noqa: E402
import pytest  # noqa: E402

os.environ.setdefault("ERRORLAB_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache"))

import errorlab  # noqa: E402
from errorlab.cache import enable_compilation_cache  # noqa: E402

errorlab.enable_x64()
enable_compilation_cache()


@pytest.fixture
def compiled_programs(caplog):
    """``with compiled_programs() as found:`` - afterwards ``found`` lists the traced
    programs (``errorlab.traced``: jit(call)) that JAX compiled or loaded from the cache
    inside the block (its compile log, under ``jax_log_compiles``)."""
    @contextlib.contextmanager
    def block():
        found: list = []
        start = len(caplog.records)
        with jax.log_compiles(True), caplog.at_level(logging.WARNING):
            yield found
        found.extend(r.getMessage() for r in caplog.records[start:]
                     if "Compiling jit(call)" in r.getMessage())
    return block
