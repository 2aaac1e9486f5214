"""Where the chunks of a run are computed: in this process (the default), or as tasks on a
Dask distributed cluster (``errorlab run --scheduler tcp://HOST:PORT`` or ``--workers N``).

A cluster is for the studies whose samples outgrow one machine (10^10 samples), or that
have many variants. The cluster runs the same chunks as a local run (``ChunkSource``), and
the client merges what the tasks return in block order:

* Monte Carlo: a task is (problem, seed, a range of chunks); it returns each chunk's
  reduced statistics (count, mean, M2, extrema, threshold counts, histogram bins, flag
  counts: ``propagate.reduce``), which the client merges chunk by chunk, as the local
  loop does. The histogram edges come from the first block, computed by a first task.
* Row maps (the Sobol' design, the tolerance verification runs, the simulated
  experiments): a task evaluates a range of rows, whole compiled chunks within
  ``ROW_TASK_BYTES`` (``rows_per_task``); the client concatenates the results in row
  order.

So a cluster run equals the local run with the same seed to the last bit when each worker
has the device count of the local process (tests/test_cluster.py: the same compiled
programs and the same merge order). With another device count the model is compiled for
another device layout and each device reduces its own rows, so the statistics agree to
rounding: ``paper_validation`` on 2 one-device workers against a 2-device local run
differs by at most 2e-12 relative (a mean close to zero), its quantiles and probabilities
not at all.

Pitfalls handled here (README, "Beyond one machine"): workers are started with spawn (the
Dask default), with one XLA device and one XLA thread each (``WORKER_ENV``); tasks are
submitted with distinct keys, and the data scattered to the workers has random keys too
(``hash=False``); every worker switches float64 and the persistent
compilation cache on once (``_prepare_worker``), so it compiles each function once and a
second worker loads it from the cache; a task of a lost worker is run again by the
scheduler (``retries``), and the merge, keyed by chunk, is unchanged.
"""

from __future__ import annotations

import contextlib
import contextvars
import uuid
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from ..devices import emitter_flag_in_effect
from ..errors import InputError
from ..outputs import FLAG_NAMES
from ..schema import shown_text

