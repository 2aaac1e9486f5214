"""Test configuration: float64 on, as at every errorlab entry point, and the persistent
compilation cache of the test run in the repository's .cache/ (gitignored), so that a
second run of the suite, and the command-line calls inside it, load their compiled
programs instead of compiling them again."""

import os
from pathlib import Path

os.environ.setdefault("ERRORLAB_CACHE_DIR", str(Path(__file__).resolve().parents[1] / ".cache"))

import errorlab  # noqa: E402
from errorlab.cache import enable_compilation_cache  # noqa: E402

errorlab.enable_x64()
enable_compilation_cache()
