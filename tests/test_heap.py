"""Peak memory as errorlab reports it (``errorlab.heap.peak_rss_mb``): a process's own."""

import platform
import resource
import subprocess
import sys

import numpy as np
import pytest

from errorlab.heap import peak_rss_mb

CHILD = "from errorlab.heap import peak_rss_mb; print(peak_rss_mb())"


def test_the_peak_grows_with_what_the_process_touches():
    code = ("import numpy as np; from errorlab.heap import peak_rss_mb; a = peak_rss_mb(); "
            "b = np.ones(200 * 2**20 // 8); print(a, peak_rss_mb(), b[-1])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    before, after = float(out[0]), float(out[1])
    assert 5 < before < after and after - before == pytest.approx(200, abs=20)


@pytest.mark.skipif(platform.system() != "Linux", reason="VmHWM is Linux's /proc")
def test_a_child_started_by_a_large_process_reports_its_own_peak():
    """A child shares its parent's pages until it runs its own program; getrusage's
    ru_maxrss keeps that peak (the bench's study runs were reported at the bench
    process's size), the kernel's VmHWM of the child's own address space does not."""
    held = np.ones(800 * 2**20 // 8)  # 800 MB resident in this process
    held[::512] = 2.0
    parent_mb = peak_rss_mb()
    assert parent_mb > 800
    child = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True,
                           check=True)
    own_mb = float(child.stdout)
    children_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    assert 5 < own_mb < 400  # an interpreter and numpy, not this process's 800 MB
    assert children_mb > 800  # what ru_maxrss would have said
    assert held[512] == 2.0


# Eight threads allocate at once; glibc's malloc_info then lists the arenas (<heap nr=...>).
ARENAS_CHILD = """
import ctypes, re, sys, tempfile, threading
from errorlab.heap import limit_arenas
limited = limit_arenas(2) if sys.argv[1] == "limit" else None
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype = ctypes.c_void_p
libc.fopen.restype = ctypes.c_void_p
barrier = threading.Barrier(8)
def work():
    barrier.wait()
    blocks = [libc.malloc(4096) for _ in range(2000)]
    barrier.wait()
    for b in blocks:
        libc.free(ctypes.c_void_p(b))
threads = [threading.Thread(target=work) for _ in range(8)]
for t in threads: t.start()
for t in threads: t.join()
with tempfile.NamedTemporaryFile(suffix=".xml") as f:
    fp = libc.fopen(f.name.encode(), b"w")
    libc.malloc_info(0, ctypes.c_void_p(fp))
    libc.fclose(ctypes.c_void_p(fp))
    print(limited, len(re.findall(r"<heap nr=", open(f.name).read())))
"""


def _arenas(mode: str, **env) -> tuple[str, int]:
    import os

    environ = {k: v for k, v in os.environ.items() if k != "MALLOC_ARENA_MAX"} | env
    out = subprocess.run([sys.executable, "-c", ARENAS_CHILD, mode], capture_output=True,
                         text=True, check=True, env=environ).stdout.split()
    return out[0], int(out[1])


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's allocator")
def test_the_arena_limit_bounds_the_allocator_s_arenas():
    """``limit_arenas`` (the command line's first step): threads allocating at once share
    at most that many arenas; without it glibc gives them one each (up to 8 per core)."""
    _, free = _arenas("free")
    limited, arenas = _arenas("limit")
    assert limited == "True" and arenas == 2
    assert free > 2


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's allocator")
def test_the_user_s_own_arena_setting_wins():
    # MALLOC_ARENA_MAX is glibc's own: limit_arenas leaves it, and says so
    limited, arenas = _arenas("limit", MALLOC_ARENA_MAX="3")
    assert limited == "False" and arenas == 3


class _Cycle:
    """An object in a reference cycle: only the garbage collector frees it."""

    def __init__(self):
        self.me = self


def test_settled_objects_are_skipped_by_the_collector_and_handed_back_after():
    """Inside ``objects_settled``, what existed before it (and before each ``settle()``)
    is frozen: a cycle of it that becomes garbage is not collected until the block ends,
    while objects made since are collected as usual; afterwards nothing stays frozen."""
    import gc
    import weakref

    from errorlab import heap

    assert gc.get_freeze_count() == 0
    old = _Cycle()
    old_ref = weakref.ref(old)
    with heap.objects_settled():
        frozen = gc.get_freeze_count()
        assert frozen > 0
        new = _Cycle()
        new_ref = weakref.ref(new)
        del old, new
        gc.collect()
        assert old_ref() is not None  # frozen: the collector skips it
        assert new_ref() is None  # made inside the block: collected
        kept = [_Cycle() for _ in range(100)]
        kept_ref = weakref.ref(kept[0])
        heap.settle()
        assert gc.get_freeze_count() > frozen + 50  # (some frozen ones freed meanwhile)
        del kept
        gc.collect()
        assert kept_ref() is not None  # settled: skipped too
    assert gc.get_freeze_count() == 0
    gc.collect()
    assert old_ref() is None and kept_ref() is None  # handed back, and collected


def test_inside_a_settled_block_the_collector_waits_for_more_new_objects():
    import gc

    from errorlab import heap

    before = gc.get_threshold()
    with heap.objects_settled():
        assert gc.get_threshold() == (max(before[0], heap.YOUNG_OBJECTS), *before[1:])
        with heap.objects_settled():  # an inner block: nothing more
            pass
        assert gc.get_threshold()[0] == max(before[0], heap.YOUNG_OBJECTS)
    assert gc.get_threshold() == before
    with heap.objects_settled(enabled=False):
        assert gc.get_threshold() == before
    heap.settle()  # outside a block: nothing
    assert gc.get_freeze_count() == 0


def test_a_caller_s_own_frozen_objects_are_left_as_they_are():
    """A block opened where objects are frozen already (the caller's ``gc.freeze``),
    or inside another block, or not enabled, changes nothing: at its end ``gc.unfreeze``
    would thaw the caller's objects too."""
    import gc

    from errorlab import heap

    with heap.objects_settled(enabled=False):
        heap.settle()
        assert gc.get_freeze_count() == 0
    gc.freeze()
    try:
        theirs = gc.get_freeze_count()
        extra = [[] for _ in range(100)]
        with heap.objects_settled():
            heap.settle()
            assert gc.get_freeze_count() < theirs + 50  # extra not frozen by errorlab
        assert gc.get_freeze_count() > theirs // 2  # the caller's still frozen
        del extra
    finally:
        gc.unfreeze()
    with heap.objects_settled():
        outer = gc.get_freeze_count()
        with heap.objects_settled():
            pass
        assert gc.get_freeze_count() > outer // 2  # the inner block thawed nothing
    assert gc.get_freeze_count() == 0
