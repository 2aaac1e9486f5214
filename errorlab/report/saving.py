"""Writing a report's figures (PNG for pages, PDF for papers), in worker processes.

Writing a figure's files is most of a report's time (laying out the text twice,
rasterising, subsetting the embedded TrueType font of every PDF), and the figures are
independent. ``parallel()`` starts a few worker processes at the start of a run; they
are spawned (JAX's threads must not be forked) and import matplotlib and warm its font
caches while the study computes. ``save(fig, stem)`` then pickles the figure to a worker
and returns at once, so the report draws the next figure while the last one is written.
A worker writes the same bytes as this process would (tests/test_saving.py); a figure
that does not pickle is written here, with the same result.

Outside ``parallel()``, with ``ERRORLAB_FIGURE_PROCESSES=0`` or on one CPU, every figure
is written here, one after another. The workers run at a lower CPU priority (niceness
+10) than the command, so that their warm-up does not slow the computation. The
workers ignore Ctrl-C: the command's signal
handler ends them (``terminate_all``) before it removes the unfinished result folder,
so no worker writes into it afterwards; they never create folders.
"""

from __future__ import annotations

import atexit
import contextlib
import contextvars
import multiprocessing
import os
import pickle
import signal
from collections.abc import Callable
from pathlib import Path

from ..errors import InputError

MAX_PROCESSES = 4  # a report has 2-12 figures; more workers only cost start-up and memory
# A figure takes about a second to write; a worker silent this long has died (a pool does
# not notice a killed worker by itself), and the figure is reported as not written.
WAIT_S = 600
ENV = "ERRORLAB_FIGURE_PROCESSES"
WORKER_NICENESS = 10  # added to the workers' niceness (lower CPU priority; POSIX only)

_CURRENT: contextvars.ContextVar = contextvars.ContextVar("figure_workers", default=None)
_LIVE: list = []  # pools to end on a signal


def processes() -> int:
    """The number of worker processes ``parallel()`` starts: $ERRORLAB_FIGURE_PROCESSES,
    else min(4, CPUs), and 0 (write here) on one CPU."""
    text = os.environ.get(ENV)
    if text is not None:
        try:
            n = int(text)
        except ValueError:
            n = -1
        if n < 0:
            raise InputError(f"environment variable {ENV} = {text!r} is not allowed "
                             "(allowed: a whole number >= 0; 0 writes the figures in this "
                             "process)")
        return n
    cpus = os.cpu_count() or 1
    return 0 if cpus < 2 else min(MAX_PROCESSES, cpus)


class Workers:
    """A pool of spawned processes that write figures."""

    def __init__(self, n: int):
        self.n = n
        self.written_here = 0  # figures that did not pickle (written in this process)
        self._pool = multiprocessing.get_context("spawn").Pool(n, initializer=_start_worker)
        self._jobs: list = []

    def submit(self, fig, stem: Path, pad_inches: float) -> Callable[[], None]:
        try:
            data = pickle.dumps(fig, protocol=pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, AttributeError, TypeError):
            self.written_here += 1
            return _write_here(fig, stem, pad_inches)
        job = self._pool.apply_async(_write_pickled, (data, str(stem), pad_inches))
        self._jobs.append(job)

        def wait() -> None:
            try:
                job.get(timeout=WAIT_S)
            except multiprocessing.TimeoutError:
                raise TimeoutError(f"its worker process wrote nothing in {WAIT_S} s") from None

        return wait

    def close(self) -> None:
        """End the workers: once every figure is written, or at once if one never will
        be (its worker died: the pool would wait for it forever)."""
        if all(job.ready() for job in self._jobs):
            self._pool.close()
            self._pool.join()
        else:
            self._pool.terminate()

    def terminate(self) -> None:
        self._pool.terminate()


def _write_here(fig, stem: Path, pad_inches: float) -> Callable[[], None]:
    from .figures.style import write_figure_files

    write_figure_files(fig, stem, pad_inches)
    return lambda: None


def save(fig, stem: Path, pad_inches: float = 0.03) -> Callable[[], None]:
    """Write ``stem``.png and ``stem``.pdf of ``fig`` (``figures.style.write_figure_files``)
    into an existing folder: in a worker of the current ``parallel()`` block, else now.
    Returns ``wait()``, which returns once the files are written and raises what writing
    them raised."""
    workers = _CURRENT.get()
    if workers is None:
        return _write_here(fig, stem, pad_inches)
    return workers.submit(fig, stem, pad_inches)


@contextlib.contextmanager
def parallel(n: int | None = None):
    """Write the figures of the reports inside the block in ``n`` worker processes
    (default ``processes()``); ``n = 0`` writes them in this process, even inside another
    block. A block inside another one (n > 0) shares its workers. Yields the ``Workers``
    or None. The block's end ends the workers: wait for the figures before it
    (``Page.write`` does)."""
    n = processes() if n is None else n
    outer = _CURRENT.get()
    if n > 0 and outer is not None:
        yield outer
        return
    if n < 1:
        token = _CURRENT.set(None)
        try:
            yield None
        finally:
            _CURRENT.reset(token)
        return
    workers = Workers(n)
    _LIVE.append(workers)
    token = _CURRENT.set(workers)
    try:
        yield workers
    except BaseException:
        workers.terminate()
        raise
    else:
        workers.close()
    finally:
        _CURRENT.reset(token)
        _LIVE.remove(workers)


def terminate_all() -> None:
    """End every worker at once (from a signal handler: nothing more may be written)."""
    for workers in list(_LIVE):
        workers.terminate()


# --- in the workers -----------------------------------------------------------------------

def _start_worker() -> None:
    # Ctrl-C reaches the whole process group; the parent decides and ends the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Below the study's own priority: while it computes, a worker's warm-up only takes
    # what its XLA threads leave idle. On two cores, at the same priority, the workers'
    # imports slowed paper_validation's computation by 0.6-1.7 s (six alternating runs).
    if hasattr(os, "nice"):
        os.nice(WORKER_NICENESS)
    # At its end a worker has nothing to flush or clean up (each job closes its files
    # before it returns, and multiprocessing's own exit handlers have run by then), so it
    # skips the interpreter's teardown of matplotlib's modules: 0.2-0.6 s that the
    # command waited for at the end of every report (closing the pool), 0.01 s this way.
    atexit.register(os._exit, 0)
    import tempfile

    from .figures.style import new_figure, write_figure_files

    # Warm up while the study computes: the backends, the font cache, fontTools' subsetter.
    fig = new_figure(1.0, 1.0)
    ax = fig.add_subplot()
    ax.set_title("θ 0.5 mm −1°")
    with tempfile.TemporaryDirectory() as folder:
        write_figure_files(fig, Path(folder) / "warm", 0.03)


def _write_pickled(data: bytes, stem: str, pad_inches: float) -> None:
    from .figures.style import write_figure_files

    write_figure_files(pickle.loads(data), Path(stem), pad_inches)
