"""Per-chunk Monte Carlo statistics on the device, merged into the host accumulators.

A chunk's outputs stay on the device. There, for the rows that count (a last chunk
is padded to the compiled shape), errorlab reduces them to the count, mean, sum of
squared deviations, extrema and threshold counts of every output element, and to the
histogram bin of every value (``stats.dyadic_bin_index``, the function the host
path uses, so the histogram is the same). Only these come back: the host merges
them into ``stats`` accumulators (Chan et al.'s formula, as for any two batches) and
counts the bins with ``np.bincount``. With NumPy statistics on the host, the host
took 85 % of a Monte Carlo run.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from ..traced import cached
from . import stats


def _summary(x, valid, edges, thresholds):
    """Reduced parts of one batch: x (n,) + S, valid (n,), edges S + (n_bins + 1,),
    thresholds S + (n_thr,)."""
    n, shape = x.shape[0], x.shape[1:]
    m = math.prod(shape)
    x = x.reshape(n, m)
    w = valid[:, None]
    count = jnp.sum(valid)
    mean = jnp.sum(jnp.where(w, x, 0.0), axis=0) / count
    # Two passes, as stats.update does (stable for large offsets).
    m2 = jnp.sum(jnp.where(w, (x - mean) ** 2, 0.0), axis=0)
    thr = thresholds.reshape(m, -1)
    within = jnp.sum(w[..., None] & (jnp.abs(x)[..., None] <= thr[None]), axis=0)
    e = edges.reshape(m, -1)
    idx = stats.dyadic_bin_index(e, x, xp=jnp)
    # Close the last regular bin (as stats does): x == e_last is in range.
    idx = jnp.where(x == e[None, :, -1], e.shape[-1] - 1, idx).astype(jnp.int16)
    return {
        "count": count, "mean": mean.reshape(shape), "m2": m2.reshape(shape),
        "min": jnp.min(jnp.where(w, x, jnp.inf), axis=0).reshape(shape),
        "max": jnp.max(jnp.where(w, x, -jnp.inf), axis=0).reshape(shape),
        "n_within": within, "bins": idx,
    }


def _reduce_rows(outs, flags, first_row, take, edges_t, thr_t, edges_p, thr_p):
    """Summaries of the rows [first_row, first_row + n) of a chunk (those below take
    count), each with a leading axis of length 1."""
    n, t, k = outs.shape
    valid = first_row + jnp.arange(n) < take
    per_target = _summary(outs, valid, edges_t, thr_t)
    pooled = _summary(outs.reshape(n * t, k), jnp.repeat(valid, t), edges_p, thr_p)
    flag_counts = jnp.sum(valid[:, None, None] & flags, axis=0)
    return jax.tree_util.tree_map(lambda a: a[None], (per_target, pooled, flag_counts))


def _reduce_chunk(outs, flags, take, edges_t, thr_t, edges_p, thr_p, mesh=None):
    """Each device summarises its own rows: a reduction across devices would make them
    wait for each other at every sum (two thirds of this step in a profile), while
    the host merges a few small partial summaries for free."""
    if mesh is None or mesh.size < 2:
        return _reduce_rows(outs, flags, 0, take, edges_t, thr_t, edges_p, thr_p)
    from jax.sharding import PartitionSpec as P

    (axis,) = mesh.axis_names
    rows = outs.shape[0] // mesh.size

    def local(o, f, tk, *args):
        first = jax.lax.axis_index(axis) * rows
        return _reduce_rows(o, f, first, tk, *args)

    return _shard_map()(local, mesh=mesh, in_specs=(P(axis), P(axis)) + (P(),) * 5,
                        out_specs=P(axis))(outs, flags, take, edges_t, thr_t, edges_p, thr_p)


# Kept traced on disk (``traced``): the shard_map's tracing and lowering took 0.1 s of
# every run's start. mesh (static) is None with one device.
_reduce_chunk_cached = cached(_reduce_chunk, "reduce_chunk", static_argnums=(7,))


def _shard_map():
    # jax.shard_map is the public name from jax 0.6; the supported floor (0.4.30) has
    # only the experimental one, with the same arguments.
    if hasattr(jax, "shard_map"):
        return jax.shard_map
    from jax.experimental.shard_map import shard_map

    return shard_map


class ChunkReducer:
    """Reduces device chunks into a per-target (T, K) and a pooled (K,) accumulator."""

    def __init__(self, per_target: stats.Accumulator, pooled: stats.Accumulator):
        if not (stats.is_dyadic(per_target.edges) and stats.is_dyadic(pooled.edges)):
            raise ValueError("device-side binning needs dyadic edges (stats.is_dyadic; "
                             "stats.edges_from_pilot makes them)")
        if per_target.n_bins + 2 > np.iinfo(np.int16).max:
            raise ValueError(f"{per_target.n_bins} histogram bins do not fit the int16 bins")
        self.per_target, self.pooled = per_target, pooled
        # Thresholds broadcast to the shapes _summary expects, on the device once (put
        # there, not converted: ``jnp.asarray`` would lower a conversion program first).
        self._args = tuple(jax.device_put(np.asarray(a)) for a in (
            per_target.edges, per_target.thresholds, pooled.edges, pooled.thresholds))

    def reduce(self, outs, flags, take: int):
        """Dispatch the reduction of one chunk (asynchronous; see ``absorb``)."""
        return _reduce_chunk_cached(*self._arguments(outs, flags, take))

    def reduce_ahead(self, outs, flags) -> None:
        """Make ``reduce``'s program for chunks like these ready in the background
        (``traced``; ``montecarlo.reduction_ahead``)."""
        _reduce_chunk_cached.ahead(*self._arguments(outs, flags, outs.shape[0]))

    def _arguments(self, outs, flags, take: int) -> tuple:
        # one place for both calls: the program made ahead is the one ``reduce`` calls
        return (outs, flags, jax.device_put(np.int32(take)), *self._args,
                getattr(outs.sharding, "mesh", None))

    def absorb(self, reduced, take: int, first_sample: int, outs) -> np.ndarray:
        """Merge a dispatched reduction into the accumulators; returns the flag counts.
        ``outs`` (the chunk's outputs, on the device) is read only to report
        non-finite values, which show as non-finite means or infinite extrema."""
        return self.absorb_parts(jax.device_get(reduced), take, first_sample,
                                 lambda: int(np.count_nonzero(~np.isfinite(
                                     np.asarray(outs)[:take]))))

    def absorb_parts(self, parts, take: int, first_sample: int, count_bad) -> np.ndarray:
        """``absorb`` for reduced parts already on the host (a cluster task's result);
        ``count_bad()`` counts the chunk's non-finite outputs, for the error message."""
        per_target, pooled, flag_counts = parts
        t = self.per_target.shape[0]
        # One partial summary per device, rows in order: device d holds rows
        # [d rows, (d + 1) rows) of the chunk (the last chunk's may all be padding).
        rows = per_target["bins"].shape[1]
        valid = np.clip(take - rows * np.arange(per_target["count"].shape[0]), 0, rows)
        used = valid > 0
        if not all(np.all(np.isfinite(per_target[k][used])) for k in ("mean", "min", "max")):
            bad = count_bad()
            raise FloatingPointError(
                f"{bad} non-finite outputs in samples "
                f"{first_sample}...{first_sample + take - 1}: the model left its domain")
        for d in np.flatnonzero(used):
            self.per_target = self._merge(self.per_target, per_target, d, int(valid[d]))
            self.pooled = self._merge(self.pooled, pooled, d, int(valid[d]) * t)
        return np.asarray(flag_counts, dtype=np.int64).sum(axis=0)

    @staticmethod
    def _merge(acc: stats.Accumulator, part: dict, d: int, rows: int) -> stats.Accumulator:
        hist = stats.histogram_from_bins(part["bins"][d, :rows], acc.n_bins)
        return stats.merge(acc, stats.from_parts(
            acc, part["count"][d], part["mean"][d], part["m2"][d], part["min"][d],
            part["max"][d], hist, part["n_within"][d]))
