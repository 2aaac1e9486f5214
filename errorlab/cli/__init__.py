"""The ``errorlab`` command line.

Bad input (a study file, a key, a value, a flag, an output folder) is reported as one
line on stderr with exit status 2 and no traceback; nothing is written and nothing is
deleted. Validation errors are caught by their own types (``InputError``,
``GeometryError``); anything else is a bug and shows its traceback. SIGTERM cleans up
like Ctrl-C. float64 is switched on here.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path

from .. import enable_x64
from ..errors import GeometryError, InputError
from ..schema import parse_decimal, shown_text


def cmd_sources(args) -> int:
    from ..sources import REGISTRY, range_text

    if args.json:
        print(json.dumps([{"name": s.name, "unit": s.unit, "side": s.side,
                           "seed_error": s.seed_error, "meaning": s.meaning,
                           "default": s.default.describe(), "origin": s.origin,
                           "why": s.default_why, "scope": s.scope,
                           "allowed": range_text(s.name)}
                          for s in REGISTRY.values()], indent=2))
        return 0
    w = max(len(n) for n in REGISTRY)
    print(f"{'name':<{w}}  unit  side    seed  scope    default distribution            "
          "meaning [origin of the default; allowed values]")
    for s in REGISTRY.values():
        print(f"{s.name:<{w}}  {s.unit:<4}  {s.side:<6}  ({s.seed_error})   {s.scope:<7}  "
              f"{s.default.describe():<30}  {s.meaning} [{s.default_why}; allowed: "
              f"{range_text(s.name)}]")
    return 0


def cmd_paper(args) -> int:
    from ..seed.paper import calibration_note, format_table, paper_rows

    rows = paper_rows()
    if args.json:
        print(json.dumps([{k: r[k] for k in ("quantity", "seed", "errorlab", "unit")}
                          for r in rows], indent=2))
    else:
        print(format_table(rows))
        print()
        print(calibration_note())
    return 0


def cmd_run(args) -> int:
    from ..cache import enable_compilation_cache
    from ..results import check_out
    from ..runner import run_study
    from ..study import load_study

    prune_days = _housekeeping_days(enable_compilation_cache(not args.no_cache))
    study = load_study(args.study, overrides={"samples": args.samples, "seed": args.seed},
                       allow_long=args.allow_long)
    out_text = args.out if args.out is not None else str(Path("out") / study.name)
    # before any work; Path("") would mean "."
    check_out(out_text, None if args.out is not None else
              f"the default output folder {out_text} (no --out given)")
    out = Path(out_text)
    for note in study.notes:
        print(f"errorlab: note: {note}", file=sys.stderr)
    cmd = "errorlab run " + " ".join(sys.argv[2:]) if len(sys.argv) > 1 else None
    progress = not args.quiet and sys.stderr.isatty()
    from ..report import saving

    # The figure-writing workers start now and import matplotlib while the study runs.
    timings = {"start-up and checks": time.perf_counter() - _STARTED[0]}
    with _cluster(args, study, progress), saving.parallel() as workers:
        done = run_study(study, out, progress=progress, command=cmd, timings=timings,
                         release_programs=True)
    print(f"wrote {out}/ (summary.json, tables, report) for study '{study.name}' "
          f"[{study.kind}]")
    for line in study.analysis_kind.lines(study, done.result):
        print(line)
    if args.timings:
        timings["total"] = time.perf_counter() - _STARTED[0]
        from ..heap import peak_rss_mb

        print("errorlab: timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in timings.items())
              + " (wall time from the start of the command; Python's own start-up is "
              f"not included); peak memory {peak_rss_mb():.0f} MB (this process's; "
              f"{_workers_peaks(workers)})", file=sys.stderr)
    _housekeeping(prune_days)
    return 0


def _housekeeping_days(cache_folder) -> float | None:
    """The cache's automatic housekeeping age (checked before any work), or None."""
    from ..cache import prune_days_setting

    return prune_days_setting() if cache_folder is not None else None


