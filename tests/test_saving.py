"""Figures written by worker processes (``errorlab.report.saving``): the same files as
written here, failures on the page instead of lost runs, no folder made by a worker."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import test_report as TR
from matplotlib.artist import Artist
from matplotlib.figure import Figure

from errorlab.errors import InputError
from errorlab.report import saving
from errorlab.report.html import FigureBlock, Para
from errorlab.report.page import Page

# The figure families with tick formatters (predictive, fundus, log axes) among them. The
# Monte Carlo report (five figures, each written twice: 9 s of the cold suite) is in the
# slow set, which .ci/run runs too.
REPORTS = (pytest.param(TR.test_montecarlo_report_with_comparison_convergence_and_variant,
                        marks=pytest.mark.slow),
           TR.test_map_report, TR.test_sobol_report)


@pytest.fixture(scope="module")
def workers():
    with saving.parallel(2) as w:
        yield w


def _files(folder):
    return {str(p.relative_to(folder)): p.read_bytes()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("report", REPORTS, ids=lambda f: f.__name__[5:])
def test_workers_write_the_files_this_process_writes(tmp_path, workers, report):
    with saving.parallel(0):
        report(tmp_path / "here")
    before = workers.written_here
    report(tmp_path / "workers")  # the reports' own checks run on both
    assert workers.written_here == before, "a figure did not pickle (written here)"
    here, there = _files(tmp_path / "here"), _files(tmp_path / "workers")
    assert sorted(here) == sorted(there)
    assert any(name.endswith(".pdf") for name in here)
    different = [name for name in here if here[name] != there[name]]
    assert not different


def test_workers_report_their_own_peak_memory(tmp_path, workers):
    """Each figure a worker writes comes back with the worker's own peak memory
    (``errorlab run --timings`` prints them): keyed by the workers' process ids, not this
    process's, and the size of a process that imported matplotlib, not of this one."""
    TR.test_sobol_report(tmp_path)
    assert workers.peaks and os.getpid() not in workers.peaks
    assert set(workers.peaks) <= {p.pid for p in workers._pool._pool}
    assert all(30 < mb < 1000 for mb in workers.peaks.values()), workers.peaks


@pytest.mark.skipif(not hasattr(os, "nice"), reason="POSIX niceness")
def test_workers_run_below_the_command_s_cpu_priority(workers):
    # The workers warm up while the study computes; at the command's own priority they
    # take CPU from its XLA threads.
    here = os.nice(0)
    there = workers._pool.apply(os.nice, (0,))
    assert there == min(19, here + saving.WORKER_NICENESS) > here or here == 19


def test_a_worker_keeps_the_collector_off_what_it_made_before_its_figures(workers):
    # Python's, matplotlib's and the warm-up's objects live as long as the worker: frozen
    # (errorlab.heap), so the collector's passes over each figure's objects skip them.
    import gc

    assert workers._pool.apply(gc.get_freeze_count) > 10_000


class _MarksItsTeardown:
    """Writes to a file when the interpreter tears it down (a module global at exit);
    it holds what it needs, as the interpreter's own names may be gone by then."""

    def __init__(self, path: str):
        self.fd, self.write = os.open(path, os.O_WRONLY | os.O_CREAT), os.write

    def __del__(self):
        self.write(self.fd, b"torn down")


def _keep_till_exit(path: str) -> int:
    global _KEPT
    _KEPT = _MarksItsTeardown(path)
    return os.getpid()


def test_a_worker_ends_without_the_interpreter_s_teardown(tmp_path):
    """Closing the pool waits for its workers to end; a worker skips tearing down
    matplotlib's modules (seconds of a report), so nothing of it is torn down."""
    here = tmp_path / "here"
    _MarksItsTeardown(str(here))  # the marker works (collected at once)
    assert here.read_text() == "torn down"
    with saving.parallel(1) as w:
        w._pool.apply(_keep_till_exit, (str(tmp_path / "worker"),))
    assert (tmp_path / "worker").read_text() == ""


