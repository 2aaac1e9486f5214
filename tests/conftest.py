"""Test configuration: float64 on, as at every errorlab entry point, and the persistent
compilation cache of the test run in the repository's .cache/ (gitignored), so that a
second run of the suite, and the command-line calls inside it, load their compiled
programs instead of compiling them again."""

import contextlib
import logging
import os
from pathlib import Path

import jax
import pytest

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
