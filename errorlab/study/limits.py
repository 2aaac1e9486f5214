"""``[analysis]`` and the resource limits: the sampling keys shared by the kinds, and the
refusal of runs that would not fit in memory or would run for hours (README, "Study
files")."""

from __future__ import annotations

from typing import Any

from ..errors import InputError
from ..outputs import OUTPUT_NAMES, canonical
from ..schema import (
    Choice,
    Field,
    Flag,
    Integer,
    Numbers,
    as_table,
    check_table,
    reject,
    unknown_key,
)

# Resource limits (README, "Study files"). Memory: a Monte Carlo chunk holds about
# BYTES_PER_ROW per sample and target on the device (measured with ru_maxrss, chunks of
# 2^14-2^18 samples x 4 targets: 630-1840 B); QMC designs and the Sobol' design are held
# in memory whole. Time: sample-targets per second of a whole run on the 2-core machine
# (``errorlab bench``: montecarlo_samples_per_s 451 000 x 4 targets, rounded down).
MAX_SAMPLES = 10**10
MAX_CHUNK = 2**20
MAX_TARGETS = 1000
BYTES_PER_ROW = 1024
MEMORY_LIMIT_BYTES = 4 * 2**30
ROWS_PER_S = 1.0e6
LONG_RUN_S = 1800.0
MAX_CHUNK_ROWS = 2**22  # samples x targets of one chunk

ANALYSIS: dict[str, dict[str, Field]] = {
    "analysis": {
        "samples": Integer("Monte Carlo samples (sobol: base samples N; map: per point)",
                           100_000, low=2, high=MAX_SAMPLES),
        "seed": Integer("random seed", 0, low=0, high=2**63 - 1),
        "sampler": Choice("sampling method", "random", options=("random", "sobol", "lhs")),
        "chunk_size": Integer("samples per compiled call (chunk_size x targets <= 2^22: "
                              "about 1 kB each)", 16384, low=1, high=MAX_CHUNK),
        "quantiles": Numbers("reported quantiles", [0.05, 0.5, 0.95], low=0.0, high=1.0,
                             low_open=True, high_open=True, max_length=99, distinct=True),
        "keep_samples": Flag("write every sample (samples.csv; <= 2e6 rows)", False),
        "compare_linear": Flag("also run the linearised propagation", True),
        "bootstrap": Integer("bootstrap resamples (sobol; 0: no intervals)", 200, low=0,
                             high=10_000),
        "convergence": Flag("error of the mean vs N for random/sobol/lhs", False),
        "landing": Flag("landing-error ellipses at the targets (a second Monte Carlo pass of "
                        "up to 65536 samples; linearised with compare_linear)", False),
    },
    "analysis.thresholds": {
        name: Numbers(f"P(|{name}| <= t), t in the output's unit", low=0.0, low_open=True,
                      max_length=20)
        for name in OUTPUT_NAMES},
}


def analysis_key(key: str, overrides) -> str:
    """How an error names an analysis key: '--samples' when the CLI flag set it."""
    return f"--{key}" if overrides and overrides.get(key) is not None else f"analysis.{key}"


def parse_analysis(path: str, kind, table, overrides, scenario, notes: list) -> dict:
    """The ``[analysis]`` keys the kind reads, at their values or defaults, with
    ``thresholds`` {output: [t, ...]} under the outputs' current names."""
    table = as_table(path, "analysis", table)
    analysis = check_table(path, "analysis", table, ANALYSIS["analysis"],
                           subtables=("thresholds",))
    for k, v in (overrides or {}).items():
        if v is None:
            continue
        if k not in kind.analysis_keys:
            raise InputError(f"--{k} {v} is not used by kind = {kind.kind} (allowed: only "
                             "with a kind that samples; remove it)")
        analysis[k] = ANALYSIS["analysis"][k].check(path, f"--{k}", v)
    given = as_table(path, "analysis.thresholds", table.get("thresholds", {}))
    fields = ANALYSIS["analysis.thresholds"]
    thresholds = {}
    for name, value in given.items():
        new = canonical(name)
        if new not in fields:
            raise unknown_key(path, f"analysis.thresholds.{name}", value, name, list(fields))
        if new != name:
            if new in given:
                raise InputError(f"{path}: analysis.thresholds.{name} and .{new} are both "
                                 f"given ({name} is the old name of {new}; allowed: one)")
            notes.append(f"{path}: analysis.thresholds.{name} is the old name of {new} "
                         "(accepted in this version)")
        # checked under the name the file gives, so the error names what the user wrote
        thresholds[new] = fields[new].check(path, f"analysis.thresholds.{name}", value)
    analysis["thresholds"] = thresholds
    n_targets = len(scenario.targets_deg)
    if "chunk_size" not in table:  # the default, kept within the memory bound
        analysis["chunk_size"] = min(analysis["chunk_size"],
                                     max(1024, (MAX_CHUNK_ROWS // n_targets) // 1024 * 1024))
    if analysis["keep_samples"] and analysis["samples"] * n_targets > 2_000_000:
        raise reject(path, "analysis.keep_samples", True, "false for more than 2e6 rows "
                     "(samples x targets); the statistics do not need the samples")
    if analysis["chunk_size"] * n_targets > MAX_CHUNK_ROWS:
        raise reject(path, "analysis.chunk_size", analysis["chunk_size"],
                     f"chunk_size x {n_targets} targets <= 2^22 (about 1 kB of memory each)")
    return {k: v for k, v in analysis.items() if k in kind.analysis_keys}


# --- resources ---------------------------------------------------------------------------

def check_resources(study, cost, overrides=None, *, allow_long: bool = False) -> None:
    """Refuse studies that would not fit in memory, or run longer than LONG_RUN_S
    without ``allow_long`` (the CLI's --allow-long). ``cost`` is the kind's
    ``Analysis.estimate``."""
    if cost.memory_bytes > MEMORY_LIMIT_BYTES:
        key, value = _key_and_value(study, cost.memory_key, overrides)
        raise reject(study.path, key, value,
                     f"a run that needs at most {MEMORY_LIMIT_BYTES / 2**30:g} GiB; this one "
                     f"needs about {cost.memory_bytes / 2**30:.3g} GiB ({cost.memory_what})")
    seconds = cost.evaluations / ROWS_PER_S
    if seconds > LONG_RUN_S and not allow_long:
        key, value = _key_and_value(study, cost.time_key, overrides)
        raise reject(study.path, key, value,
                     f"a run estimated under {LONG_RUN_S / 60:g} min, or pass --allow-long; "
                     f"this one would take about {_duration(seconds)} here "
                     f"({cost.evaluations:.3g} model evaluations at about "
                     f"{ROWS_PER_S:.0e}/s)")


def _key_and_value(study, key: str, overrides) -> tuple[str, Any]:
    """How an error names the key that sets a cost, and its value."""
    section, _, name = key.partition(".")
    if section == "analysis":
        return analysis_key(name, overrides), study.analysis.get(name)
    return key, getattr(study.config, name, None)


def _duration(seconds: float) -> str:
    if seconds < 3600:
        return f"{seconds / 60:.0f} min"
    if seconds < 86400 * 2:
        return f"{seconds / 3600:.1f} h"
    if seconds < 86400 * 730:
        return f"{seconds / 86400:.0f} days"
    return f"{seconds / (86400 * 365):.0f} years"
