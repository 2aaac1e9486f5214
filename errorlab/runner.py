"""Run a validated study and write its result folder. The runner knows no study kind by
name: it asks the kind (``study.analysis_kind``, an ``analyses.Analysis``) to run,
summarise, tabulate and report, and writes what it returns.

Results are written by ``errorlab.results``: checked before any work, written into a
temporary folder that replaces ``out`` only once everything is written, and never over a
folder that errorlab did not write. Typed results become JSON once, here
(``results.jsonable``).

``summary.json`` (schema version 2; docs in the README, "Study files"):

* ``schema_version``, ``errorlab_version``, ``study`` {name, kind, file, description},
  ``analysis`` (the keys the kind reads, as run), ``sources`` {name: {unit, side, meaning,
  seed_error, distribution, sd_equivalent, cost}}, ``nominal_plan`` {alpha_deg, ...,
  targets [...]};
* the kind's blocks: ``outputs`` {output: {unit, meaning, mean, sd, sem, min, max,
  quantiles, p_within, per_target, linear, sensitivities}} and ``flags`` (montecarlo,
  tolerance; linear: outputs only), ``comparison(s)``, ``variants``, ``convergence``,
  ``sweep`` {fits, findings}, ``sobol`` {base_samples, model_runs, confidence, indices},
  ``tolerance`` {specs, headline, curves}, ``map`` {...};
* ``command``, ``report`` {figures, html, markdown}, ``files`` (every file errorlab wrote
  in the folder, relative paths).
"""

from __future__ import annotations

import importlib
import json
import sys
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple

from . import heap
from .analyses.common import Header, header
from .results import check_out, jsonable, listing, write_result
from .study import Study


class Computed(NamedTuple):
    """A study's computation: its header, its kind's typed result, the summary.json
    object (JSON values) and the CSV tables."""

    header: Header
    result: Any
    summary: dict
    tables: dict


def compute(study: Study, progress: bool = False) -> Computed:
    """Run the study's kind; nothing is written."""
    kind = study.analysis_kind
    result = kind.run(study, progress)
    blocks = {**header(study)._asdict(), **kind.summary(study, result)}
    return Computed(header(study), result, jsonable(blocks), kind.tables_of(study, result))


def run_study(study: Study, out: str | Path, *, progress: bool = False,
              command: str | None = None, timings: dict | None = None,
              release_programs: bool = False) -> Computed:
    """Run ``study`` and write summary.json, CSV tables, the study and the report.

    ``release_programs``: drop JAX's compiled programs between the computation and the
    report, so that the figures are drawn with their memory (about 300 MB) given back
    (``errorlab.heap``). It clears every compiled function of the process, the caller's
    own too, so only the command line sets it.

    ``out`` is checked before any work (``results.check_out``: errorlab replaces only its
    own result folders) and written atomically (``results.write_result``). The figures
    are written in this process unless the call is inside
    ``errorlab.report.saving.parallel()``, as the command line's runs are: its worker
    processes are spawned, so a script that opens it needs the usual
    ``if __name__ == "__main__":`` guard."""
    check_out(out)
    # matplotlib's and pandas' imports (about a second and 0.4 s) and a first figure
    # written (the backends, fonts and fontTools loaded: the first of the report's own
    # took 0.63 s against 0.34 s for the next) overlap the computation, which spends
    # most of its time in XLA with the GIL released. The report waits for the thread:
    # the warm-up sets matplotlib's global style while it writes. Inside
    # ``report.saving.parallel()`` (the command line's runs) worker processes write
    # figures too. Not in a run that compiles (its checks compiled a program): there
    # the computation uses both cores for XLA's compiler, and the warm-up's 77 MB
    # (pandas 30, the plotting stack 47) would be held through its peak, with every
    # program loaded; it then starts once the programs are dropped. paper_validation
    # from an empty cache: peak 509-541 MB against 577-598 MB (docs/performance.md).
    from . import traced

    warming = None
    if traced.programs_compiled() == 0:
        warming = threading.Thread(target=_import_tables_and_plotting, daemon=True)
        warming.start()
    started = time.perf_counter()
    # the imports' objects, and before the report matplotlib's, out of the garbage
    # collector's full passes (errorlab.heap)
    with heap.objects_settled():
        with heap.programs_releasable(release_programs):  # parts' programs (errorlab.heap)
            done = compute(study, progress=progress)
        if release_programs:  # the report needs none of the compiled model (errorlab.heap)
            heap.release_programs()
        computed = time.perf_counter()
        if warming is None:
            _import_tables_and_plotting()
        else:
            warming.join()
        heap.settle()
        done.summary["command"] = command or " ".join(["errorlab"] + sys.argv[1:])
        write_result(out, lambda tmp: _write(tmp, study, done))
    if timings is not None:  # wall seconds of each stage (``errorlab run --timings``)
        timings["computation"] = computed - started
        timings["report and files"] = time.perf_counter() - computed
    return done


def _import_tables_and_plotting() -> None:
    importlib.import_module("pandas")
    importlib.import_module("errorlab.report.saving").warm_up()


def _write(tmp: Path, study: Study, done: Computed) -> None:
    from .report import write_report

    (tmp / "study.toml").write_text(study.raw, encoding="utf-8")
    for name, df in done.tables.items():
        df.to_csv(tmp / f"{name}.csv", index=False)
    done.summary["report"] = write_report(tmp, study, done.header, done.result, done.tables,
                                          done.summary["command"])
    # What errorlab wrote: a later run replaces this folder only if it holds no more.
    done.summary["files"] = sorted(listing(tmp) + ["summary.json"])
    (tmp / "summary.json").write_text(json.dumps(done.summary, indent=2, allow_nan=False)
                                      + "\n", encoding="utf-8")
