"""``errorlab bench``: throughput of the full workflow, every source active, float64.

The model is the seed's sweep scenario (4 targets, 3 trocars) with every error source
at its default distribution and the exact initial-position solve (the same arithmetic
in all three implementations). Timed after compilation, in one process, so the
ratios compare like with like on the same (noisy) machine:

* errorlab: Philox normals -> perturbations -> vmapped workflow -> on-device
  sums, in chunks of 16384 samples on CPUs and 2^22 on an accelerator
  (``default_chunk_rows``; a Python loop over chunks); and, separately, a
  whole ``run_montecarlo`` call with its streamed statistics (moments, histograms,
  threshold counts, flags), as studies run it (``montecarlo_samples_per_s``);
* the per-sample NumPy loop of ``errorlab.reference`` (what a researcher writes first),
  on a subset;
* the vectorised NumPy version of ``errorlab.reference``.

Peak memory: the process's peak RSS after N/4 and after N samples (flat in N means
the two agree up to allocator noise). The random normals alone are timed for
errorlab's Philox/Box-Muller generator and for ``jax.random.normal`` (threefry), the
reason errorlab has its own.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..devices import sharding_for
from ..heap import peak_rss_mb
from ..model.robot import RobotModel
from ..propagate.montecarlo import BLOCK, normal_draws
from ..propagate.problem import Problem
from ..seed.findings import SEED_CENTRE_DEG, SEED_TARGETS_DEG, seed_scenario
from ..sources import REGISTRY

# An accelerator (a CUDA GPU) launches each of the model's fused kernels (about 230) at
# every call, some microseconds each: a chunk of millions of rows keeps that a small
# part of a call there, where 16384 rows per call would leave the GPU mostly waiting. On
# CPUs 16384 rows is the studies' own default chunk (``model_rows``).
CPU_CHUNK_ROWS = 16384
ACCELERATOR_CHUNK_ROWS = 2**22
# samples timed by default: about 2 s at the 2-core machine's 10^6 samples/s, and
# 2^28 = 268 million, a quarter of a second at the 10^9 samples/s aimed at on a GPU
CPU_SAMPLES = 2_000_000
ACCELERATOR_SAMPLES = 2**28


def default_chunk_rows(platform: str) -> int:
    """Rows per compiled call of the bench's pipeline on this JAX platform ("cpu",
    "gpu", ...)."""
    return CPU_CHUNK_ROWS if platform == "cpu" else ACCELERATOR_CHUNK_ROWS


def default_samples(platform: str) -> int:
    """Samples the bench times by default on this JAX platform."""
    return CPU_SAMPLES if platform == "cpu" else ACCELERATOR_SAMPLES


def bench_problem() -> Problem:
    sc = seed_scenario(robot=RobotModel(initial_position="exact"))
    return Problem(sc, {n: s.default for n, s in REGISTRY.items()})


def reference_params() -> dict:
    from ..reference import DEFAULT_PARAMS

    p = dict(DEFAULT_PARAMS)
    p.update(targets_deg=np.asarray(SEED_TARGETS_DEG), centre_deg=np.asarray(SEED_CENTRE_DEG),
             initial_position="exact")
    return p


def run_bench(samples: int | None = None, loop_samples: int = 2000, chunk: int | None = None,
              image: bool = True, study: bool = True) -> dict:
    """The bench's figures (module docstring). samples, chunk: samples timed and rows per
    compiled call (None: this platform's defaults, ``default_samples`` and
    ``default_chunk_rows``); the chunk is rounded up to whole blocks per device
    (``chunks.model_rows``), and at least one chunk is timed."""
    from ..propagate.chunks import model_rows
    from ..propagate.montecarlo import run_montecarlo
    from ..reference import simulate_loop, simulate_vectorised

    platform = jax.default_backend()
    samples = default_samples(platform) if samples is None else int(samples)
    chunk = model_rows(default_chunk_rows(platform) if chunk is None else chunk)
    problem = bench_problem()
    blocks = chunk // BLOCK

    @jax.jit
    def step(block_ids):
        x = problem.perturbations_from_normal(normal_draws(problem.random_names, 0, block_ids))
        out = problem.evaluate(x).outputs
        return jnp.sum(out, axis=0), jnp.sum(out**2, axis=0)

    shard = sharding_for(blocks)

    def ids(c):
        a = jnp.arange(c * blocks, (c + 1) * blocks)
        return jax.device_put(a, shard) if shard is not None else a

    jax.block_until_ready(step(ids(0)))  # compile
    n_chunks = max(1, samples // chunk)
    quarter = max(1, n_chunks // 4)
    t0 = time.perf_counter()
    for c in range(n_chunks):
        jax.block_until_ready(step(ids(c)))
        if c + 1 == quarter:
            rss_quarter = peak_rss_mb()
    dt = time.perf_counter() - t0
    rss_full = peak_rss_mb()
    n_done = n_chunks * chunk
    jax_rate = n_done / dt

    # References on the same perturbation distribution (precomputed: their time
    # excludes drawing the samples).
    n_vec = min(200_000, n_done)
    x = np.asarray(problem.perturbations_from_normal(
        normal_draws(problem.random_names, 1, jnp.arange(-(-n_vec // BLOCK))))[:n_vec])
    params = reference_params()
    simulate_vectorised(params, x[:1000])  # warm caches
    t0 = time.perf_counter()
    simulate_vectorised(params, x)
    vec_rate = n_vec / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    simulate_loop(params, x[:loop_samples])
    loop_rate = loop_samples / (time.perf_counter() - t0)

    # The whole run_montecarlo call as a study makes it: draws, model, the streamed
    # statistics (device reduction, host merge), 4 targets and 2 thresholds. Compiled
    # first with the same chunk and thresholds (the thresholds' count is a shape of the
    # reduction's program), so that no compilation is timed.
    thresholds = {"tip_error_mm": [0.5, 1.0]}
    run_montecarlo(problem, chunk, seed=0, chunk_size=chunk, thresholds=thresholds)
    t0 = time.perf_counter()
    run_montecarlo(problem, n_done, seed=1, chunk_size=chunk, thresholds=thresholds)
    mc_rate = n_done / (time.perf_counter() - t0)
    stages = _stage_times(problem, chunk, shard, blocks)

    res = {
        **_rng_rates(problem),
        "samples": n_done, "targets_per_sample": len(SEED_TARGETS_DEG),
        "sources_active": problem.dimension, "dtype": "float64",
        "device": str(jax.devices()[0]), "device_kind": jax.devices()[0].device_kind,
        "backend": platform, "devices": len(jax.devices()), "cpu_count": _cpus(),
        "chunk_rows": chunk,
        "samples_per_s": jax_rate,
        "montecarlo_samples_per_s": mc_rate,
        **stages,
        "reference_loop_samples_per_s": loop_rate,
        "reference_vectorised_samples_per_s": vec_rate,
        "speedup_vs_loop": jax_rate / loop_rate,
        "speedup_vs_vectorised": jax_rate / vec_rate,
        "peak_rss_mb": rss_full, "peak_rss_mb_at_quarter": rss_quarter,
    }
    if image:
        from ..cli.locate import bench_locate

        res["image_locate_2000px_s"] = bench_locate(size_px=2000)["seconds_median"]
    if study:
        res.update(study_times())
    return res


def _stage_times(problem: Problem, chunk: int, shard, blocks: int, repeat: int = 16) -> dict:
    """us per sample of the two compiled stages run_montecarlo calls (compiled by it
    already): the draws (Philox normals -> perturbations) and the model (evaluate),
    each on its own, on the devices the bench uses (``taskset -c 0 errorlab bench``
    gives the figures for one core)."""
    from ..propagate.montecarlo import draw_blocks

    draws = problem.draws

    def draw(block_ids, seed):
        return draw_blocks(draws, block_ids, seed)

    def ids(c):
        a = jnp.arange(c * blocks, (c + 1) * blocks)
        return jax.device_put(a, shard) if shard is not None else a

    x = jax.block_until_ready(draw(ids(0), 0))
    jax.block_until_ready(problem.evaluate_jit(x))
    out = {}
    for name, f in (("draws_us_per_sample", lambda c: draw(ids(c), 0)),
                    ("model_us_per_sample", lambda c: problem.evaluate_jit(x))):
        t0 = time.perf_counter()
        for c in range(repeat):
            jax.block_until_ready(f(c))
        out[name] = (time.perf_counter() - t0) / (repeat * chunk) * 1e6
    return out


def _rng_rates(problem: Problem, blocks: int = 64, repeat: int = 5) -> dict:
    """ns per standard normal: errorlab's Philox/Box-Muller and jax.random.normal."""
    d = problem.dimension

    @jax.jit
    def philox(b):
        return jnp.sum(normal_draws(problem.random_names, 0, b), axis=0)

    @jax.jit
    def threefry(b):
        base = jax.random.key(0)
        one = jax.vmap(lambda i: jax.random.normal(jax.random.fold_in(base, i), (BLOCK, d)))
        return jnp.sum(one(b), axis=(0, 1))

    out = {}
    ids = jnp.arange(blocks)
    for name, f in (("rng_philox_ns_per_normal", philox),
                    ("rng_threefry_ns_per_normal", threefry)):
        jax.block_until_ready(f(ids))
        t0 = time.perf_counter()
        for _ in range(repeat):
            jax.block_until_ready(f(ids))
        out[name] = (time.perf_counter() - t0) / repeat / (blocks * BLOCK * d) * 1e9
    return out


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def format_bench(r: dict) -> str:
    lines = [
        f"errorlab bench: {r['samples']:,} samples x {r['targets_per_sample']} targets, "
        f"{r['sources_active']} sources, {r['dtype']}, {r['devices']} x {r['device']} "
        f"({r['device_kind']}), {r['cpu_count']} CPUs, {r['chunk_rows']:,} rows per call",
        f"  errorlab (JAX)          {r['samples_per_s']:>14,.0f} samples/s",
        f"  run_montecarlo          {r['montecarlo_samples_per_s']:>14,.0f} samples/s"
        "   (with the streamed statistics)",
        f"  NumPy vectorised        {r['reference_vectorised_samples_per_s']:>14,.0f} samples/s"
        f"   (errorlab is {r['speedup_vs_vectorised']:.1f}x)",
        f"  NumPy per-sample loop   {r['reference_loop_samples_per_s']:>14,.0f} samples/s"
        f"   (errorlab is {r['speedup_vs_loop']:.0f}x)",
        f"  peak RSS {r['peak_rss_mb']:.0f} MB (after N/4: {r['peak_rss_mb_at_quarter']:.0f} MB)",
        f"  stages: draws {r['draws_us_per_sample']:.2f} us, model "
        f"{r['model_us_per_sample']:.2f} us per sample",
        f"  random normals: Philox/Box-Muller {r['rng_philox_ns_per_normal']:.1f} ns, "
        f"jax.random.normal {r['rng_threefry_ns_per_normal']:.1f} ns per value",
    ]
    if "image_locate_2000px_s" in r:
        lines.append(f"  image: locate a 2000 x 2000 px image in "
                     f"{r['image_locate_2000px_s']:.3f} s")
    if "study_cold_s" in r:
        lines.append(f"  errorlab run {r['study']}: {r['study_cold_s']:.1f} s with an empty "
                     f"compilation cache, {r['study_warm_s']:.1f} s with a filled one "
                     f"(peak RSS {r['study_cold_peak_rss_mb']:.0f} and "
                     f"{r['study_warm_peak_rss_mb']:.0f} MB; its figure worker's "
                     f"{_mb(r['study_cold_worker_peak_rss_mb'])} and "
                     f"{_mb(r['study_warm_worker_peak_rss_mb'])})")
    return "\n".join(lines)