def _housekeeping(days: float | None) -> None:
    """After a command that used the cache: remove what no run used for ``days`` days,
    at most once a day (``errorlab.cache.prune_now_and_then``), and say what went."""
    from ..cache import PRUNE_ENV, prune_now_and_then
    from .cachefolder import days_text, files_text, size_text

    done = prune_now_and_then(days)
    if done is not None and (done.removed_files or done.failed):
        print(f"errorlab: note: compilation cache: removed {files_text(done.removed_files)} "
              f"({size_text(done.removed_bytes)}) that no run used for {days_text(days)}"
              + (f"; {len(done.failed)} could not be removed" if done.failed else "")
              + f" ('errorlab cache' shows it; ${PRUNE_ENV} sets the age, 0: never)",
              file=sys.stderr)


@contextlib.contextmanager
def _cluster(args, study, progress: bool):
    """The Dask cluster of ``--scheduler``/``--workers`` for the run, or nothing."""
    if args.scheduler is None and args.workers is None:
        yield None
        return
    if args.scheduler is not None and args.workers is not None:
        raise InputError("--scheduler and --workers are both given (allowed: one: an existing "
                         "cluster's address, or the number of local workers to start)")
    if study.analysis.get("keep_samples"):
        raise InputError(f"{study.path}: analysis.keep_samples = true is not allowed with "
                         "--scheduler/--workers (the samples stay on the workers; run it "
                         "locally)")
    from ..propagate.executor import DaskExecutor, connect, using

    client = connect(args.scheduler, args.workers)
    try:
        with using(DaskExecutor(client, progress)):
            yield client
    finally:
        client.close()
        if args.workers is not None and client.cluster is not None:
            client.cluster.close()


def cmd_reports(args) -> int:
    """Run every shipped study into reports/NAME (the reports kept in the repository)."""
    from ..cache import enable_compilation_cache
    from ..results import check_container, check_out
    from ..runner import run_study
    from ..study import load_study

    if not args.studies.strip():  # Path("") is the current folder: not what was meant
        raise InputError(f"--studies {args.studies!r}: empty (allowed: a folder of study "
                         "files, *.toml)")
    folder = Path(args.studies)
    try:
        found = folder.is_dir()
        paths = sorted(folder.glob("*.toml")) if found else []
    except OSError as exc:
        raise InputError(f"--studies {shown_text(args.studies)}: cannot be read "
                         f"({exc.strerror})") from None
    if not found:
        raise InputError(f"--studies {shown_text(args.studies)}: no such folder (allowed: a "
                         "folder of study files, *.toml)")
    if not paths:
        raise InputError(f"{shown_text(args.studies)}: no study files (*.toml) found")
    check_container(args.out)
    prune_days = _housekeeping_days(enable_compilation_cache(not args.no_cache))
    # Validate every study and every output folder before writing any.
    studies = [load_study(p, allow_long=args.allow_long) for p in paths]
    by_name: dict[str, str] = {}
    for st in studies:
        if st.name in by_name:
            raise InputError(f"{st.path}: study.name = {st.name!r} is also the name of "
                             f"{by_name[st.name]} (allowed: one study per name; both would "
                             f"write {Path(args.out) / st.name})")
        by_name[st.name] = st.path
    outs = [Path(args.out) / st.name for st in studies]
    for st, out in zip(studies, outs, strict=True):
        check_out(out, f"--out {shown_text(args.out)} (for study {st.name}: {out})")
    from ..report import saving

    with saving.parallel():  # one set of figure-writing workers for all the studies
        for st, out in zip(studies, outs, strict=True):
            run_study(st, out, progress=False,
                      command=f"errorlab run {st.path} --out {out}")
            print(f"wrote {out}/")
    _housekeeping(prune_days)
    return 0


# the bench's options that one of its two modes does not use: refused there rather
# than ignored (the throughput bench, or --sobol)
_THROUGHPUT_ONLY = (("samples", "--samples"), ("chunk_size", "--chunk-size"),
                    ("loop_samples", "--loop-samples"), ("no_image", "--no-image"),
                    ("no_study", "--no-study"))
_SOBOL_ONLY = (("sobol_n", "--sobol-n"), ("sobol_bootstrap", "--sobol-bootstrap"),
               ("sobol_baseline", "--sobol-baseline"))


