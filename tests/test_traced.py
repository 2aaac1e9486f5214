"""errorlab.traced: a program loaded from disk computes what the jit computes, bit for bit;
its key separates what changes the program; a damaged file is traced again, with a
warning; inside another transformation the function is traced as usual."""

import dataclasses
import uuid
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from errorlab import traced
from errorlab.model.plan import PlannerConfig
from errorlab.model.workflow import make_scenario, simulate
from errorlab.propagate.problem import evaluate_scenario

TARGETS_DEG = [[160.0, 30.0], [145.0, 200.0]]


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setattr(traced, "_folder", lambda: tmp_path)
    return tmp_path


def _x(n=8, seed=0):
    return jnp.asarray(np.random.default_rng(seed).normal(0.0, 0.3, (n, 21)))


def _cheap(scenario, nominal_index, x):
    """The scenario's whole tree as input (its static fields in the key), a small program."""
    return x * scenario.layout.ring_radius_mm + nominal_index


def test_loaded_program_equals_jit_bit_for_bit(folder):
    scenario, x = make_scenario(TARGETS_DEG), _x()
    want = jax.jit(evaluate_scenario)(scenario, jnp.int32(0), x)
    exported = traced.cached(evaluate_scenario, "evaluate_test")
    first = exported(scenario, jnp.int32(0), x)  # traced and written
    assert len(list(folder.glob("evaluate_test-*.bin"))) == 1
    loaded = traced.cached(evaluate_scenario, "evaluate_test")  # a fresh process's view
    second = loaded(scenario, jnp.int32(0), x)  # read from the file
    for got in (first, second):
        assert type(got) is type(want)
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_output_tree_of_dataclasses_and_namedtuples_survives_the_file(folder):
    scenario = make_scenario(TARGETS_DEG)
    want = jax.jit(simulate)(scenario)
    traced.cached(simulate, "simulate_test")(scenario)
    got = traced.cached(simulate, "simulate_test")(scenario)
    assert jax.tree.structure(got) == jax.tree.structure(want)
    assert got.plan.trocar_index.tolist() == want.plan.trocar_index.tolist()
    np.testing.assert_array_equal(np.asarray(got.outcome.landing_offset_mm),
                                  np.asarray(want.outcome.landing_offset_mm))


def test_key_separates_static_fields_shapes_and_dtypes(folder):
    fun = traced.cached(_cheap, "cheap_keys")
    scenario = make_scenario(TARGETS_DEG)
    soft = dataclasses.replace(scenario, planner=dataclasses.replace(
        scenario.planner, trocar_selection="soft"))
    assert isinstance(soft.planner, PlannerConfig)
    fun(scenario, jnp.int32(0), _x(8))
    fun(soft, jnp.int32(0), _x(8))  # a static field: another program
    fun(scenario, jnp.int32(0), _x(16))  # another shape: another program
    fun(scenario, jnp.int32(0), _x(8).astype(jnp.float32))  # another dtype
    assert len(list(folder.glob("cheap_keys-*.bin"))) == 4
    got = fun(scenario, jnp.int32(0), _x(8, seed=1))  # other values: the same program
    assert len(list(folder.glob("cheap_keys-*.bin"))) == 4
    np.testing.assert_array_equal(np.asarray(got), np.asarray(_cheap(scenario, 0, _x(8, seed=1))))


@pytest.fixture
def unseen():
    """A program name no earlier test run used: JAX's compilation cache (the suite's,
    kept between runs) has none of its programs, so they are compiled here."""
    return f"cheap_{uuid.uuid4().hex[:12]}"


@pytest.mark.parametrize("suffix, message", [(".bin", "unreadable traced program"),
                                             (".xla", "unreadable compiled program")])
