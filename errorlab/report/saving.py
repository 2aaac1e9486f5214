"""Writing a report's figures (PNG for pages, PDF for papers), in worker processes.

Writing a figure's files is most of a report's time (laying out the text twice,
rasterising, subsetting the embedded TrueType font of every PDF), and the figures are
independent. ``parallel()`` starts a few worker processes at the start of a run (one
fewer than the CPUs, at most four; the ``errorlab`` command starts them before it even
imports JAX, ``start_early``); they are spawned (JAX's threads must not be forked) and
import matplotlib and warm its font caches while the command starts and the study
computes. ``save(fig,
stem)`` then pickles the figure for a worker and returns at once, so the report draws
the next figure while the last one is written; once the report waits for its figures,
this process writes those no worker has taken yet (``Workers``). A worker writes the
same bytes as this process would (tests/test_saving.py); a figure that does not pickle
is written here, with the same result.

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
import gc
import multiprocessing
import multiprocessing.queues
import os
import pickle
import signal
import threading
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
_WARM: list = []  # warm_up() has run in this process
_LIVE: list = []  # pools to end on a signal
_EARLY: list = []  # a pool started by ``start_early`` that no ``parallel()`` block has taken


def processes() -> int:
    """The number of worker processes ``parallel()`` starts: $ERRORLAB_FIGURE_PROCESSES,
    else min(4, CPUs - 1), as this process writes figures too (``Workers``): 1 on two
    CPUs, and 0 (all written here) on one."""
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
    return max(0, min(MAX_PROCESSES, cpus - 1))


class Workers:
    """A pool of spawned processes that write figures, with this process helping.

    A figure is pickled when it is saved and sent to a worker as soon as one is free;
    the others wait in this process. While the report waits for a figure
    (``Page.finish_figures``), this process writes the waiting ones itself rather than
    sitting idle, the costliest first (by its texts and artists), as a freed worker
    takes it (``_costliest``): on two cores one worker and this process write as fast as
    two workers, without the second worker's start-up (about 0.7 s of CPU: importing
    matplotlib and warming its caches, taken from the study's computation)."""

    def __init__(self, n: int):
        self.n = n
        self.written_here = 0  # figures that did not pickle (written in this process)
        self.helped = 0  # figures written here while the report waited (``_finish``)
        self._pool = multiprocessing.get_context("spawn").Pool(n, initializer=_start_worker)
        self._jobs: list = []  # sent to the pool: (AsyncResult)
        self._waiting: list = []  # not sent yet: [_Job]
        self._busy = 0  # figures sent and not yet written
        self._lock = threading.Lock()
        self._closing = False  # set before the pool is ended: nothing more is sent
        # each worker's peak resident memory in MB (heap.peak_rss_mb), by process id, as
        # it reported it with its latest figure: ``errorlab run --timings`` prints them
        self.peaks: dict[int, float] = {}

    def submit(self, fig, stem: Path, pad_inches: float) -> Callable[[], None]:
        try:
            data = pickle.dumps(fig, protocol=pickle.HIGHEST_PROTOCOL)
        except (pickle.PicklingError, AttributeError, TypeError):
            self.written_here += 1
            return _write_here(fig, stem, pad_inches)
        job = _Job(fig, stem, pad_inches, data, _cost(fig))
        with self._lock:
            self._waiting.append(job)
        self._send()
        return lambda: self._finish(job)

    def _send(self) -> None:
        """Send waiting figures to free workers."""
        with self._lock:
            self._send_locked()

    def _send_locked(self) -> None:
        while self._waiting and self._busy < self.n and not self._closing:
            job = _costliest(self._waiting)
            result = self._pool.apply_async(  # if it raises, the figure stays waiting
                _write_pickled, (job.data, str(job.stem), job.pad_inches),
                callback=self._done, error_callback=self._done)
            self._waiting.remove(job)
            self._busy += 1
            job.result = result
            job.fig = job.data = None  # the worker has its own copy
            self._jobs.append(result)

    def _done(self, result) -> None:
        # In the pool's result thread, as each figure is done (before its AsyncResult
        # reads as ready): the next one goes at once, so no worker idles while one waits.
        # It must never raise (that ends the pool's result thread, and the pool can then
        # not be ended) nor block once the pool is being ended: a signal handler ending
        # it may have interrupted this process's thread inside the lock.
        try:
            if isinstance(result, tuple):  # (pid, peak MB); else what the figure raised
                pid, peak = result
                self.peaks[pid] = max(peak, self.peaks.get(pid, 0.0))
            while not self._closing:
                if self._lock.acquire(timeout=0.05):
                    try:
                        self._busy -= 1
                        self._send_locked()
                    finally:
                        self._lock.release()
                    return
        except Exception:  # a figure left waiting is written here (``_finish``)
            pass

    def _take(self):
        """A waiting figure for this process to write, or None."""
        with self._lock:
            if not self._waiting:
                return None
            job = _costliest(self._waiting)
            self._waiting.remove(job)
            return job

    def _finish(self, job: _Job) -> None:
        """Return once ``job``'s files are written (raising what writing them raised),
        writing the figures still waiting here meanwhile."""
        while not job.done():
            other = self._take()
            if other is None:  # every figure is sent or written, ``job`` too
                break
            other.write_here()
            self.helped += 1
        if job.result is not _Job.HERE:
            try:
                job.result.get(timeout=WAIT_S)
            except multiprocessing.TimeoutError:
                raise TimeoutError(f"its worker process wrote nothing in {WAIT_S} s") from None
        if job.error is not None:
            raise job.error

    def close(self) -> None:
        """End the workers: once every figure is written, or at once if one never will
        be (its worker died: the pool would wait for it forever)."""
        self._closing = True
        if all(job.ready() for job in self._jobs):
            self._pool.close()
            self._pool.join()
        else:
            self._pool.terminate()
        self._forget()

    def terminate(self) -> None:
        self._closing = True
        self._pool.terminate()
        self._forget()

    def _forget(self) -> None:
        # The jobs' callbacks hold this object: without them it is freed (and the pool's
        # semaphores with it) when parallel() ends, not left to a gc pass that a command
        # ending with os._exit never runs (the resource tracker then warns of leaks).
        self._jobs, self._waiting = [], []