def _bad_figure() -> Figure:
    fig = Figure()
    fig.add_subplot().set_title(r"$\frac{$")  # unparsable mathtext: fails when drawn
    return fig


def _good_figure() -> Figure:
    fig = Figure(figsize=(2, 1.5))
    fig.add_subplot().plot([0, 1], [1, 0])
    return fig


def test_a_figure_failing_in_a_worker_is_reported_and_the_rest_renumbered(tmp_path, workers,
                                                                          capsys):
    page = Page(tmp_path, "t", study="s")
    page.figure("bad", _bad_figure, "Bad.")
    page.figure("good", _good_figure, "Good.")
    page.finish_figures()
    assert len(page.warnings) == 1 and page.warnings[0].startswith("figure bad could not")
    assert "ValueError" in page.warnings[0]
    blocks = [b for b in page.doc.blocks if isinstance(b, (FigureBlock, Para))]
    assert isinstance(blocks[0], Para) and blocks[0].css == "warn"
    assert blocks[1].number == 1 and blocks[1].png == "figures/good.png"
    assert blocks[1].width_px > 0
    assert page.figures == ["figures/good.png", "figures/good.pdf"]
    assert not (tmp_path / "figures" / "bad.png").exists()
    assert "figure bad could not be drawn" in capsys.readouterr().err


def test_a_worker_never_makes_a_folder(tmp_path, workers):
    # What keeps a worker from re-creating a result folder removed after an interrupt.
    wait = saving.save(_good_figure(), tmp_path / "gone" / "fig")
    with pytest.raises(FileNotFoundError):
        wait()
    assert not (tmp_path / "gone").exists()


def test_without_workers_figures_are_written_at_once(tmp_path, workers):
    with saving.parallel(0):  # inside the workers' block: written here all the same
        wait = saving.save(_good_figure(), tmp_path / "fig")
        assert (tmp_path / "fig.png").is_file() and (tmp_path / "fig.pdf").is_file()
        wait()


@pytest.mark.parametrize("text", ["two", "-1", "1.5"])
def test_a_bad_process_count_is_refused_in_one_line(monkeypatch, text):
    monkeypatch.setenv(saving.ENV, text)
    with pytest.raises(InputError, match=rf"ERRORLAB_FIGURE_PROCESSES = '{text}'.*allowed"):
        saving.processes()


def test_process_count(monkeypatch):
    monkeypatch.setenv(saving.ENV, "0")
    assert saving.processes() == 0
    monkeypatch.delenv(saving.ENV)
    monkeypatch.setattr(saving.os, "cpu_count", lambda: 1)
    assert saving.processes() == 0
    monkeypatch.setattr(saving.os, "cpu_count", lambda: 2)
    assert saving.processes() == 1  # and this process writes figures too
    monkeypatch.setattr(saving.os, "cpu_count", lambda: 16)
    assert saving.processes() == saving.MAX_PROCESSES


class _EndsItsProcessWhenDrawn(Artist):
    """An artist whose drawing kills the process drawing it (a crashed worker)."""

    def draw(self, renderer):
        os._exit(3)


class _DrawnOnceReleased(Artist):
    """An artist that keeps the worker drawing it busy until a file exists."""

    def __init__(self, release):
        super().__init__()
        self.release = release

    def draw(self, renderer):
        import time

        for _ in range(200):  # at most 10 s
            if self.release.exists():
                return
            time.sleep(0.05)