def test_damaged_file_is_made_again_with_a_warning(folder, unseen, suffix, message):
    scenario, x = make_scenario(TARGETS_DEG), _x()
    want = np.asarray(_cheap(scenario, 0, x))
    traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    (path,) = folder.glob(f"{unseen}-*{suffix}")
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    if suffix == ".bin":  # the compiled program would be loaded without it
        for compiled in folder.glob(f"{unseen}-*.xla"):
            compiled.unlink()
    with pytest.warns(UserWarning, match=message):
        got = traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    np.testing.assert_array_equal(np.asarray(got), want)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # written again whole: read without a warning
        got = traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    np.testing.assert_array_equal(np.asarray(got), want)


def test_a_compiled_program_is_loaded_without_lowering(folder, unseen, monkeypatch):
    """A program compiled here is kept as compiled code (``*.xla``); a fresh process's
    call loads it, neither loading the traced program (only its file's first line, which
    names the compiled code) nor asking JAX's compilation cache, and computes the same
    numbers bit for bit."""
    scenario, x = make_scenario(TARGETS_DEG), _x()
    first = traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    assert len(list(folder.glob(f"{unseen}-*.xla"))) == 1

    def refused(*args, **kwargs):
        raise AssertionError("lowered again")

    monkeypatch.setattr(traced, "_load_or_export", refused)
    monkeypatch.setattr(traced, "_compile", refused)
    got = traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(first))
    np.testing.assert_array_equal(np.asarray(got), np.asarray(_cheap(scenario, 0, x)))


def _cheap_edited(scenario, nominal_index, x):
    """``_cheap`` as a code change would leave it: another program."""
    return x * scenario.layout.ring_radius_mm - nominal_index


def test_a_program_the_code_change_left_alone_keeps_its_compiled_code(folder, unseen,
                                                                      monkeypatch):
    """After a change of errorlab's code (another ``code_hash``: every key is new) a
    program is traced again; if its traced program is unchanged (``program_digest``) its
    compiled code is loaded, not compiled again, with the same numbers. A program the
    change did alter is compiled."""
    scenario, x = make_scenario(TARGETS_DEG), _x()
    first = traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    compiled = []
    original = traced._compile

    def counted(exported, module, leaves):
        compiled.append(module)
        return original(exported, module, leaves)

    monkeypatch.setattr(traced, "_compile", counted)
    monkeypatch.setattr(traced, "code_hash", lambda: "another-version")
    got = traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(first))
    assert compiled == []
    assert len(list(folder.glob(f"{unseen}-*.bin"))) == 2  # traced under both keys
    assert len(list(folder.glob(f"{unseen}-*.xla"))) == 1  # one compiled code
    monkeypatch.setattr(traced, "code_hash", lambda: "a-third-version")
    got = traced.cached(_cheap_edited, unseen)(scenario, jnp.int32(1), x)
    want = jax.jit(_cheap_edited)(scenario, jnp.int32(1), x)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert len(compiled) == 1
    assert len(list(folder.glob(f"{unseen}-*.xla"))) == 2


def test_a_program_found_in_jaxs_cache_is_not_kept_as_code(folder, unseen):
    """A program whose compiled file is gone while JAX's compilation cache still holds
    it is loaded from that cache, with the same numbers, and not written again as
    compiled code (XLA cannot serialize a loaded program whole, ``traced._compile``)."""
    scenario, x = make_scenario(TARGETS_DEG), _x()
    first = traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    (path,) = folder.glob(f"{unseen}-*.xla")
    path.unlink()
    got = traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(first))
    assert not list(folder.glob(f"{unseen}-*.xla"))


def test_compiled_code_written_from_a_loaded_program_is_caught(folder, unseen):
    """What ``traced._compile`` avoids: XLA writes a program it loaded from JAX's cache
    without its code, and the file's first call fails. Should such a file exist, the
    call removes it with a warning and loads the program again, with the same numbers."""
    scenario, x = make_scenario(TARGETS_DEG), _x()
    want = np.asarray(traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x))
    (path,) = folder.glob(f"{unseen}-*.xla")
    path.unlink()
    from_cache = traced.cached(_cheap, unseen)
    from_cache(scenario, jnp.int32(0), x)  # loaded from JAX's cache
    (loaded,) = from_cache.programs.values()
    traced._store_executable(path, loaded)  # what _compile never does
    with pytest.warns(UserWarning, match="incomplete compiled program; removed"):
        got = traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    np.testing.assert_array_equal(np.asarray(got), want)
    assert not path.exists()