class _Job:
    """A figure saved inside ``parallel()``: sent to a worker (``result``, its
    AsyncResult), or written here (``HERE``; ``error``, what writing it raised)."""

    HERE = object()

    def __init__(self, fig, stem: Path, pad_inches: float, data: bytes, cost: float = 0.0):
        self.fig, self.stem, self.pad_inches, self.data = fig, stem, pad_inches, data
        self.cost = cost  # estimated ms (``_cost``): the costliest waiting one goes first
        self.result = None
        self.error: BaseException | None = None

    def done(self) -> bool:
        return self.result is _Job.HERE or (self.result is not None and self.result.ready())

    def write_here(self) -> None:
        try:
            _write_here(self.fig, self.stem, self.pad_inches)
        except BaseException as error:  # raised by this job's own wait (``_finish``)
            self.error = error
            if not isinstance(error, Exception):  # Ctrl-C & co.: at once, too
                raise
        finally:
            self.result = _Job.HERE
            self.fig = self.data = None


def _costliest(jobs: list) -> _Job:
    """The waiting figure to write next: the one that should take longest (``_cost``),
    the first saved of equals. A report's last figure is written by one process while
    the other has nothing left: that one had better be a short one."""
    return max(jobs, key=lambda job: job.cost)  # max keeps the first of equals


# A figure's writing time (PNG and PDF, one process of the 2-core machine: its layout, its
# text laid out and rasterised, its glyphs subset into the PDF) grows with its texts and
# its other artists. A least-squares fit over the 35 figures of the nine shipped studies,
# each written from a pickle taken as it was saved (2026-12-25), gave 6.8 ms per text
# drawn and 0.93 ms per other artist (and 14 ms a figure, which orders nothing). It names
# the costliest figure of 8 of the 9 studies; in fundus_map it picks one 0.05 s cheaper
# of three within 0.05 s. A figure's pickled size did not name paper_validation's
# (docs/performance.md).
MS_PER_TEXT, MS_PER_ARTIST = 6.8, 0.93


def _cost(fig) -> float:
    """The figure's estimated writing time in ms (above), from its artists as saved:
    tick labels count only where set already (matplotlib makes the others as it
    draws)."""
    from matplotlib.text import Text

    texts = others = 0
    for artist in fig.findobj():
        if isinstance(artist, Text) and artist.get_visible() and artist.get_text():
            texts += 1
        else:
            others += 1
    return MS_PER_TEXT * texts + MS_PER_ARTIST * others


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
    workers = _EARLY.pop() if _EARLY and _EARLY[-1].n == n else None
    if workers is None:
        end_early()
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