def _while_one_worker_is_busy(folder, figures: list) -> None:
    """A page of its own pool's one worker, kept busy with a first, slow figure until
    this process has written the waiting ``figures`` ([(stem, build)]) itself."""
    import threading
    import time

    release = folder / "release"
    slow = _good_figure()
    slow.add_artist(_DrawnOnceReleased(release))
    # a pool of its own, not the module's two workers (parallel(0) leaves their block)
    with saving.parallel(0), saving.parallel(1) as one:
        def release_when_helped():
            for _ in range(200):
                if one.helped == len(figures):
                    break
                time.sleep(0.05)
            release.touch()

        page = Page(folder, "t")
        page.figure("slow", lambda: slow, "Slow.")
        for stem, build in figures:
            page.figure(stem, build, "A figure.")
        threading.Thread(target=release_when_helped, daemon=True).start()
        page.finish_figures()
        assert one.helped == len(figures) and not page.warnings


def test_while_the_report_waits_this_process_writes_the_waiting_figures(tmp_path):
    """One worker, busy with the first figure: the report, waiting for it, writes the
    three figures no worker has taken itself, the same bytes as written here alone."""
    _while_one_worker_is_busy(tmp_path / "shared", [(f"fig{i}", _good_figure)
                                                    for i in range(3)])
    with saving.parallel(0):
        alone = Page(tmp_path / "alone", "t")
        for i in range(3):
            alone.figure(f"fig{i}", _good_figure, "Good.")
        alone.finish_figures()
    for i in range(3):
        for suffix in (".png", ".pdf"):
            name = f"figures/fig{i}{suffix}"
            assert (tmp_path / "shared" / name).read_bytes() == \
                (tmp_path / "alone" / name).read_bytes()
    assert (tmp_path / "shared" / "figures" / "slow.png").is_file()


def test_a_worker_that_dies_is_reported_not_waited_for_forever(tmp_path, workers,
                                                                monkeypatch):
    monkeypatch.setattr(saving, "WAIT_S", 5)
    fig = _good_figure()
    fig.add_artist(_EndsItsProcessWhenDrawn())
    page = Page(tmp_path, "t")
    page.figure("dies", lambda: fig, "Dies.")
    page.figure("good", _good_figure, "Good.")  # the pool replaced the worker
    page.finish_figures()
    assert len(page.warnings) == 1 and "dies" in page.warnings[0]
    assert "wrote nothing in 5 s" in page.warnings[0]
    assert page.figures == ["figures/good.png", "figures/good.pdf"]


def test_a_report_that_fails_waits_for_its_figures_first(tmp_path, workers, monkeypatch):
    """A kind's report raising after a figure was sent: the figure is written (or has
    failed) before the error leaves write_report, so the runner removes a folder no
    worker writes into any more."""
    from errorlab.report import writer

    sent = []

    def report(page, study, result):
        page.figure("sent", _good_figure, "Sent.")
        sent.append(page._pending[0][1])
        raise RuntimeError("a bug in a kind's report")

    from errorlab.analyses import interface

    study = TR._study("linear")
    kind = interface.get("linear")
    monkeypatch.setitem(interface._KINDS, "linear", kind._replace(report=report,
                                                                   run_rows=lambda s, r: []))
    with pytest.raises(RuntimeError, match="a bug"):
        writer.write_report(tmp_path, study, TR._header(study), None, {})
    assert (tmp_path / "figures" / "sent.png").is_file()
    assert (tmp_path / "figures" / "sent.pdf").is_file()


