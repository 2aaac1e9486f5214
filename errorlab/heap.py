"""Freed memory handed back to the operating system, and the collector kept off what stays.

Loading a compiled program from the compilation cache parses its optimised module (tens
of thousands of small allocations, 60-150 MB for the workflow's programs) and frees most
of it again; glibc's allocator keeps the freed pages, so every load raised a study's
resident memory for the rest of the run. ``release()`` asks the allocator to return
them (``malloc_trim``). Elsewhere than glibc it does nothing; it never changes a number.

``release_programs()`` also drops JAX's compiled programs (``jax.clear_caches``: every
compiled function of the process, so only ``errorlab run`` calls it, through
``runner.run_study(release_programs=True)``). A study's loaded programs hold about
300 MB (paper_validation: 636 -> 306 MB resident) that its report does not need.
Freeing them takes 0.15-0.3 s on the 2-core machine; a later computation in the same
process loads them again from the compilation cache (0.3-0.6 s for each of the
workflow's programs).

``between_parts()`` is for an analysis whose parts each compile programs of their own
(the sweep kind's belief options: another belief is another model program): inside
``programs_releasable()`` (``run_study(release_programs=True)``, so ``errorlab run``) it
drops the finished part's programs, so the study holds one part's programs at a time
(paper_error_sources: each option's model added 60-90 MB that stayed to the end);
elsewhere it does nothing. ``done_with(f)`` drops one function's programs in the same
place, once an analysis has made its last call of it: the Monte Carlo kind makes every
linearisation first and then drops the Jacobian's program (44 MB of paper_validation's
memory while loaded) before its simulated experiments and variants.

``limit_arenas()`` (the command line's first step) lets glibc's allocator keep two
arenas instead of its default of eight per core. Each thread that allocates gets an
arena of its own, and XLA compiles on several threads (a program's parallel code
generation, the program made ahead): what the compiler frees stays in those arenas,
between live blocks that ``malloc_trim`` cannot return. On the 2-core machine
(2026-12-25), three alternating pairs of cold paper_validation runs peaked at 594-618 MB
with two arenas against 647-668 MB with glibc's default, in as much time (19.3-20.4 s
against 18.3-20.6 s); one arena peaked lower still (564-576 MB in six runs), but a cold
run took 1.1-5.3 s longer (three alternating pairs), its threads waiting on one lock.
The model's throughput with one or two arenas was within the spread of the default's
(``errorlab bench``, three alternating rounds). A ``MALLOC_ARENA_MAX`` in the
environment is glibc's own setting and wins.

``objects_settled()`` keeps Python's garbage collector off the objects a study starts
with. Every full pass of the collector walks all the objects it tracks: after the
imports, paper_validation's computation starts with about 105 000 (126 000 in a cold
run) that live as long as the process. Inside the block, the objects made before it, and
those made before each ``settle()``, are frozen (``gc.freeze``): the collector skips
them, and those that become garbage without a reference cycle are still freed at once.
At the block's end they are handed back (``gc.unfreeze``), so that a cycle of them that
became garbage meanwhile is collected then. ``runner.run_study`` opens the block around a
study and settles once more before the report (matplotlib and pandas imported, the
computation's programs dropped); a figure worker freezes its objects once warmed up
(``report.saving``). paper_validation's full passes, timed through ``gc.callbacks`` in
two runs of each (2026-12-25): warm 0.28-0.29 s without the block and 0.04 s with it
(all passes 0.38-0.42 s against 0.16-0.17 s); cold 0.73-0.82 s against 0.26-0.31 s.
Inside the block the collector also waits for 10 000 new objects (``YOUNG_OBJECTS``)
before it looks at the youngest, not Python's 700: tracing a program makes and drops
objects by the hundred thousand. A cold paper_validation's collector then made 355-357
passes instead of 1202 (2 full ones instead of 7) and took 0.31-0.37 s instead of
0.49-0.51 s (two runs each), with the same peak memory (589-590 MB against 590-592 MB);
a warm one's took 0.16-0.17 s either way. Where the caller has frozen objects of its own,
the block changes nothing: ``gc.unfreeze`` would thaw the caller's too.

``peak_rss_mb()`` is this process's peak resident memory. On Linux it reads the kernel's
high-water mark of the process's own address space (``VmHWM``), not ``getrusage``'s
``ru_maxrss``, which also counts the memory of the process that started it: a child
shares its parent's pages until it runs its own program, and ``ru_maxrss`` keeps that
peak (a ``python -c pass`` started by a 1.2 GB process reports 1.2 GB). ``errorlab
bench`` starts its study runs from a process of that size.
"""