def start_early() -> None:
    """Start the workers of the command's coming ``parallel()`` block now, before the
    command imports JAX and reads its study: a worker's start (Python, matplotlib, a
    figure written to warm up; about a second of CPU) then runs on a core that the
    command's single-threaded start-up leaves idle, instead of beside the study's
    computation. The next ``parallel()`` block with as many workers takes them;
    ``end_early()`` ends them if none does (the command failed before it)."""
    n = processes()
    if n > 0 and not _EARLY:
        workers = Workers(n)
        _LIVE.append(workers)
        _EARLY.append(workers)


def end_early() -> None:
    """End the workers ``start_early`` started that no ``parallel()`` block took."""
    while _EARLY:
        workers = _EARLY.pop()
        workers.terminate()
        _LIVE.remove(workers)


def terminate_all() -> None:
    """End every worker at once (from a signal handler: nothing more may be written)."""
    for workers in list(_LIVE):
        workers.terminate()


# --- in the workers -----------------------------------------------------------------------

def _waits_for_a_figure(frame) -> bool:
    """Whether ``frame`` (where a signal came) lies in the pool's wait for the next job,
    ``multiprocessing.queues.SimpleQueue.get``: the one place a worker holds the task
    queue's lock."""
    while frame is not None:
        code = frame.f_code
        if code.co_name == "get" and code.co_filename == multiprocessing.queues.__file__:
            return True
        frame = frame.f_back
    return False


def _exit_on_sigterm(signum, frame):
    if not _waits_for_a_figure(frame):
        # Warming up or drawing, the worker holds no lock of the pool's, and it leaves at
        # once. A SystemExit raised here could land inside a C extension's import (the
        # warm-up imports matplotlib's Agg backend), which turns it into "ImportError:
        # initialization failed" and a traceback from the pool's initializer (CI, on a
        # SIGTERM 4 s into a run on a slow machine).
        os._exit(128 + signum)
    # Waiting for a job, it holds the lock: the exit unwinds the wait and releases it.
    # Once: the group's SIGTERM and then the command's own (Pool.terminate) both come,
    # and a second one raised inside the interpreter's exit printed a traceback.
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    raise SystemExit(128 + signum)


def _start_worker() -> None:
    # Ctrl-C reaches the whole process group; the parent decides and ends the workers.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # A SIGTERM that comes while the worker waits for a figure ends it through Python,
    # not at once: `timeout`, SLURM's scancel and systemd send it to the whole process
    # group, and an idle worker waits holding the pool's task-queue lock. Killed there,
    # it kept the lock, and the command's Pool.terminate() waited for it forever; the
    # exit releases it. Anywhere else it ends the worker at once (_exit_on_sigterm).
    signal.signal(signal.SIGTERM, _exit_on_sigterm)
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
    warm_up()
    # What the worker has made so far (Python, matplotlib, the warm-up) lives as long as
    # it does: out of the garbage collector's passes over each figure's objects
    # (errorlab.heap); the figures' own are collected as before.
    gc.freeze()


def warm_up() -> None:
    """Write a small figure into a temporary folder, once per process: the backends, the
    font cache and fontTools' subsetter are then loaded, so the first figure of a report
    is written as fast as the others (in a worker, and in the command's own process,
    which writes figures too: ``runner`` calls this in a thread while a study computes;
    ``errorlab reports`` warms up with its first study only)."""
    import tempfile

    if _WARM:
        return
    _WARM.append(True)

    from .figures.style import new_figure, write_figure_files

    fig = new_figure(1.0, 1.0)
    ax = fig.add_subplot()
    ax.set_title("θ 0.5 mm −1°")
    with tempfile.TemporaryDirectory() as folder:
        write_figure_files(fig, Path(folder) / "warm", 0.03)


def _write_pickled(data: bytes, stem: str, pad_inches: float) -> tuple[int, float]:
    """Write the pickled figure's files; (this worker's process id, its peak resident
    memory in MB so far)."""
    from ..heap import peak_rss_mb
    from .figures.style import write_figure_files

    write_figure_files(pickle.loads(data), Path(stem), pad_inches)
    return os.getpid(), peak_rss_mb()