def test_a_compiled_program_that_cannot_be_kept_does_not_fail_the_call(folder, unseen,
                                                                        monkeypatch):
    """The traced program's and the compiled code's files only save a later run's work:
    a folder that refuses them (read-only, full) costs a warning each, not the call, and
    leaves no temporary file."""
    from pathlib import Path

    def refuse(self, data):
        raise OSError(28, "No space left on device")

    scenario, x = make_scenario(TARGETS_DEG), _x()
    monkeypatch.setattr(Path, "write_bytes", refuse)
    with pytest.warns(UserWarning) as warned:
        got = traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    monkeypatch.undo()
    messages = [str(w.message) for w in warned]
    assert any("traced program not kept (OSError" in m for m in messages), messages
    assert any("compiled program not kept (OSError" in m for m in messages), messages
    np.testing.assert_array_equal(np.asarray(got), np.asarray(_cheap(scenario, 0, x)))
    assert not list(folder.glob(f"{unseen}-*"))


def test_programs_of_a_function_made_on_the_fly_go_with_it(folder, unseen):
    """``drop_programs`` reaches every ``cached`` function alive, and holds none: a
    function made on the fly (a calibration's sampler, a design's gradient) takes its
    compiled programs with it."""
    import gc
    import weakref

    scenario, x = make_scenario(TARGETS_DEG), _x()
    fun = traced.cached(_cheap, unseen)
    fun(scenario, jnp.int32(0), x)
    (program,) = fun.programs.values()
    gone = weakref.ref(program)
    kept = traced.cached(_cheap, unseen + "_kept")
    kept(scenario, jnp.int32(0), x)
    del fun, program
    gc.collect()
    assert gone() is None
    traced.drop_programs()
    assert not kept.programs


def test_inside_grad_and_without_a_cache_it_is_the_plain_function(folder, monkeypatch):
    scenario = make_scenario(TARGETS_DEG)
    fun = traced.cached(_cheap, "cheap_grad")
    x = _x(1)[0]
    g = jax.grad(lambda v: jnp.sum(jnp.sin(fun(scenario, jnp.int32(0), v))))(x)
    g_plain = jax.grad(lambda v: jnp.sum(jnp.sin(_cheap(scenario, 0, v))))(x)
    np.testing.assert_array_equal(np.asarray(g), np.asarray(g_plain))
    assert not list(folder.glob("cheap_grad-*.bin"))  # nothing exported under a trace
    monkeypatch.setattr(traced, "_folder", lambda: None)  # --no-cache
    fun(scenario, jnp.int32(0), _x())
    assert not list(folder.glob("cheap_grad-*.bin"))