def _check_bench_options(args) -> None:
    given = [flag for name, flag in (_THROUGHPUT_ONLY if args.sobol else _SOBOL_ONLY)
             if getattr(args, name) not in (None, False)]
    if given and args.sobol:
        raise InputError(f"bench --sobol: {given[0]} is not used by the Sobol' bench "
                         "(allowed with --sobol: --sobol-n, --sobol-bootstrap, "
                         "--sobol-baseline, --no-cache, --json)")
    if given:
        raise InputError(f"bench: {given[0]} is used by the Sobol' bench only (allowed: "
                         f"add --sobol, or leave {given[0]} out)")


def cmd_bench(args) -> int:
    from ..cache import enable_compilation_cache

    _check_bench_options(args)
    enable_compilation_cache(not args.no_cache)
    if args.sobol:
        from ..bench.sobol import format_sobol_bench, run_sobol_bench

        # the options given; run_sobol_bench's own defaults for the others
        given = {"n": args.sobol_n, "n_bootstrap": args.sobol_bootstrap,
                 "baseline": args.sobol_baseline}
        res = run_sobol_bench(**{k: v for k, v in given.items() if v is not None})
        print(json.dumps(res, indent=2) if args.json else format_sobol_bench(res))
        return 0 if res["ok"] else 1

    from ..bench.throughput import format_bench, run_bench

    # the options given, each within its range; run_bench's own defaults for the others
    given = {}
    for flag, name, value, low, high in (
            ("--samples", "samples", args.samples, 16384, 4 * 10**9),
            ("--chunk-size", "chunk", args.chunk_size, 1024, 5 * 10**7),
            ("--loop-samples", "loop_samples", args.loop_samples, 1, 10**6)):
        if value is not None:
            check_count(flag, value, low, high)
            given[name] = value
    res = run_bench(**given, image=not args.no_image, study=not args.no_study)
    print(json.dumps(res, indent=2) if args.json else format_bench(res))
    return 0


def check_count(flag: str, value: int, low: int, high: int) -> None:
    """``InputError`` unless ``low <= value <= high`` (an integer option such as
    ``--samples``; the message names the flag, the value and the allowed range)."""
    if not low <= value <= high:
        raise InputError(f"{flag} = {value} is not allowed (allowed: an integer in "
                         f"[{low}, {high:.0e}])")


_INTEGER = re.compile(r"[+-]?[0-9]{1,30}")  # ASCII: int() takes any script's digits


def integer(text: str) -> int:
    """An argparse type: a decimal integer in ASCII digits, one sign at most (int() would
    take any script's digits, '٢٠٤٨' among them) and at most 30 digits (int() refuses
    over 4300, in a message that repeats them all)."""
    s = text.strip()
    if not _INTEGER.fullmatch(s):
        raise argparse.ArgumentTypeError(f"invalid integer: {shown_text(text, 40)!r} "
                                         "(allowed: an integer in decimal digits)")
    return int(s)


def decimal(text: str) -> float:
    """An argparse type: a finite number in ASCII decimals (``schema.parse_decimal``)."""
    value = parse_decimal(text)
    if value is None:
        raise argparse.ArgumentTypeError(f"invalid number: {shown_text(text, 40)!r} "
                                         "(allowed: a finite decimal number, as in 45 or 7.5)")
    return value


def positive(text: str) -> int:
    """An argparse type: an integer >= 1 (ASCII digits)."""
    n = integer(text)
    if not 1 <= n <= 1024:
        raise argparse.ArgumentTypeError(f"invalid count: {shown_text(text)!r} (allowed: 1 to "
                                         "1024)")
    return n