from __future__ import annotations

import contextlib
import contextvars
import ctypes
import ctypes.util
import functools
import gc
import os
import platform
import resource
from collections.abc import Iterator


@functools.cache
def _glibc(function: str):
    """glibc's ``function``, or None elsewhere (macOS, musl): nothing to call."""
    name = ctypes.util.find_library("c")
    try:
        return getattr(ctypes.CDLL(name or "libc.so.6"), function)
    except (OSError, AttributeError):
        return None


def release() -> None:
    """Return the allocator's free pages to the operating system (glibc only)."""
    trim = _glibc("malloc_trim")
    if trim is not None:
        trim(0)


# glibc's mallopt parameter for the number of arenas (M_ARENA_MAX in malloc.h), and the
# number errorlab's command asks for (module docstring).
_M_ARENA_MAX = -8
ARENAS = 2


def limit_arenas(arenas: int = ARENAS) -> bool:
    """Let glibc's allocator keep at most ``arenas`` arenas in this process (module
    docstring); False where nothing was changed: not glibc, or the user's own
    ``MALLOC_ARENA_MAX`` in the environment, which glibc reads and which wins. Call it
    before the threads it concerns start (the command line does, first of all)."""
    if "MALLOC_ARENA_MAX" in os.environ:
        return False
    mallopt = _glibc("mallopt")
    return mallopt is not None and mallopt(_M_ARENA_MAX, arenas) == 1


def release_programs() -> None:
    """Drop JAX's compiled programs and caches, then ``release()`` (module docstring)."""
    import jax

    from . import traced

    traced.wait_ahead()  # a program still being made ahead would be kept
    traced.drop_programs()
    jax.clear_caches()  # the executables go with their last reference: no gc pass
    release()


_RELEASABLE: contextvars.ContextVar = contextvars.ContextVar("errorlab_releasable",
                                                           default=False)


@contextlib.contextmanager
def programs_releasable(enabled: bool = True) -> Iterator[None]:
    """Inside (with ``enabled``), ``between_parts()`` drops the compiled programs."""
    token = _RELEASABLE.set(enabled)
    try:
        yield
    finally:
        _RELEASABLE.reset(token)


def between_parts() -> None:
    """Between two parts of an analysis that compile programs of their own: drop the
    finished part's programs where that is allowed (module docstring), else nothing."""
    if _RELEASABLE.get():
        release_programs()


def done_with(*functions) -> None:
    """``functions`` (``traced.cached`` ones) are not called again in this computation:
    their compiled programs are dropped where that is allowed (module docstring), else
    nothing. A later call loads its program again: the same numbers."""
    if _RELEASABLE.get():
        for function in functions:
            function.programs.clear()
        release()


_SETTLED: contextvars.ContextVar = contextvars.ContextVar("errorlab_settled", default=False)
YOUNG_OBJECTS = 10_000  # the collector's first threshold inside ``objects_settled``


@contextlib.contextmanager
def objects_settled(enabled: bool = True) -> Iterator[None]:
    """Inside (with ``enabled``), the objects made so far are left out of the garbage
    collector's passes, ``settle()`` adds those made since, and the collector waits for
    ``YOUNG_OBJECTS`` new objects between passes; at the end the objects are handed back
    and the collector's thresholds restored (module docstring). Where objects are frozen
    already (by the caller: ``gc.get_freeze_count()``), or inside another such block, it
    does nothing."""
    own = enabled and not _SETTLED.get() and gc.get_freeze_count() == 0
    token = _SETTLED.set(own)
    thresholds = gc.get_threshold()
    if own:
        gc.freeze()
        gc.set_threshold(max(thresholds[0], YOUNG_OBJECTS), *thresholds[1:])
    try:
        yield
    finally:
        _SETTLED.reset(token)
        if own:
            gc.set_threshold(*thresholds)
            gc.unfreeze()


def settle() -> None:
    """Inside ``objects_settled()``: the objects made since it began (or since the last
    ``settle()``) are left out of the collector's passes too; elsewhere nothing."""
    if _SETTLED.get():
        gc.freeze()


def peak_rss_mb() -> float:
    """This process's peak resident memory in MB (module docstring): ``VmHWM`` where
    /proc has it, else ``ru_maxrss`` (kB, bytes on macOS)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024.0 if platform.system() != "Darwin" else kb / 1024.0**2