STUDY = Path(__file__).resolve().parents[2] / "studies" / "paper_validation.toml"


def _mb(value) -> str:
    return "none" if value is None else f"{value:.0f} MB"


def study_times(study: Path = STUDY) -> dict:
    """Wall time of ``errorlab run STUDY`` as a user feels it, compilation included: in a
    fresh process against an empty compilation cache (cold), then again against the
    cache the first run filled (warm), each run as the ``errorlab`` command runs
    (``python -m errorlab.cli``: its figure-writing workers, its exit); and each run's
    peak resident memory, the command's own process's, as its ``--timings`` line gives
    it (``heap.peak_rss_mb``; not ``getrusage``'s children's maximum, which would count
    this process's own memory at each start), and its figure workers' (the largest
    worker's, None where no worker wrote a figure)."""
    import re
    import subprocess
    import sys
    import tempfile

    if not study.exists():
        return {}
    with tempfile.TemporaryDirectory(prefix="errorlab-bench-") as tmp:
        env = {**os.environ, "ERRORLAB_CACHE_DIR": str(Path(tmp) / "cache")}
        env.pop("ERRORLAB_NO_CACHE", None)
        times, peaks, worker_peaks = [], [], []
        for i in range(2):
            out = Path(tmp) / f"run{i}"
            t0 = time.perf_counter()
            done = subprocess.run([sys.executable, "-m", "errorlab.cli", "run", str(study),
                                   "--out", str(out), "--quiet", "--timings"], env=env,
                                  capture_output=True, text=True)
            wall = time.perf_counter() - t0
            if done.returncode != 0:
                raise RuntimeError(f"errorlab run {study} failed: {done.stderr[-500:]}")
            peak = re.search(r"peak memory (\d+) MB", done.stderr)
            if peak is None:
                raise RuntimeError(f"errorlab run {study} --timings gave no peak memory: "
                                   f"{done.stderr[-500:]}")
            times.append(wall)
            peaks.append(float(peak.group(1)))
            workers = re.search(r"figure workers' ([\d, ]+) MB", done.stderr)
            worker_peaks.append(max(float(v) for v in workers.group(1).split(", "))
                                if workers else None)
    return {"study": f"studies/{study.name}", "study_cold_s": times[0],
            "study_warm_s": times[1], "study_cold_peak_rss_mb": peaks[0],
            "study_warm_peak_rss_mb": peaks[1], "study_peak_rss_mb": max(peaks),
            "study_cold_worker_peak_rss_mb": worker_peaks[0],
            "study_warm_worker_peak_rss_mb": worker_peaks[1]}
