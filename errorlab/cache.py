"""JAX's persistent compilation cache, on by default for the command line.

A study's wall time is mostly tracing and XLA compilation, repeated on every run; with
the cache, a second run of the same study (or of any study with the same compiled
shapes) loads the compiled programs from disk. The cache lives in the user's cache
folder, one folder per JAX version and CPU type (compiled CPU code is specific to the
instruction set it was built for):

    $ERRORLAB_CACHE_DIR, or $XDG_CACHE_HOME/errorlab, or ~/.cache/errorlab
        /jax-<version>-<machine>-<CPU features hash>/

``errorlab ... --no-cache`` (or ``ERRORLAB_NO_CACHE=1``) runs without it. The cache is
trusted code: do not point it at a folder others can write to (JAX's documentation).
"""

from __future__ import annotations

import hashlib
import os
import platform
from collections.abc import Callable
from importlib.metadata import version
from pathlib import Path

import numpy as np


def _cpu_signature() -> str:
    """The CPU's model name and feature flags (Linux), hashed: compiled code for one
    instruction set must not be loaded on another."""
    text = platform.processor() or ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key = line.split(":", 1)[0].strip()
                if key in ("model name", "flags", "Features", "CPU part"):
                    text += line
                if key == "flags" or key == "Features":
                    break
    except OSError:
        pass
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def cache_root() -> Path:
    """The folder that holds errorlab's caches (not yet specific to a JAX version)."""
    env = os.environ.get("ERRORLAB_CACHE_DIR")
    if env:
        return Path(env).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg).expanduser() if xdg else Path.home() / ".cache"
    return base / "errorlab"


def cache_dir() -> Path:
    """The compilation cache of this JAX version on this CPU type."""
    import jax

    return cache_root() / f"jax-{jax.__version__}-{platform.machine()}-{_cpu_signature()}"


def enable_compilation_cache(enabled: bool = True) -> Path | None:
    """Switch JAX's persistent compilation cache on (every compiled program, however
    small or quick to compile, is cached); return its folder, or None when disabled
    (``enabled`` False or ERRORLAB_NO_CACHE set). Call before the first compilation."""
    if not enabled or os.environ.get("ERRORLAB_NO_CACHE"):
        return None
    import jax

    path = cache_dir()
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    return path


def stored_table(name: str, compute: Callable[[], np.ndarray], shape: tuple) -> np.ndarray:
    """``compute()``, a fixed float64 table of ``shape``, kept in the compilation cache's
    folder (``tables/NAME-scipy<version>.npy``) while the cache is on, so that later runs
    read it instead of computing it: the same numbers, bit for bit. A file that does not
    hold such a table is computed and written again."""
    import jax

    folder = jax.config.jax_compilation_cache_dir
    if not folder:
        return compute()
    # scipy makes errorlab's tables (its QMC scrambling): a new scipy, a new table
    path = Path(folder) / "tables" / f"{name}-scipy{version('scipy')}.npy"
    try:
        table = np.load(path, allow_pickle=False)
        if table.shape == shape and table.dtype == np.float64:
            return table
    except (OSError, ValueError, EOFError):
        pass
    table = np.asarray(compute(), dtype=np.float64)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.tmp.npy")
    np.save(tmp, table)
    os.replace(tmp, path)  # whole, or not at all, for a concurrent reader
    return table