def test_pdfs_embed_fonts_without_layout_tables_and_the_same_pages(tmp_path):
    """With ``pdffonts.lean_subsetting`` (how errorlab writes PDFs) a figure's PDF has the
    page content of matplotlib's own subsetting byte for byte, and its embedded font
    the same glyphs (outlines, advance widths, characters) without the layout tables."""
    import io
    import re
    import zlib

    import matplotlib as mpl
    from fontTools.ttLib import TTFont

    from errorlab.report.figures import pdffonts
    from errorlab.report.figures.style import STYLE, new_figure

    assert pdffonts.available()  # else errorlab's PDFs are matplotlib's own (no test)

    def pdf(lean):
        fig = new_figure(3.5, 2.0)
        ax = fig.add_subplot()
        ax.plot([0, 1], [0, -1])
        ax.set_xlabel("θ₂ error (deg) − AV Wa To ﬁ 10⁻³")
        ax.set_title("tip_error_mm <= 0.5 mm: P = 93.8 %")
        buf = io.BytesIO()
        with mpl.rc_context({**STYLE, "pdf.compression": 0}), \
                pdffonts.lean_subsetting(lean):
            fig.savefig(buf, format="pdf", metadata={"Creator": None, "Producer": None,
                                                     "CreationDate": None})
        streams = re.findall(rb"stream\r?\n(.*?)\r?\nendstream", buf.getvalue(), re.S)
        fonts = [TTFont(io.BytesIO(zlib.decompress(s) if s[:1] == b"x" else s))
                 for s in streams if s[:4] in (b"\x00\x01\x00\x00", b"true")
                 or s[:2] == b"x\x9c"]
        return [s for s in streams if b" Tj" in s or b"TJ" in s], fonts

    pages, fonts = pdf(True)
    own_pages, own_fonts = pdf(False)
    assert pages and pages == own_pages
    assert len(fonts) == len(own_fonts) >= 1
    for font, own in zip(fonts, own_fonts, strict=True):
        assert not set(pdffonts.LAYOUT_TABLES) & set(font.keys())
        assert set(pdffonts.LAYOUT_TABLES[:3]) <= set(own.keys())
        glyphs = font.getGlyphOrder()
        assert len(glyphs) > 10 and set(glyphs) <= set(own.getGlyphOrder())
        for name in glyphs:
            assert font["glyf"][name].getCoordinates(font["glyf"])[0] == \
                own["glyf"][name].getCoordinates(own["glyf"])[0]
            assert font["hmtx"][name] == own["hmtx"][name]
        assert font.getBestCmap().items() <= own.getBestCmap().items()


def test_a_figure_is_drawn_once_per_file_after_its_layout(tmp_path, monkeypatch):
    """``write_figure_files`` lays the figure out once, measures its tight box once, and
    draws it once per file: two draws, not four (savefig's "tight" lays out inside a draw
    that renders nothing), and one box, not two. The PDF's page is the PNG's box: its
    size in points is the PNG's in pixels, to the pixel's rounding (72 / 200 pt)."""
    import re

    import matplotlib as mpl
    from matplotlib.image import imread

    from errorlab.report.figures.style import DPI, new_figure, write_figure_files

    draws, boxes = [], []
    original = Figure.draw
    monkeypatch.setattr(Figure, "draw", lambda self, r: (draws.append(type(r).__name__),
                                                        original(self, r))[1])
    measure = Figure.get_tightbbox
    monkeypatch.setattr(Figure, "get_tightbbox",
                        lambda self, *a, **k: (boxes.append(1), measure(self, *a, **k))[1])
    fig = new_figure(3.5, 2.0)
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, -1])
    ax.set_xlabel("θ₂ error (deg)")
    ax.set_title("a title wider than the axes, in 7.5 pt")
    with mpl.rc_context({"figure.constrained_layout.use": True}):  # a user's rc
        png, pdf = write_figure_files(fig, tmp_path / "f")
    assert draws == ["RendererAgg", "MixedModeRenderer"]
    assert len(boxes) == 1
    height_px, width_px = imread(png).shape[:2]
    box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]+)\]",
                                       pdf.read_bytes()).group(1).split()]
    assert box[2] == pytest.approx(width_px / DPI * 72, abs=0.5 * 72 / DPI)
    assert box[3] == pytest.approx(height_px / DPI * 72, abs=0.5 * 72 / DPI)