_NEGATIVE_NUMBER = re.compile(r"^-\.?\d|^-(inf|infinity|nan)(,|$)", re.IGNORECASE)


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors on one line (exit status 2), like every other, and
    no abbreviated flags (``--sample 5`` is not silently ``--samples 5``)."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        # A value that reads as a negative number is a value, not a flag, so that its
        # type check names it: argparse's own pattern (before Python 3.13) knows only -5
        # and -.5, and took ``--prune -inf``, ``--seed -1e3`` or ``--target -1,2`` for a
        # flag ("expected one argument"). No errorlab flag looks like a number.
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="errorlab", description=(
        "Monte Carlo and autodiff error analysis of a pre-surgical planner for "
        "robot-assisted vitreoretinal surgery."))
    from .. import __version__

    p.add_argument("--version", action="version", version=f"errorlab {__version__}")
    sub = p.add_subparsers(dest="command", required=True)

    compiles = _Parser(add_help=False)
    compiles.add_argument("--no-cache", action="store_true",
                          help="do not use the persistent compilation cache (errorlab.cache)")

    s = sub.add_parser("run", help="validate and run a study file", parents=[compiles])
    s.add_argument("study", help="study TOML file")
    s.add_argument("--out", help="output folder (default: out/STUDY_NAME)")
    s.add_argument("--samples", type=integer, help="override analysis.samples")
    s.add_argument("--seed", type=integer, help="override analysis.seed")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.add_argument("--timings", action="store_true",
                   help="print where the run's wall time went (start-up, computation, "
                        "report), the command's peak memory and its figure workers' to "
                        "stderr")
    s.add_argument("--allow-long", action="store_true",
                   help="run a study estimated to take more than 30 minutes")
    s.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the chunks on the Dask cluster at ADDRESS (tcp://HOST:PORT)")
    s.add_argument("--workers", type=positive, metavar="N",
                   help="run the chunks on a Dask LocalCluster of N worker processes")
    s.set_defaults(func=cmd_run)

    s = sub.add_parser("reports", help="regenerate reports/ from every shipped study",
                       parents=[compiles])
    s.add_argument("--studies", default="studies", help="folder of study files")
    s.add_argument("--out", default="reports", help="where the reports go")
    s.add_argument("--allow-long", action="store_true",
                   help="run studies estimated to take more than 30 minutes")
    s.set_defaults(func=cmd_reports)

    s = sub.add_parser("sources", help="list the error sources")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_sources)

    s = sub.add_parser("paper", help="the seed's computable figures vs errorlab")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_paper)

    s = sub.add_parser("bench", help="throughput of the full workflow (float64; CPU, or "
                                     "a GPU where jax[cuda] is installed)",
                       parents=[compiles])
    s.add_argument("--samples", type=integer, default=None,
                   help="samples timed (default 2 000 000 on CPUs, 2^28 on an accelerator)")
    s.add_argument("--chunk-size", type=integer, default=None,
                   help="rows per compiled call, rounded up to whole 1024-sample blocks per "
                        "device (default 16384 on CPUs, 2^22 on an accelerator)")
    s.add_argument("--loop-samples", type=integer, default=None,
                   help="samples for the per-sample NumPy loop reference (default 2000)")
    s.add_argument("--no-image", action="store_true", help="skip the image benchmark")
    s.add_argument("--no-study", action="store_true",
                   help="skip timing errorlab run studies/paper_validation.toml (cold and "
                        "warm compilation cache, in fresh processes)")
    s.add_argument("--sobol", action="store_true",
                   help="instead: Sobol' analysis of Ishigami (design + model + estimator + "
                        "bootstrap) beside SALib, or beside the previous NumPy estimator "
                        "without SALib; each in a fresh process; exit 1 if an estimate "
                        "misses the analytic indices")
    s.add_argument("--sobol-n", type=integer, default=None,
                   help="base points N, a power of two (default 2^20)")
    s.add_argument("--sobol-bootstrap", type=integer, default=None,
                   help="bootstrap resamples (default 100)")
    s.add_argument("--sobol-baseline", default=None,
                   choices=("auto", "salib", "reference", "all"),
                   help="what errorlab is timed beside (default auto: SALib if installed, else "
                        "the previous estimator; all: both)")
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=cmd_bench)

    from . import cachefolder, characterise, check, new
    from . import locate as image_cli

    cachefolder.add_parser(sub)
    image_cli.add_parser(sub)
    characterise.add_parser(sub)
    check.add_parser(sub)
    new.add_parser(sub)
    return p


