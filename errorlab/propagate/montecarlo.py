"""Monte Carlo and quasi-Monte Carlo propagation, streamed in chunks.

Randomness. Sample k of source j in a run with seed s is the k-th standard normal
of Philox stream ``SOURCE_INDEX[j]`` under key s (``philox``: counter-based, so the
value is a pure function of (s, j, k)). A sample's values therefore depend on
nothing else - not on the chunk size, and not on which other sources are active
(adding a source does not shift the draws of the others). Chunks are whole blocks
of ``BLOCK`` samples. QMC samplers (scrambled Sobol', Latin hypercube) give row
i of one fixed sequence (``qmc.unit_samples``), mapped through the inverse CDFs.

Statistics. Each chunk is reduced on the device (``reduce``) and merged on the host
into mergeable accumulators (``stats``): per target and pooled over targets.
Histogram edges come from the first block (a fixed pilot), so quantiles and counts
are identical for any chunk size; means and SDs agree to floating-point rounding
(about 1e-13 relative). Memory is O(chunk), independent of the number of samples.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..devices import sharding_for
from ..outputs import FLAG_NAMES, OUTPUT_NAMES
from ..sources import SOURCE_INDEX
from ..traced import cached
from . import stats
from .chunks import BLOCK, model_rows
from .philox import block_normals, seed_key
from .problem import DrawLayout, DrawParams, Draws, Problem, _put_rows, layout_from_normal
from .qmc import unit_samples
from .reduce import ChunkReducer

SAMPLERS = ("random", "sobol", "lhs")


class MonteCarloResult(NamedTuple):
    n_samples: int
    seed: int
    sampler: str
    per_target: dict  # finalize() of the (T, K) accumulator
    pooled: dict  # finalize() of the (K,) accumulator (all targets together)
    flag_fraction: np.ndarray  # (T, F)
    flag_fraction_pooled: np.ndarray  # (F,)
    thresholds: dict  # {output: [thresholds]} as reported in p_within
    samples: object = None  # pandas.DataFrame when keep_samples
    pooled_edges: np.ndarray | None = None  # (K, n_bins + 1) histogram edges
    pooled_counts: np.ndarray | None = None  # (K, n_bins + 2) with under/overflow bins


def normal_draws(names, seed, block_ids):
    """Standard normals for the given blocks, shape (len(block_ids) * BLOCK, d).

    Column j is the Philox stream of source ``names[j]`` (a problem's random sources),
    numbered by its registry index (``philox.block_normals``)."""
    ids = [SOURCE_INDEX[n] for n in names]
    block_ids = jnp.asarray(block_ids)
    if not ids:
        return jnp.zeros((block_ids.shape[0] * BLOCK, 0))
    return block_normals(seed_key(seed), block_ids, ids, BLOCK)


def _draw_blocks(layout: DrawLayout, params: DrawParams, block_ids, seed):
    return layout_from_normal(layout, params, normal_draws(layout.names, seed, block_ids))


def _draw_unit(draws: Draws, u):
    return draws.from_unit(u)


# Compiled once per ``DrawLayout`` (the sources drawn and their kinds; their parameters
# are arguments, so a study's variants share one program: ``Problem.draw_columns``), and
# kept traced on disk (errorlab.traced): tracing the generator and the marginals again
# cost 0.1 s per variant in every warm run. The unit-cube draws (QMC) are compiled per
# ``Draws``.
_draw_blocks_cached = cached(_draw_blocks, "draw_blocks", static_argnums=(0,))
_draw_unit_cached = cached(_draw_unit, "draw_unit", static_argnums=(0,))


def draw_blocks(draws: Draws, block_ids, seed):
    """The perturbation vectors of whole blocks of a random-sampler run."""
    return _draw_blocks_cached(draws.layout, draws.params(), block_ids, seed)


def draw_unit(draws: Draws, u):
    """The perturbation vectors of unit-cube points (the QMC samplers)."""
    return _draw_unit_cached(draws, u)


def perturbation_samples(problem: Problem, n: int, seed: int, sampler: str = "random",
                         start: int = 0, chunk_size: int = 16384) -> np.ndarray:
    """The (n, S) perturbation vectors of samples [start, start + n) of a run, drawn in
    the chunks of a run with ``chunk_size`` (the same compiled draws; the same numbers
    for any chunk size)."""
    source = ChunkSource(problem, start + n, seed, sampler, chunk_size)
    first = start // source.chunk * source.chunk
    parts = [np.asarray(source.perturbations_at(s))
             for s in range(first, start + n, source.chunk)]
    return np.concatenate(parts)[start - first:start - first + n]


def threshold_array(thresholds: Mapping[str, Sequence[float]], n_targets: int):
    lists = [list(thresholds.get(name, [])) for name in OUTPUT_NAMES]
    width = max([1] + [len(t) for t in lists])
    arr = np.empty((len(OUTPUT_NAMES), width))
    for k, t in enumerate(lists):
        t = t or [np.inf]
        arr[k] = t + [t[-1]] * (width - len(t))
    return arr, {name: lst for name, lst in zip(OUTPUT_NAMES, lists, strict=True) if lst}


class ChunkSource:
    """The chunks of one run: ``at(start)`` dispatches the draws and the model for the
    chunk that begins at sample ``start`` (a multiple of ``chunk``) and returns
    (perturbations, outputs, flags) on the device(s). ``chunk`` is ``chunk_size``
    rounded up to whole blocks per device; the local loop and a cluster task use the
    same chunks, so they compute the same numbers."""

    def __init__(self, problem: Problem, n_samples: int, seed: int, sampler: str,
                 chunk_size: int):
        self.chunk = model_rows(chunk_size)  # whole blocks per device
        self.blocks_per_chunk = self.chunk // BLOCK
        self.problem, self.n_samples, self.seed, self.sampler = problem, n_samples, seed, \
            sampler
        self._run = _chunk_function(problem, sampler)
        self._shard_blocks = sharding_for(self.blocks_per_chunk)
        self._shard_rows = sharding_for(self.chunk)

    @staticmethod
    def _put(a, sharding):
        # NumPy arrays put on the devices: a jnp operation here (arange, asarray) would
        # be traced, lowered and looked up as a program of its own in every run
        # (14-50 ms each in a fresh process)
        return jax.device_put(a, sharding)

    def _input(self, start: int):
        """The chunk's block ids (random) or unit-cube points, placed as compiled."""
        if self.sampler == "random":
            b0 = start // BLOCK
            return self._put(np.arange(b0, b0 + self.blocks_per_chunk), self._shard_blocks)
        if self.sampler == "lhs":
            u = _lhs_rows(self.problem, self.n_samples, self.seed, start, self.chunk)
        else:
            u = unit_samples(self.sampler, self.chunk, self.problem.dimension, self.seed,
                             start=start)
        return self._put(np.asarray(u), self._shard_rows)

    def at(self, start: int):
        return self._run(self._input(start), self.seed)

    def ahead(self) -> None:
        """Make a random-sampler run's draws program ready in the background
        (``traced``); the model's is shared by every run of the problem's scenario."""
        if self.sampler == "random":
            draws = self.problem.draws
            _draw_blocks_cached.ahead(draws.layout, draws.params(), self._input(0),
                                      self.seed)

    def perturbations_at(self, start: int):
        """The chunk's (chunk, S) perturbation vectors alone (the draws' program)."""
        draws = self.problem.draws
        if self.sampler == "random":
            return draw_blocks(draws, self._input(start), self.seed)
        return draw_unit(draws, self._input(start))


    def outputs_of_rows(self, n: int, u=None) -> np.ndarray:
        """(n, T, K) model outputs of this run's first n samples, or, with ``u`` (n, d),
        of those unit-cube points (a "sobol" or "lhs" source), in this run's compiled
        chunks: no other program is compiled. The first n samples of a "random" or
        "sobol" run of any length are those of a run of n samples."""
        parts = []
        for start in range(0, n, self.chunk):
            take = min(self.chunk, n - start)
            if u is None:
                _, outs, _ = self.at(start)
            else:
                part = _padded_unit_rows(np.asarray(u[start:start + take]), self.chunk)
                _, outs, _ = self._run(self._put(np.asarray(part), self._shard_rows),
                                       self.seed)
            parts.append(np.asarray(outs)[:take])
        return np.concatenate(parts)


def _chunk_function(problem: Problem, sampler: str):
    """Draws -> perturbations -> outputs for one chunk: the draws and the model are the
    module-level compiled functions (the seed is an argument), so other seeds, sample
    counts, problems with equal distributions and the tolerance search reuse them."""
    draws = problem.draws

    def run(ids_or_u, seed):
        x = draw_blocks(draws, ids_or_u, seed) if sampler == "random" else \
            draw_unit(draws, ids_or_u)
        ev = problem.evaluate_jit(x)
        return x, ev.outputs, ev.flags

    return run


def run_montecarlo(problem: Problem, n_samples: int, seed: int = 0, *,
                   sampler: str = "random", chunk_size: int = 16384,
                   thresholds: Mapping[str, Sequence[float]] | None = None,
                   quantiles: Sequence[float] = (0.05, 0.5, 0.95),
                   keep_samples: bool = False, progress: bool = False) -> MonteCarloResult:
    """Propagate the problem's sources by (quasi-)Monte Carlo.

    Parameters
    ----------
    n_samples : number of samples (for "sobol" a power of two keeps the balance
        properties of the sequence).
    seed : the run's seed; the same seed gives the same samples for any chunk size.
    sampler : "random" (Philox normals), "sobol" (scrambled, scipy.stats.qmc) or "lhs".
    chunk_size : samples per compiled call, rounded up to a multiple of BLOCK.
    thresholds : {output: [t, ...]} for P(|error| <= t).
    keep_samples : also return every sample as a pandas DataFrame (small runs).
    """
    if sampler not in SAMPLERS:
        raise ValueError(f"sampler = {sampler!r} is not allowed (allowed: {', '.join(SAMPLERS)})")
    if n_samples < 2:
        raise ValueError(f"samples = {n_samples} is too small (allowed: >= 2)")
    from .executor import current_executor

    executor = current_executor()
    if executor is not None:
        if keep_samples:
            raise ValueError("keep_samples is not allowed on a cluster (the samples stay on "
                             "the workers; run it locally)")
        return executor.montecarlo(problem, n_samples, seed, sampler=sampler,
                                   chunk_size=chunk_size, thresholds=thresholds,
                                   quantiles=quantiles, progress=progress)
    source = ChunkSource(problem, n_samples, seed, sampler, chunk_size)
    chunk, chunk_at = source.chunk, source.at
    n_targets = int(problem.scenario.targets_deg.shape[0])
    thr, thr_report = threshold_array(thresholds or {}, n_targets)

    reducer = None
    flag_counts = np.zeros((n_targets, len(FLAG_NAMES)), dtype=np.int64)
    kept = []
    bar = _progress(n_samples, progress)
    start, pending = 0, None
    # One chunk in flight: chunk i + 1 is dispatched (draws, model, device reduction)
    # before the host merges chunk i, so the two overlap.
    while start < n_samples or pending is not None:
        dispatched = None
        if start < n_samples:
            x, outs, flags = chunk_at(start)
            take = min(chunk, n_samples - start)
            if reducer is None:
                reducer = reducer_from_pilot(np.asarray(outs)[:min(BLOCK, take)], thr)
            dispatched = (reducer.reduce(outs, flags, take), take, start, outs)
            if keep_samples:
                kept.append((start, np.asarray(x)[:take], np.asarray(outs)[:take]))
            start += take
        if pending is not None:
            flag_counts += reducer.absorb(*pending)
            bar.update(pending[1])
        pending = dispatched
    bar.close()
    pooled = reducer.pooled
    frac = flag_counts / n_samples
    samples = _to_frame(problem, kept) if keep_samples else None
    return MonteCarloResult(n_samples, seed, sampler, stats.finalize(reducer.per_target, quantiles),
                            stats.finalize(pooled, quantiles), frac, frac.mean(axis=0),
                            thr_report, samples, np.asarray(pooled.edges),
                            np.asarray(pooled.hist))


def reduction_ahead(problem: Problem, chunk_size: int,
                    thresholds: Mapping[str, Sequence[float]] | None = None) -> None:
    """Make the chunk reduction's program of a run (``run_montecarlo`` with this chunk
    size and these thresholds) ready in the background (``traced``). The run reduces the
    model's outputs, so it would otherwise trace and compile the reduction only once the
    model's program is done; its shapes do not depend on the outputs' values, which a
    pilot of the right shape stands in for here."""
    chunk = model_rows(chunk_size)
    n_targets = int(problem.scenario.targets_deg.shape[0])
    thr, _ = threshold_array(thresholds or {}, n_targets)
    shape = (chunk, n_targets, len(OUTPUT_NAMES))
    pilot = np.broadcast_to(np.linspace(-1.0, 1.0, BLOCK)[:, None, None], (BLOCK,) + shape[1:])
    outs = _put_rows(np.zeros(shape))  # placed as the model's chunks are
    flags = _put_rows(np.zeros((chunk, n_targets, len(FLAG_NAMES)), dtype=bool))
    reducer_from_pilot(pilot, thr).reduce_ahead(outs, flags)


def reducer_from_pilot(pilot: np.ndarray, thr: np.ndarray) -> ChunkReducer:
    """The chunk reducer, with histogram edges from the first block (a fixed pilot, so
    the quantiles do not depend on the chunk size)."""
    if not np.all(np.isfinite(pilot)):
        bad = int(np.count_nonzero(~np.isfinite(pilot)))
        raise FloatingPointError(f"{bad} non-finite outputs in samples 0...{len(pilot) - 1}: "
                                 "the model left its domain")
    flat_pilot = pilot.reshape(-1, pilot.shape[-1])
    return ChunkReducer(
        stats.init(pilot.shape[1:], stats.edges_from_pilot(pilot),
                   thresholds=np.broadcast_to(thr, pilot.shape[1:] + thr.shape[-1:])),
        stats.init(pilot.shape[2:], stats.edges_from_pilot(flat_pilot), thresholds=thr))


def _lhs_rows(problem, n_total, seed, start, chunk):
    take = min(chunk, n_total - start)
    return _padded_unit_rows(unit_samples("lhs", take, problem.dimension, seed, start=start,
                                          n_total=n_total), chunk)


def _padded_unit_rows(u: np.ndarray, chunk: int) -> np.ndarray:
    """Unit-cube rows padded with the cube's centre to the compiled chunk shape (the
    padding is discarded)."""
    if len(u) < chunk:
        u = np.concatenate([u, np.full((chunk - len(u), u.shape[1]), 0.5)], axis=0)
    return u


def _progress(total: int, enabled: bool):
    if enabled:
        from tqdm import tqdm

        return tqdm(total=total, unit="sample", unit_scale=True, leave=False)

    class _Null:
        def update(self, n):
            pass

        def close(self):
            pass

    return _Null()


def _to_frame(problem: Problem, kept):
    import pandas as pd

    from ..model.scene import PERTURBATION_FIELDS

    frames = []
    for start, x, outs in kept:
        n, t, _ = outs.shape
        idx = np.repeat(np.arange(start, start + n), t)
        tgt = np.tile(np.arange(t), n)
        data = {"sample": idx, "target": tgt}
        for name in problem.random_names:
            data[name] = np.repeat(x[:, PERTURBATION_FIELDS.index(name)], t)
        for k, name in enumerate(OUTPUT_NAMES):
            data[name] = outs[:, :, k].ravel()
        frames.append(pd.DataFrame(data))
    return pd.concat(frames, ignore_index=True)