def test_the_report_starts_once_the_figure_warm_up_has_ended(tmp_path, monkeypatch):
    """``run_study`` warms this process's figure writing up in a thread while the study
    computes; the warm-up sets matplotlib's global style while it writes, so the report
    waits for it, however short the computation."""
    import time

    from errorlab import runner

    ended = []

    def slow_warm_up():
        time.sleep(0.5)
        ended.append(True)

    seen = []
    monkeypatch.setattr(saving, "warm_up", slow_warm_up)
    monkeypatch.setattr(runner, "compute", lambda study, progress=False: runner.Computed(
        None, None, {}, {}))
    monkeypatch.setattr(runner, "write_result", lambda out, write: seen.append(list(ended)))
    runner.run_study(None, tmp_path / "a")
    assert seen == [[True]]


@pytest.mark.parametrize("compiled", [0, 1])
def test_the_figure_warm_up_overlaps_the_computation_unless_the_run_compiles(
        tmp_path, monkeypatch, compiled):
    """Where nothing was compiled before the computation (a warm cache) the warm-up runs
    in a thread during it; where the study's checks compiled a program (a cold cache),
    after it, on the calling thread, so that its imports are not held through the
    computation's peak memory."""
    import threading

    from errorlab import runner, traced

    events = []
    warmed = threading.Event()

    def warm_up():
        events.append(("warm", threading.current_thread() is threading.main_thread()))
        warmed.set()

    def compute(study, progress=False):
        events.append(("compute", warmed.wait(10.0 if not compiled else 0.3)))
        events.append(("computed", None))
        return runner.Computed(None, None, {}, {})

    monkeypatch.setattr(saving, "warm_up", warm_up)
    monkeypatch.setattr(traced, "_COMPILES", [compiled])
    monkeypatch.setattr(runner, "compute", compute)
    monkeypatch.setattr(runner, "write_result", lambda out, write: events.append(("report",
                                                                                   None)))
    runner.run_study(None, tmp_path / "a")
    if compiled:
        assert events == [("compute", False), ("computed", None), ("warm", True),
                          ("report", None)]
    else:
        assert events == [("warm", False), ("compute", True), ("computed", None),
                          ("report", None)]


def _figure_with_texts(n: int) -> Figure:
    fig = _good_figure()
    for i in range(n):
        fig.axes[0].text(0.5, 0.1 * i, f"label {i}")
    return fig


def test_a_figure_s_cost_counts_the_texts_it_draws_and_its_other_artists():
    bare = _good_figure()
    labelled = _figure_with_texts(2)
    labelled.axes[0].set_title("a title")  # an empty text so far: one text more
    hidden = _figure_with_texts(0)
    hidden.axes[0].text(0, 0, "hidden").set_visible(False)
    hidden.axes[0].text(0, 0, "")
    lines = _figure_with_texts(0)
    lines.axes[0].plot([0, 1], [0, 1])
    assert len(labelled.findobj()) == len(bare.findobj()) + 2
    assert saving._cost(labelled) - saving._cost(bare) == pytest.approx(
        3 * saving.MS_PER_TEXT - saving.MS_PER_ARTIST)
    assert saving._cost(hidden) - saving._cost(bare) == pytest.approx(2 * saving.MS_PER_ARTIST)
    assert saving._cost(lines) - saving._cost(bare) == pytest.approx(saving.MS_PER_ARTIST)


def test_the_costliest_waiting_figure_is_written_first(tmp_path, monkeypatch):
    """The figure written last keeps one process busy while the other has nothing left,
    so the costliest waiting figure goes first: here, the worker busy with the first
    figure, the report writes the four waiting ones in the order of their texts (the
    first saved of equals first), not as they were saved nor the latest first."""
    written = []
    original = saving._write_here
    monkeypatch.setattr(saving, "_write_here", lambda fig, stem, pad: (
        written.append(stem.name), original(fig, stem, pad))[1])
    assert saving._costliest([saving._Job(None, tmp_path, 0, b"", cost)
                              for cost in (1, 5, 5, 3)]).cost == 5
    _while_one_worker_is_busy(tmp_path, [
        (stem, lambda texts=texts: _figure_with_texts(texts))
        for stem, texts in (("one", 1), ("five", 5), ("three", 3), ("five_later", 5))])
    assert written == ["five", "five_later", "three", "one"]