def _on_signal(signum, frame):
    """SIGTERM or SIGINT: put back whatever is being written, say so, and exit at once
    (128 + the signal's number). Raising an exception from here instead would not always
    reach the clean-up: it can land in a callback of XLA's, which swallows it."""
    # Once: `timeout` sends its SIGTERM to the command and then to its process group, so
    # a second one arrives while this one runs (and re-entered it, inside an import).
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from ..report.saving import terminate_all
    from ..results import abort_writes

    terminate_all()  # first: no figure-writing worker may write into what is removed
    abort_writes()
    _release_semaphores()
    what = "terminated" if signum == signal.SIGTERM else "interrupted"
    print(f"errorlab: {what}; nothing written", file=sys.stderr)
    sys.stderr.flush()
    os._exit(128 + signum)


def _release_semaphores() -> None:
    """Run what an interpreter's exit runs first (``multiprocessing.util._exit_function``):
    multiprocessing's finalizers of priority 0 and more, among them each of the figure
    pool's semaphores', which unlinks it and tells the resource tracker. ``os._exit``
    skips them, and the tracker then printed "There appear to be 6 leaked semaphore
    objects to clean up at shutdown" after errorlab's one line (it unlinked them itself).
    Not while other child processes live (a ``--workers`` LocalCluster's): one still
    starting opens its semaphores by name, and unlinked they failed its start with a
    traceback; the tracker's warning is then left. The function is private to
    multiprocessing (there since Python 2.6); without it the warning would come back,
    nothing worse."""
    import multiprocessing.util

    run_finalizers = getattr(multiprocessing.util, "_run_finalizers", None)
    if run_finalizers is not None and not multiprocessing.active_children():
        run_finalizers(0)


_STARTED = [time.perf_counter()]  # when the command began (set again by main)


def main(argv=None, *, early_workers: bool = False) -> int:
    """The command line (``argv``: its arguments). ``early_workers``: start the
    figure-writing workers before JAX is imported (``report.saving.start_early``), as the
    ``errorlab`` command does; a call from Python (the tests) starts them only once the
    study is checked, so that a refused study costs no process start."""
    from ..devices import configure_xla, emitter_flag_in_effect, jaxlib_note

    _STARTED[0] = time.perf_counter()
    # First of all, so that an interrupt during the start-up is handled too.
    main_thread = threading.current_thread() is threading.main_thread()
    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGTERM, signal.SIGINT)} \
        if main_thread else {}
    try:
        if configure_xla() and not emitter_flag_in_effect():
            print(f"errorlab: note: {jaxlib_note()}", file=sys.stderr)
        args = build_parser().parse_args(argv)
        if early_workers and args.func in (cmd_run, cmd_reports):
            from ..report.saving import start_early

            start_early()
        enable_x64()
        return args.func(args)
    except (InputError, GeometryError) as exc:
        print(f"errorlab: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # raised by code, not by Ctrl-C (handled by _on_signal)
        print("errorlab: interrupted; nothing written", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into head & co.
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    finally:
        if early_workers:
            from ..report.saving import end_early

            end_early()  # unused: the command ended before its report
        for s, handler in previous.items():
            signal.signal(s, handler)


def _workers_peaks(workers) -> str:
    """The figure workers' own peak memory, as ``--timings`` prints it: each worker's,
    from its latest figure (``report.saving.Workers.peaks``)."""
    if workers is None:
        return "no figure workers: every figure written here"
    if not workers.peaks:
        return "the figure workers wrote no figure"
    peaks = ", ".join(f"{mb:.0f}" for _, mb in sorted(workers.peaks.items()))
    return f"figure workers' {peaks} MB"


def entry(argv=None) -> None:  # pragma: no cover - the console script
    """``errorlab`` on the command line (``argv``: the arguments, default sys.argv[1:]).

    Once the command has returned (every file written and closed, worker processes and
    clusters ended) the process ends at once, without the interpreter's teardown: that
    teardown (XLA's client and thread pools, every module's objects) takes about a second
    of a study's wall time and writes nothing. After an interrupt (Ctrl-C, SIGTERM) ending
    at once also matters for safety: XLA's threads may still be busy, and a normal
    shutdown under them can crash."""
    from ..heap import limit_arenas

    limit_arenas()  # before any thread starts: a cold run's peak memory (errorlab.heap)
    code = main(argv, early_workers=True)
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (BrokenPipeError, OSError):  # output piped into head & co.
            pass
    os._exit(code)