# One device and one XLA thread per worker process (workers share the node's cores), and
# float64 from the start: the problem sent to a worker is unpickled before any task runs,
# and its arrays would otherwise become float32.
WORKER_ENV = {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1",
              "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "JAX_ENABLE_X64": "1"}


def worker_env() -> dict:
    """WORKER_ENV with this process's XLA emitter flag (``devices``): a worker's results
    must be the local run's to the last bit."""
    env = dict(WORKER_ENV)
    env["XLA_FLAGS"] = f"{env['XLA_FLAGS']} {emitter_flag_in_effect()}".strip()
    return env
CHUNKS_PER_TASK = 4
ROW_CHUNKS_PER_TASK = 4
# A row map's rows travel inside its tasks, through the scheduler, which keeps them until
# the task is done, so that a lost worker's task can be run again (``retries``; data
# scattered to a worker would be lost with it). Tasks stay below this many bytes of rows:
# below distributed's large-graph warning (10 MB by default), which a simulated
# experiment's 64 000 rows in one task set off, and spread over the workers.
ROW_TASK_BYTES = 8_000_000
RETRIES = 3

_CURRENT: contextvars.ContextVar = contextvars.ContextVar("errorlab_executor", default=None)


def current_executor():
    """The executor set by ``using`` (None: compute here)."""
    return _CURRENT.get()


@contextlib.contextmanager
def using(executor):
    """Run the chunks of every run inside the ``with`` block on ``executor``."""
    token = _CURRENT.set(executor)
    try:
        yield executor
    finally:
        _CURRENT.reset(token)


def map_rows(func: Callable, args: tuple, rows, chunk: int):
    """``func(*args, rows[i:i + chunk])`` over all rows, concatenated in row order: here
    (``chunks.map_chunks``) or on the current cluster. ``func`` must be a module-level
    function (it is sent to the workers)."""
    executor = current_executor()
    if executor is None:
        from .chunks import map_chunks

        return map_chunks(lambda part: func(*args, part), rows, chunk)
    return executor.map_rows(func, args, rows, chunk)


# --- on the workers ----------------------------------------------------------------------------

def _prepare_worker() -> None:
    """float64 and the persistent compilation cache, once per worker process."""
    import errorlab

    errorlab.enable_x64()
    from ..cache import enable_compilation_cache

    enable_compilation_cache()


def _pilot_task(problem, n_samples, seed, sampler, chunk_size):
    _prepare_worker()
    from .montecarlo import BLOCK, ChunkSource

    source = ChunkSource(problem, n_samples, seed, sampler, chunk_size)
    _, outs, _ = source.at(0)
    return np.asarray(outs[:min(BLOCK, n_samples)]), source.chunk


def _chunks_task(problem, n_samples, seed, sampler, chunk_size, thr, starts, accumulators):
    """Each chunk's reduced parts (on the host), for the client to merge in order."""
    _prepare_worker()
    import jax

    from .montecarlo import ChunkSource
    from .reduce import ChunkReducer

    source = ChunkSource(problem, n_samples, seed, sampler, chunk_size)
    reducer = ChunkReducer(*accumulators)
    out = []
    for start in starts:
        _, outs, flags = source.at(start)
        take = min(source.chunk, n_samples - start)
        parts = jax.device_get(reducer.reduce(outs, flags, take))
        per_target = parts[0]
        used = np.clip(take - per_target["bins"].shape[1] *
                       np.arange(per_target["count"].shape[0]), 0, None) > 0
        finite = all(np.all(np.isfinite(per_target[k][used])) for k in ("mean", "min",
                                                                       "max"))
        bad = 0 if finite else int(np.count_nonzero(~np.isfinite(np.asarray(outs)[:take])))
        out.append((start, take, parts, bad))
    return out


def rows_per_task(chunk: int, row_bytes: int) -> int:
    """Rows of a row map's task: whole compiled chunks (so the chunks start where a
    local run's do: the same bits), up to ROW_CHUNKS_PER_TASK of them and within
    ROW_TASK_BYTES, one chunk at least."""
    chunk = max(1, int(chunk))
    fit = ROW_TASK_BYTES // max(1, chunk * int(row_bytes))
    return chunk * max(1, min(ROW_CHUNKS_PER_TASK, fit))


def _rows_task(func, args, rows, chunk):
    _prepare_worker()
    from .chunks import map_chunks

    return map_chunks(lambda part: func(*args, part), rows, chunk)


# --- on the client -----------------------------------------------------------------------------

class DaskExecutor:
    """Chunks as tasks on a Dask distributed cluster (``distributed.Client``)."""

    def __init__(self, client, progress: bool = False):
        self.client = client
        self.progress = progress
        self._run = uuid.uuid4().hex[:8]  # distinct task keys per executor

    def _key(self, what: str, i: int) -> str:
        return f"errorlab-{what}-{self._run}-{uuid.uuid4().hex[:6]}-{i}"

    def montecarlo(self, problem, n_samples: int, seed: int, *, sampler: str,
                   chunk_size: int, thresholds: Mapping[str, Sequence[float]] | None,
                   quantiles: Sequence[float], progress: bool = False):
        from . import stats
        from .montecarlo import MonteCarloResult, reducer_from_pilot, threshold_array

        n_targets = int(problem.scenario.targets_deg.shape[0])
        thr, thr_report = threshold_array(thresholds or {}, n_targets)
        # hash=False: random keys. Under content-hashed ones a later run's scatter of the
        # same problem got this one's key, and the scheduler released it when this run's
        # futures went: its tasks failed with "lost dependencies" (tests/test_cluster.py).
        problem_f = self.client.scatter(problem, broadcast=True, hash=False)
        pilot, chunk = self.client.submit(
            _pilot_task, problem_f, n_samples, seed, sampler, chunk_size,
            key=self._key("pilot", 0), retries=RETRIES).result()
        reducer = reducer_from_pilot(pilot, thr)
        accumulators = (reducer.per_target, reducer.pooled)
        starts = list(range(0, n_samples, chunk))
        groups = [starts[i:i + CHUNKS_PER_TASK] for i in range(0, len(starts),
                                                                CHUNKS_PER_TASK)]
        futures = [self.client.submit(_chunks_task, problem_f, n_samples, seed, sampler,
                                      chunk_size, thr, g, accumulators,
                                      key=self._key("chunks", i), retries=RETRIES)
                   for i, g in enumerate(groups)]
        flag_counts = np.zeros((n_targets, len(FLAG_NAMES)), dtype=np.int64)
        for part_list in self._in_order(futures, n_samples, progress or self.progress):
            for start, take, parts, bad in part_list:
                flag_counts += reducer.absorb_parts(parts, take, start, lambda bad=bad: bad)
        pooled = reducer.pooled
        frac = flag_counts / n_samples
        return MonteCarloResult(n_samples, seed, sampler,
                                stats.finalize(reducer.per_target, quantiles),
                                stats.finalize(pooled, quantiles), frac, frac.mean(axis=0),
                                thr_report, None, np.asarray(pooled.edges),
                                np.asarray(pooled.hist))

    def _in_order(self, futures, total_samples: int, progress: bool):
        """Results of ``futures`` in submission order (the merge order), with a progress
        bar over the tasks as they finish."""
        from distributed import as_completed

        results = {}
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=len(futures), unit="task", leave=False)
        index = {f.key: i for i, f in enumerate(futures)}
        nxt = 0
        for f in as_completed(futures):
            results[index[f.key]] = f.result()
            if bar is not None:
                bar.update(1)
            while nxt in results:
                yield results.pop(nxt)
                nxt += 1
        if bar is not None:
            bar.close()

    def map_rows(self, func: Callable, args: tuple, rows, chunk: int):
        import jax

        rows = np.asarray(rows)
        per_task = rows_per_task(chunk, rows[:1].nbytes)
        # random keys, as in ``montecarlo``: the same arguments are mapped again and again
        args_f = self.client.scatter(args, broadcast=True, hash=False) if args else args
        futures = [self.client.submit(_rows_task, func, args_f, rows[i:i + per_task], chunk,
                                      key=self._key("rows", i), retries=RETRIES)
                   for i in range(0, len(rows), per_task)]
        parts = list(self._in_order(futures, len(rows), self.progress))
        return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *parts)