def test_a_figure_done_while_the_pool_is_ended_neither_raises_nor_blocks(monkeypatch):
    """A worker's figure finishing while the pool is being ended (Ctrl-C, SIGTERM): the
    callback in the pool's result thread sends nothing, raises nothing (an error there
    ends that thread, and the pool could then not be ended), and does not wait for the
    lock that the interrupted thread may hold."""
    import threading

    workers = saving.Workers.__new__(saving.Workers)  # the state alone, no processes
    workers.n, workers._busy, workers._waiting, workers._jobs = 1, 1, [], []
    workers._lock, workers._closing = threading.Lock(), False

    class Ended:
        def apply_async(self, *args, **kwargs):
            raise ValueError("Pool not running")

    workers._pool = Ended()
    workers._waiting.append(saving._Job(_good_figure(), None, 0.03, b""))
    workers._done(None)  # the pool refuses the next figure: nothing raised
    assert len(workers._waiting) == 1  # still waiting: this process would write it
    workers._closing = True
    workers._lock.acquire()  # held by the interrupted thread
    done = threading.Thread(target=workers._done, args=(None,))
    done.start()
    done.join(timeout=5)
    assert not done.is_alive()
    workers._lock.release()


class _InterruptedWhenDrawn(Artist):
    def draw(self, renderer):
        raise KeyboardInterrupt


def test_an_interrupt_while_this_process_writes_a_figure_is_raised_not_read_as_done(
        tmp_path):
    fig = _good_figure()
    fig.add_artist(_InterruptedWhenDrawn())
    job = saving._Job(fig, tmp_path / "fig", 0.03, b"")
    with pytest.raises(KeyboardInterrupt):
        job.write_here()
    assert job.done() and isinstance(job.error, KeyboardInterrupt)  # its wait raises it


@pytest.fixture
def outside_any_block():
    """No ``parallel()`` block open (the module's ``workers`` fixture keeps one open)."""
    token = saving._CURRENT.set(None)
    yield
    saving._CURRENT.reset(token)


def test_workers_started_early_are_the_ones_the_block_uses(tmp_path, monkeypatch,
                                                           outside_any_block):
    monkeypatch.setenv(saving.ENV, "1")
    saving.start_early()
    try:
        early = saving._EARLY[-1]
        saving.start_early()  # once: a second call starts no second pool
        assert saving._EARLY == [early]
        with saving.parallel() as workers:
            assert workers is early and not saving._EARLY
            wait = saving.save(_good_figure(), tmp_path / "fig")
            wait()
        assert early not in saving._LIVE
        assert (tmp_path / "fig.png").is_file() and (tmp_path / "fig.pdf").is_file()
    finally:
        saving.end_early()


def test_workers_started_early_and_not_used_are_ended(monkeypatch):
    monkeypatch.setenv(saving.ENV, "1")
    saving.start_early()
    early = saving._EARLY[-1]
    pool_workers = list(early._pool._pool)
    saving.end_early()
    assert not saving._EARLY and early not in saving._LIVE
    for p in pool_workers:
        p.join(timeout=10)
        assert not p.is_alive()
    monkeypatch.setenv(saving.ENV, "0")
    saving.start_early()  # no workers to start
    assert not saving._EARLY


def test_a_block_of_another_size_ends_the_early_workers(monkeypatch, outside_any_block):
    monkeypatch.setenv(saving.ENV, "1")
    saving.start_early()
    early = saving._EARLY[-1]
    try:
        with saving.parallel(2) as workers:
            assert workers is not early and workers.n == 2
            assert not saving._EARLY and early not in saving._LIVE
    finally:
        saving.end_early()