def test_programs_released_are_loaded_again_with_the_same_numbers(folder):
    """``heap.release_programs`` (between a study's computation and its report) drops the
    compiled programs; a later call compiles or loads them again and computes the same
    numbers."""
    from errorlab import heap

    scenario, x = make_scenario(TARGETS_DEG), _x()
    fun = traced.cached(_cheap, "cheap_release")  # small: compiled in a blink
    first = fun(scenario, jnp.int32(0), x)
    heap.release()  # glibc's malloc_trim, or nothing elsewhere: no number changes
    heap.release_programs()
    again = fun(scenario, jnp.int32(0), x)
    for a, b in zip(jax.tree.leaves(first), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_run_study_releases_programs_only_when_asked(tmp_path, monkeypatch):
    """``run_study`` from Python leaves the caller's compiled functions alone; the command
    line asks for the release (``release_programs=True``)."""
    from errorlab import heap, runner

    calls = []
    monkeypatch.setattr(heap, "release_programs", lambda: calls.append(True))
    monkeypatch.setattr(runner, "compute", lambda study, progress=False: runner.Computed(
        None, None, {}, {}))
    monkeypatch.setattr(runner, "write_result", lambda out, write: None)
    runner.run_study(None, tmp_path / "a")
    assert calls == []
    runner.run_study(None, tmp_path / "b", release_programs=True)
    assert calls == [True]


def test_run_study_keeps_the_collector_off_its_start_up_and_hands_it_back(tmp_path,
                                                                          monkeypatch):
    """The computation runs with the objects made before it frozen (``heap.objects_settled``),
    the report with those made by the computation and the figure warm-up frozen too, and
    nothing stays frozen once ``run_study`` returns (from Python, too)."""
    import gc

    from errorlab import runner

    seen = {}

    def compute(study, progress=False):
        seen["compute"] = gc.get_freeze_count()
        seen["made"] = [[] for _ in range(1000)]  # lives into the report
        return runner.Computed(None, None, {}, {})

    monkeypatch.setattr(runner, "compute", compute)
    monkeypatch.setattr(runner, "write_result",
                        lambda out, write: seen.setdefault("report", gc.get_freeze_count()))
    before = gc.get_freeze_count()
    runner.run_study(None, tmp_path / "a")
    assert before == 0 and seen["compute"] > 0
    assert seen["report"] > seen["compute"] + 900
    assert gc.get_freeze_count() == 0


def test_between_parts_releases_only_inside_a_releasable_computation(tmp_path, monkeypatch):
    """An analysis's ``heap.between_parts()`` (the sweep kind, between belief options)
    drops the programs only where ``run_study(release_programs=True)`` allows it, as
    ``errorlab run`` does; from Python, or outside a study, it does nothing."""
    from errorlab import heap, runner

    calls = []
    monkeypatch.setattr(heap, "release_programs", lambda: calls.append(True))
    heap.between_parts()
    assert calls == []

    def compute(study, progress=False):
        heap.between_parts()
        heap.between_parts()
        return runner.Computed(None, None, {}, {})

    monkeypatch.setattr(runner, "compute", compute)
    monkeypatch.setattr(runner, "write_result", lambda out, write: None)
    runner.run_study(None, tmp_path / "a")
    assert calls == []
    runner.run_study(None, tmp_path / "b", release_programs=True)
    assert calls == [True, True, True]  # twice between parts, once before the report
    heap.between_parts()  # the computation is over: nothing
    assert calls == [True, True, True]


def test_done_with_drops_one_function_s_programs_only_where_allowed(folder):
    """``heap.done_with(f)`` (the Monte Carlo kind, after its last linearisation) drops f's
    compiled programs inside ``run_study(release_programs=True)`` and leaves every other
    function's; elsewhere it drops nothing. A later call loads f's program again from
    its file: the same numbers."""
    from errorlab import heap

    scenario = make_scenario(TARGETS_DEG)
    done, kept = traced.cached(_cheap, "cheap_done"), traced.cached(_cheap, "cheap_kept")
    want = done(scenario, jnp.int32(0), _x())
    kept(scenario, jnp.int32(0), _x())
    heap.done_with(done)  # from Python: nothing
    assert len(done.programs) == 1 and len(kept.programs) == 1
    with heap.programs_releasable():
        heap.done_with(done)
        assert len(done.programs) == 0 and len(kept.programs) == 1
        again = done(scenario, jnp.int32(0), _x())
    assert len(done.programs) == 1
    assert len(list(folder.glob("cheap_done-*.bin"))) == 1  # loaded, not traced again
    np.testing.assert_array_equal(np.asarray(again), np.asarray(want))


def test_a_program_made_ahead_is_the_calls_program(folder):
    """``ahead`` traces and compiles in a background thread; the later call uses that
    program (no second trace) and computes the plain jit's numbers bit for bit."""
    scenario, x = make_scenario(TARGETS_DEG), _x()
    traces = []

    def counted(sc, i, xx):
        traces.append(1)
        return _cheap(sc, i, xx)

    want = jax.jit(_cheap)(scenario, jnp.int32(0), x)
    fun = traced.cached(counted, "cheap_ahead")
    fun.ahead(scenario, jnp.int32(0), x)
    got = fun(scenario, jnp.int32(0), x)  # waits for the background thread if it must
    assert len(traces) == 1 and not traced._PENDING
    assert len(list(folder.glob("cheap_ahead-*.bin"))) == 1
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # kept on disk: a fresh process's ahead leaves it to the call (no parallel load)
    again = traced.cached(counted, "cheap_ahead")
    again.ahead(scenario, jnp.int32(0), x)
    assert not traced._PENDING


def test_a_failure_ahead_is_raised_by_the_call(folder):
    def refuses(sc, i, xx):
        raise ValueError("not this input")

    fun = traced.cached(refuses, "refuses_ahead")
    args = (make_scenario(TARGETS_DEG), jnp.int32(0), _x())
    fun.ahead(*args)
    traced.wait_ahead()
    with pytest.raises(ValueError, match="not this input"):
        fun(*args)
    assert not traced._PENDING


# slow: it compiles a study's programs in shapes of its own (7-10 s of the cold suite per
# case); the mechanism itself is tested above in the fast set
@pytest.mark.slow
@pytest.mark.parametrize("variant, targets, programs", [
    # the variant shares the base run's draws layout: its run and both experiments use
    # the base run's programs; ahead: the linearisation, the experiments' draws and the
    # chunk reduction
    ({"trocar_roll_deg": {"sd": 2.4}}, 5, 3),
    # a source of another kind in the variant: no shared layout; ahead: the
    # linearisation, the two experiments' draws, the variant's draws and the reduction
    ({"robot_alignment_z_deg": {"distribution": "uniform", "low": -1.5, "high": 1.5,
                                "scope": "session"}}, 6, 5),
], ids=["shared-draws", "own-draws"])
def test_a_studys_programs_made_ahead_are_all_used(folder, variant, targets, programs):
    """programs_ahead (analyses/montecarlo.py) guesses the shapes of the linearisation,
    the simulated experiments, the variants' draws and the chunk reduction (its pilot
    stood in for): every program it makes is one the
    study then calls (a wrong guess would compile a program for nothing), and none that
    the base run makes itself is queued."""
    from errorlab.runner import compute
    from errorlab.study import parse_study

    made = []
    submit = traced._submit
    traced_submit = lambda key, *a: (made.append(key), submit(key, *a))  # noqa: E731
    import unittest.mock as mock

    study = parse_study({
        "study": {"kind": "montecarlo"},
        # five or six targets and 1280-row chunks: shapes no other test (or case)
        # compiles, so that this process holds none of the programs yet
        "scenario": {"targets_deg": [[160, 80], [170, 100], [165, 90], [160, 100],
                                     [170, 80], [168, 95]][:targets],
                     "centre_deg": [165, 90]},
        "sources": {"joint_offset_theta2_deg": {"sd": 0.2, "scope": "target"},
                    "robot_alignment_z_deg": {"sd": 1.0, "scope": "session"}},
        "analysis": {"samples": 2048, "seed": 1, "compare_linear": True,
                     "chunk_size": 1280},
        "compare": {"experiment": "function5", "trials": 3, "replications": 100},
        "variants": {"phantom": {"experiment": "silicon_phantom", "sources": variant}},
    })
    with mock.patch.object(traced, "_submit", traced_submit):
        compute(study)
    assert len(set(made)) == programs
    assert not traced._PENDING, "made ahead and never called"


def test_the_compiled_code_s_name_follows_the_compile_option_settings():
    """A JAX setting that enters XLA's compile options changes the compiled code, not
    the traced program: it changes the compiled-code file's name."""
    before = traced._xla_digest()
    effort = jax.config.values["jax_exec_time_optimization_effort"]
    jax.config.update("jax_exec_time_optimization_effort", 0.5 if effort != 0.5 else 0.0)
    try:
        assert traced._xla_digest() != before
    finally:
        jax.config.update("jax_exec_time_optimization_effort", effort)
    assert traced._xla_digest() == before


_COUNT_PROGRAMS_MADE = r"""
import json, sys
from errorlab.devices import configure_xla
configure_xla()  # as the command line: one device per core
import jax
from jax._src import dispatch
import errorlab
from errorlab.cache import enable_compilation_cache
from errorlab.runner import compute
from errorlab.study import parse_study
errorlab.enable_x64()
enable_compilation_cache()
events = []
jax.monitoring.register_event_duration_secs_listener(lambda name, *a, **k: events.append(name))
compute(parse_study(json.loads(sys.argv[1])))
print(json.dumps({"traced": events.count(dispatch.JAXPR_TRACE_EVENT),
                  "lowered": events.count(dispatch.JAXPR_TO_MLIR_MODULE_EVENT)}))
"""


# slow: a fresh cache folder, so the first process compiles the whole model (20-30 s)
@pytest.mark.slow
def test_a_warm_study_traces_and_lowers_nothing(tmp_path):
    """A study run again in a fresh process (its programs kept, ``traced``) traces and
    lowers no program at all: no eager jnp operation on the host side either (each is a
    small program that JAX traces, lowers and looks up, 14-50 ms apiece)."""
    import json
    import os
    import subprocess
    import sys

    study = {
        "study": {"kind": "montecarlo"},
        "scenario": {"targets_deg": [[160, 80], [170, 100]], "centre_deg": [165, 90]},
        "sources": {"joint_offset_theta2_deg": {"sd": 0.2, "scope": "target"},
                    "robot_alignment_z_deg": {"sd": 1.0, "scope": "session"}},
        "analysis": {"samples": 2048, "seed": 1, "compare_linear": True, "chunk_size": 1024},
        "compare": {"experiment": "function5", "trials": 3, "replications": 100},
        "variants": {"phantom": {"experiment": "silicon_phantom",
                                 "sources": {"trocar_roll_deg": {"sd": 2.4}}}},
    }
    env = {**os.environ, "ERRORLAB_CACHE_DIR": str(tmp_path)}
    counts = []
    for _ in range(2):
        done = subprocess.run([sys.executable, "-c", _COUNT_PROGRAMS_MADE, json.dumps(study)],
                              env=env, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, done.stderr
        counts.append(json.loads(done.stdout.splitlines()[-1]))
    cold, warm = counts
    assert cold["traced"] > 0 and cold["lowered"] > 0  # the counters see the programs
    assert warm == {"traced": 0, "lowered": 0}


def test_program_digest_without_the_location_free_printer(monkeypatch):
    """On a JAX without the printer that leaves out source locations, the digest comes
    from the program's text with them: still one digest per program, another for
    another program."""
    from jax import export
    from jax.interpreters import mlir

    scenario, x = make_scenario(TARGETS_DEG), _x()
    ex = export.export(jax.jit(_cheap))(scenario, jnp.int32(0), x)
    other = export.export(jax.jit(_cheap_edited))(scenario, jnp.int32(0), x)
    precise = traced.program_digest(ex)

    def missing():
        raise AttributeError("make_ir_context")

    monkeypatch.setattr(mlir, "make_ir_context", missing)
    plain = traced.program_digest(ex)
    assert plain == traced.program_digest(ex) != traced.program_digest(other)
    assert plain != precise  # the locations are in this text


def _reads_first(pair, x):
    return x * pair[0]


def _reads_second(pair, x):
    """``_reads_first`` after an edit that reads the other argument of the same shape:
    the same module text (jit drops the unused argument), another program."""
    return x * pair[1]


def test_a_program_that_reads_another_argument_is_another_program(folder, unseen,
                                                                  monkeypatch):
    pair = (jnp.full(3, 2.0), jnp.full(3, 5.0))
    x = jnp.ones(3)
    first = traced.cached(_reads_first, unseen)(pair, x)
    monkeypatch.setattr(traced, "code_hash", lambda: "another-version")
    second = traced.cached(_reads_second, unseen)(pair, x)
    np.testing.assert_array_equal(np.asarray(first), [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(np.asarray(second), [5.0, 5.0, 5.0])
    assert len(list(folder.glob(f"{unseen}-*.xla"))) == 2


def test_a_moved_line_leaves_the_digest(tmp_path):
    """The same function at another line of another file: the same digest (source
    locations are not in it), so the compiled code is shared."""
    from jax import export

    source = "def f(x):\n    return jnp.sin(x) * 2.0 + x\n"
    digests = []
    for pad in (0, 7):
        space = {"jnp": jnp}
        exec(compile("\n" * pad + source, str(tmp_path / f"m{pad}.py"), "exec"), space)
        exported = export.export(jax.jit(space["f"]))(jnp.ones(4))
        assert f"m{pad}.py" in exported.mlir_module()  # the locations are in the module
        digests.append(traced.program_digest(exported))
    assert digests[0] == digests[1]


def test_compiled_code_is_named_by_the_backend_too(monkeypatch):
    """One cache folder may serve CPU and GPU runs: their compiled code has other names."""
    cpu = traced._xla_digest()
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert traced._xla_digest() != cpu


def test_every_field_of_an_exported_program_is_hashed_or_named_as_not(folder):
    """A field a later JAX adds to ``jax.export.Exported`` must be placed by hand; the
    hashed fields' reprs hold no address (which would change the digest in every
    process, a compilation in every run)."""
    import dataclasses

    from jax import export

    fields = {f.name for f in dataclasses.fields(export.Exported)}
    assert fields == set(traced._HASHED) | traced._UNHASHED
    scenario, x = make_scenario(TARGETS_DEG), _x()
    exported = export.export(jax.jit(_cheap))(scenario, jnp.int32(0), x)
    for name in traced._HASHED:
        assert " at 0x" not in repr(getattr(exported, name)), name


def test_output_classes_of_the_same_name_are_other_programs():
    """The output tree shows a class by its bare name; the digest holds its module too
    (the compiled code's file names the class by module: a moved class is another
    program, not an unreadable file)."""
    import collections

    from jax import export

    digests = []
    for module in ("errorlab.first", "errorlab.second"):
        result = collections.namedtuple("Result", ["y"])
        result.__module__ = module
        exported = export.export(jax.jit(lambda x, r=result: r(x * 2.0)))(jnp.ones(3))
        digests.append(traced.program_digest(exported))
    assert digests[0] != digests[1]


def _nothing_made(monkeypatch):
    """Loading, tracing or compiling a program from here on fails the test."""
    def fail(*args, **kwargs):
        raise AssertionError("a program was loaded or made")

    for name in ("_load_executable", "_load_or_export", "_compile"):
        monkeypatch.setattr(traced, name, fail)


def test_a_kept_result_is_read_back_without_its_program(folder, unseen, monkeypatch):
    """A function run at fixed points (``keep_results``): a later call with the same
    arguments reads the outputs kept by the first, the same bits on the same device,
    and neither loads nor makes its program; one bit of another argument is another
    result, computed."""
    scenario, x = make_scenario(TARGETS_DEG), _x()
    first = traced.cached(_cheap, unseen, keep_results=True)(scenario, jnp.int32(1), x)
    assert len(list(folder.glob(f"{unseen}-*.out"))) == 1
    other = np.asarray(x).copy()
    other[3, 4] = np.nextafter(other[3, 4], np.inf)
    want_other = np.asarray(jax.jit(_cheap)(scenario, jnp.int32(1), jnp.asarray(other)))
    with monkeypatch.context() as patched:
        _nothing_made(patched)
        again = traced.cached(_cheap, unseen, keep_results=True)  # a later process's view
        second = again(scenario, jnp.int32(1), x)
    assert not again.programs
    assert type(second) is type(first) and second.dtype == first.dtype
    assert second.sharding == first.sharding and second.committed
    np.testing.assert_array_equal(np.asarray(second), np.asarray(first))
    got_other = again(scenario, jnp.int32(1), jnp.asarray(other))
    np.testing.assert_array_equal(np.asarray(got_other), want_other)
    assert not np.array_equal(want_other, np.asarray(first))
    assert len(list(folder.glob(f"{unseen}-*.out"))) == 2


def _cheap_tree(scenario, nominal_index, x):
    """A tree of results: a NamedTuple of float and bool arrays, and the scenario itself
    (a dataclass with static fields)."""
    from errorlab.propagate.problem import Evaluation

    return Evaluation(x * scenario.layout.ring_radius_mm + nominal_index, x > 0), scenario


def test_a_tree_of_results_is_kept_whole(folder, unseen, monkeypatch):
    scenario, x = make_scenario(TARGETS_DEG), _x()
    want = jax.jit(_cheap_tree)(scenario, jnp.int32(2), x)
    traced.cached(_cheap_tree, unseen, keep_results=True)(scenario, jnp.int32(2), x)
    with monkeypatch.context() as patched:
        _nothing_made(patched)
        got = traced.cached(_cheap_tree, unseen, keep_results=True)(scenario, jnp.int32(2), x)
    assert jax.tree.structure(got) == jax.tree.structure(want)
    assert type(got[0]) is type(want[0]) and type(got[1]) is type(want[1])
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
        assert a.dtype == b.dtype
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_a_damaged_kept_result_is_computed_again_with_a_warning(folder, unseen):
    scenario, x = make_scenario(TARGETS_DEG), _x()
    want = np.asarray(traced.cached(_cheap, unseen, keep_results=True)(scenario, jnp.int32(0),
                                                                        x))
    (path,) = folder.glob(f"{unseen}-*.out")
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.warns(UserWarning, match="unreadable kept result"):
        got = traced.cached(_cheap, unseen, keep_results=True)(scenario, jnp.int32(0), x)
    np.testing.assert_array_equal(np.asarray(got), want)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # written again whole: read without a warning
        got = traced.cached(_cheap, unseen, keep_results=True)(scenario, jnp.int32(0), x)
    np.testing.assert_array_equal(np.asarray(got), want)


def test_results_are_kept_only_where_asked(folder, unseen):
    scenario, x = make_scenario(TARGETS_DEG), _x()
    traced.cached(_cheap, unseen)(scenario, jnp.int32(0), x)
    assert not list(folder.glob("*.out"))


_SPLIT_OUTPUT = """
import sys, pathlib
from errorlab.devices import configure_xla
configure_xla(n_devices=2)
import errorlab; errorlab.enable_x64()
import jax, numpy as np
from errorlab import traced
from errorlab.devices import sharding_for
traced._folder = lambda: pathlib.Path(sys.argv[1])
twice = traced.cached(lambda x: 2.0 * x, "twice_split", keep_results=True)
split = jax.device_put(np.arange(8.0), sharding_for(8))
out = twice(split)
twice(jax.device_put(np.arange(8.0), jax.devices()[1]))
again = traced.cached(lambda x: 2.0 * x, "twice_split", keep_results=True)
traced._load_executable = traced._load_or_export = None  # read back, or it fails
whole = again(jax.device_put(np.arange(8.0), jax.devices()[1]))
print(len(out.sharding.device_set), sorted(p.name.split("-")[0] for p in
      pathlib.Path(sys.argv[1]).glob("*.out")), [d.id for d in whole.sharding.device_set],
      whole.tolist() == (2.0 * np.arange(8.0)).tolist())
"""


@pytest.mark.slow
def test_an_output_split_over_devices_is_not_kept(tmp_path):
    """A kept result is read back onto the one device it was on; an output split over
    several devices is computed by each call (two host devices, in a process of its own)."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", _SPLIT_OUTPUT, str(tmp_path)],
                          capture_output=True, text=True, check=True)
    assert done.stdout.split("\n")[0] == "2 ['twice_split'] [1] True", done.stdout