def _client_within(client_class, scheduler: str, timeout: str):
    """``Client(scheduler, timeout=timeout)``, or TimeoutError when it has not returned
    within that timeout and 5 s more. A port that accepts the connection but speaks
    another protocol (a Dask dashboard's, any HTTP server's) left the Client waiting for
    the scheduler's first message forever, with nothing said; its thread is left behind
    (the command exits at once after the error)."""
    import threading

    from dask.utils import parse_timedelta

    done: list = []

    def make():
        try:
            done.append((client_class(scheduler, timeout=timeout), None))
        except BaseException as exc:  # handed to the caller's thread
            done.append((None, exc))

    thread = threading.Thread(target=make, name="errorlab-connect", daemon=True)
    thread.start()
    wait_s = parse_timedelta(timeout, default="s") + 5.0
    thread.join(wait_s)
    if not done:
        raise TimeoutError(f"no Dask scheduler answered at {scheduler} within {wait_s:g} s "
                           "(a port of another service, such as the dashboard's?)")
    client, error = done[0]
    if error is not None:
        raise error
    return client


def connect(scheduler: str | None = None, workers: int | None = None,
            timeout: str = "5s"):
    """A ``distributed.Client``: to the scheduler at ``scheduler``, or to a LocalCluster of
    ``workers`` processes on this machine. One line (``InputError``) when the extra is
    not installed or the scheduler cannot be reached."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise InputError("--scheduler/--workers need Dask distributed (allowed: install the "
                         "extra: pip install -e \".[cluster]\")") from None
    if scheduler is not None:
        from distributed.comm.addressing import get_address_host_port

        try:  # before a Client: one that fails on its address leaves its event loop behind
            get_address_host_port(scheduler)
        except ValueError as exc:  # 'garbage', 'tcp://', 'http://x' (a traceback before)
            raise InputError(f"--scheduler {shown_text(scheduler, 80)!r}: not a scheduler "
                             f"address ({' '.join(str(exc).split())[:120]}; allowed: an "
                             "address such as tcp://HOST:8786)") from None
        try:
            client = _client_within(Client, scheduler, timeout)
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {scheduler}: cannot reach the scheduler "
                             f"({type(exc).__name__}: {' '.join(str(exc).split())[:120]}); "
                             "start it with 'dask scheduler' and workers with 'dask worker "
                             "ADDRESS'") from None
    else:
        # No dashboard, but the scheduler's HTTP server (health and metrics routes)
        # starts anyway, on port 8787 unless told otherwise: a second cluster (another
        # run, the user's own Dask) made distributed warn on stderr and move it. A free
        # port on this machine's loopback instead: nothing to warn about, nothing served
        # beyond this machine.
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               env=worker_env(), dashboard_address=None,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})
        client = Client(cluster)
    problems = sorted({p for p in client.run(_check_worker, emitter_flag_in_effect()).values()
                       if p})
    if problems:
        client.close()
        where = f"--scheduler {scheduler}" if scheduler is not None else f"--workers {workers}"
        raise InputError(f"{where}: {problems[0]} (README, 'Beyond one machine')")
    return client


def _check_worker(client_flags: str) -> str | None:
    """Why this worker would not compute the client's numbers, or None: float32 (started
    without JAX_ENABLE_X64=1), or other XLA emitters than the client's."""
    import jax

    if not jax.config.jax_enable_x64:
        return "a Dask worker computes in float32: start the workers with JAX_ENABLE_X64=1"
    mine = emitter_flag_in_effect()
    if mine != client_flags:
        return (f"a Dask worker's XLA_FLAGS give {mine or 'no emitter flag'}, this "
                f"process's {client_flags or 'none'} (allowed: the same; start the workers "
                f"with XLA_FLAGS=\"{client_flags} ...\")")
    return None