def test_the_command_s_refusal_ends_its_early_workers(tmp_path, monkeypatch, capsys,
                                                       outside_any_block):
    from errorlab.cli import main

    monkeypatch.setenv(saving.ENV, "1")
    started = []
    real = saving.Workers
    monkeypatch.setattr(saving, "Workers", lambda n: started.append(real(n)) or started[-1])
    rc = main(["run", str(tmp_path / "missing.toml")], early_workers=True)
    assert rc == 2 and "missing.toml" in capsys.readouterr().err
    assert len(started) == 1  # started before the study was read, and ended
    assert not saving._EARLY and started[0] not in saving._LIVE
    for p in started[0]._pool._pool:
        p.join(timeout=10)
        assert not p.is_alive()


# A SIGTERM in a worker (the process group's, or Pool.terminate's). Each in a process of
# its own: the handler is the worker's, not pytest's.
_HANDLED_IN = """
import multiprocessing, os, signal, sys, threading, time
from errorlab.report import saving
signal.signal(signal.SIGTERM, saving._exit_on_sigterm)
threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM)).start()
"""


def _run_handled(body: str):
    return subprocess.run([sys.executable, "-c", _HANDLED_IN + body], capture_output=True,
                          text=True, timeout=60)


def test_a_sigterm_while_a_worker_waits_for_a_figure_releases_the_queue_s_lock():
    """Waiting for a job, a worker holds the task queue's lock: the SIGTERM unwinds the
    wait (SystemExit), which releases it, or the command's Pool.terminate() waits for it
    forever."""
    done = _run_handled("""
queue = multiprocessing.get_context("spawn").SimpleQueue()
try:
    queue.get()
except SystemExit as e:
    print(e.code, queue._rlock.acquire(block=False))
""")
    assert (done.returncode, done.stdout, done.stderr) == (0, "143 True\n", "")


def test_a_sigterm_anywhere_else_ends_the_worker_at_once():
    """Warming up or drawing, a worker holds none of the pool's locks and leaves at once:
    no Python code runs after the signal, so nothing can turn the exit into another
    error (a SystemExit raised inside matplotlib's C extension import became "ImportError:
    initialization failed" and a traceback in CI)."""
    done = _run_handled("""
try:
    time.sleep(30)
except BaseException as e:
    print("caught", repr(e))
print("went on")
""")
    assert (done.returncode, done.stdout, done.stderr) == (143, "", "")


_TERMINATED_WHILE_WARMING_UP = """
import multiprocessing, os, sys, time
from errorlab.report import saving
if __name__ == "__main__":
    spawn = multiprocessing.get_context("spawn")
    pool = spawn.Pool(1, initializer=saving._start_worker)
    pool.apply(os.getpid)  # the first builds matplotlib's font cache in MPLCONFIGDIR
    pool.terminate()
    pool = spawn.Pool(1, initializer=saving._start_worker)
    start = time.perf_counter()
    pool.apply(os.getpid)  # after the worker's whole start and warm-up
    took = time.perf_counter() - start
    pool.terminate()
    for fraction in [0.4 + 0.06 * k for k in range(11)]:
        pool = spawn.Pool(1, initializer=saving._start_worker)
        time.sleep(fraction * took)
        pool.terminate()
    print("ended")
"""


@pytest.mark.slow
def test_a_pool_ended_while_its_worker_warms_up_prints_nothing(tmp_path):
    """Pool.terminate() at eleven moments of a worker's start and warm-up (40-100 % of how
    long one took here): no traceback, nothing at all on stderr. Before the fix, fixed
    moments of 1.15-1.5 s gave tracebacks (ImportError, RuntimeError, AssertionError) in
    7 of 12 runs."""
    script = tmp_path / "terminate.py"
    script.write_text(_TERMINATED_WHILE_WARMING_UP)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300, env={**os.environ,
                                            "MPLCONFIGDIR": str(tmp_path / "mpl")})
    assert (done.returncode, done.stdout, done.stderr) == (0, "ended\n", "")
