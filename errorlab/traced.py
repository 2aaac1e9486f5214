"""Traced programs kept on disk: a study's start-up without tracing its model again.

The compilation cache (``errorlab.cache``) keeps XLA's compiled code, but JAX still traces
the Python model into a program before it can look the compiled code up, and tracing the
workflow (thousands of operations) costs about a second per compiled function. ``cached``
wraps a function so that its lowered program is exported once (``jax.export``), written
beside the compilation cache, and loaded instead of traced afterwards. The program's
compiled code is kept too (``*.xla``, below): a later run loads that directly, without
lowering the traced program or looking it up in JAX's cache.

The key of a program is everything it depends on: the function's name, a hash of
errorlab's own source files (after any change of the code the programs are traced
again), the JAX version, the backend, whether float64 is on, the device count, the tree
structure and static values of the arguments (a scenario's static fields, a ``Draws``), and the
shapes, dtypes and shardings of its arrays. Without a compilation cache (``--no-cache``)
nothing is kept and the function is an ordinary ``jax.jit``; called with tracers (inside
a user's ``grad``, ``vmap`` or ``jit``) it is traced as usual, so it composes. The
exported program is the same lowered computation the jit would compile, so the numbers
are the same (tests/test_traced.py checks it).

A function run at a few fixed points (``keep_results=True``: the nominal plan, the
clicks' targets, the Jacobian at the nominal point, the landing study's Jacobian and
tangent basis, the landmarks' geometry) keeps its results too
(``*.out``, ``_read_result``), named by the key, the bytes of the arguments and what
compiles the program: a later run with the same arguments reads its outputs, the same
bits, and neither loads nor runs its program. Any other argument, down to one bit, is
another file. A warm paper_validation run then loads neither the Jacobian's program
(0.2-0.35 s to load, 44 MB held) nor the nominal plan's nor the clicks': in six
alternating warm pairs (2026-12-25) its computation took 1.66-1.75 s (once 2.04 s)
against 1.82-1.95 s, and its peak memory was 412-452 MB against 453-466 MB.

The compiled code is named by the traced program itself, not by the key
(``program_digest``: its StableHLO without source locations and the rest of what the
program's call is lowered from, such as which arguments it reads), and by what compiles
it (``_xla_digest``: jaxlib, the backend and devices, the XLA flags). A change of the code
that leaves a program as it was (most changes leave most programs alone: a report's
figure, a command-line message, a line moved) then costs that program's tracing (about a
second for the workflow, far more for a design's gradient) and not its compilation.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import dataclasses
import functools
import hashlib
import importlib
import json
import os
import re
import threading
import warnings
import weakref
import zlib
from collections.abc import Callable
from pathlib import Path

import jax

from . import heap


@functools.cache
def code_hash() -> str:
    """A hash of every Python file of the errorlab package (its programs' source)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def constants_digest(text: str, *trees) -> str:
    """A hash of what a program holds as constants rather than as arguments: ``text``
    (e.g. the repr of its settings) and the structure (static fields included) and array
    values of ``trees``. ``cached`` keys a program by its arguments only, so such a
    program's name must carry this."""
    import numpy as np

    h = hashlib.sha256(text.encode())
    for tree in trees:
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        h.update(str(treedef).encode())
        for leaf in leaves:
            a = np.ascontiguousarray(leaf)
            h.update(f"{a.dtype}{a.shape}".encode())
            h.update(a.tobytes())
    return h.hexdigest()[:16]


def _folder() -> Path | None:
    path = jax.config.jax_compilation_cache_dir
    return Path(path) / "traced" if path else None


def _describe(leaf) -> str:
    sharding = getattr(leaf, "sharding", None)
    spec = getattr(sharding, "spec", None)
    return f"{getattr(leaf, 'shape', ())}:{getattr(leaf, 'dtype', type(leaf).__name__)}:{spec}"


def cached(fun: Callable, name: str, static_argnums: tuple[int, ...] = (),
           keep_results: bool = False) -> Callable:
    """``fun`` compiled, with its traced program kept on disk (module docstring).

    fun: a function of pytrees of arrays (hashable static arguments at ``static_argnums``
    whose ``repr`` shows their value) returning a pytree of arrays whose nodes are
    tuples, NamedTuples or errorlab's pytree dataclasses. keep_results: keep each call's
    outputs too, for a later call with the same arguments (module docstring); for a
    function run at a few fixed points with small outputs on one device."""
    jitted = jax.jit(fun, static_argnums=static_argnums)
    programs: dict = {}  # key: jax.stages.Compiled

    def key_of(args) -> tuple[str, list, object, tuple] | None:
        """(key, leaves, treedef, static), or None inside another transformation."""
        static = tuple(args[i] for i in static_argnums)
        dynamic = [a for i, a in enumerate(args) if i not in static_argnums]
        leaves, treedef = jax.tree_util.tree_flatten(dynamic)
        if any(isinstance(leaf, jax.core.Tracer) for leaf in leaves):
            return None
        key_text = "|".join([name, code_hash(), jax.__version__, jax.default_backend(),
                             str(jax.config.jax_enable_x64), str(len(jax.devices())),
                             str(treedef), repr(static), *map(_describe, leaves)])
        return hashlib.sha256(key_text.encode()).hexdigest()[:32], leaves, treedef, static

    def run_kept(executable, leaves):
        """(program, its output) from the compiled code kept at ``executable``, or
        (None, None): none kept, or an unusable file (removed)."""
        program = _load_executable(executable)
        if program is None:
            return None, None
        try:
            return program, program(*leaves)
        except jax.errors.JaxRuntimeError as error:
            if "NOT_FOUND: Function" not in str(error):
                raise
            # code missing from the file (one written from a loaded program, which
            # _compile prevents): removed, and the program made again
            _discard(executable, f"{executable}: incomplete compiled program; "
                     "removed, loading the program again", stacklevel=5)
            return None, None

    def prepare(folder, key, leaves, treedef, static):
        traced = folder / f"{name}-{key}.bin"
        digest = _kept_digest(traced)
        program = None
        if digest is not None:  # traced before: its compiled code, without lowering
            executable = folder / f"{name}-{digest}-{_xla_digest()}.xla"
            program, out = run_kept(executable, leaves)
        if program is None:
            exported, digest = _load_or_export(traced, fun, static_argnums, static, treedef,
                                               leaves)
            executable = folder / f"{name}-{digest}-{_xla_digest()}.xla"
            # errorlab's code changed but this program did not: its code is kept
            program, out = run_kept(executable, leaves)
        if program is not None:
            _mark_used(executable, traced)  # for the cache's housekeeping (errorlab.cache)
        else:
            program, compiled_here = _compile(exported, f"{name}_{digest}", leaves)
            if compiled_here:  # else found in JAX's compilation cache (see _compile)
                _store_executable(executable, program)
            out = program(*leaves)
        heap.release()  # what loading it allocated and freed (errorlab.heap)
        programs[key] = program
        return out

    def call(*args):
        folder = _folder()
        found = key_of(args) if folder is not None else None
        if found is None:
            return jitted(*args)  # no cache, or inside another transformation: as usual
        if not keep_results:
            return run(folder, *found)
        kept = folder / f"{name}-{found[0]}-{_arguments_digest(found[1])}-{_xla_digest()}.out"
        out = _read_result(kept)
        if out is None:
            out = run(folder, *found)
            _write_result(kept, out)
        return out

    def run(folder, key, leaves, treedef, static):
        program = programs.get(key)
        if program is None or _PENDING:
            _wait(key)  # made ready ahead (``ahead``), or being made: wait for it
            program = programs.get(key)
        if program is None:
            return prepare(folder, key, leaves, treedef, static)
        return program(*leaves)

    def ahead(*args) -> None:
        """Make the program for these arguments ready in a background thread (traced,
        compiled, run once), while the caller goes on: a later call with arguments of
        the same shapes finds it ready. The program is the one the call would make: the
        same numbers, bit for bit. A program kept traced on disk is left alone: its
        compiled code is in the cache too, and loading it beside another program's load
        would only raise the peak memory (two parses at once)."""
        folder = _folder()
        found = key_of(args) if folder is not None else None
        if found is None:
            return
        key, leaves, treedef, static = found
        if key not in programs and not (folder / f"{name}-{key}.bin").exists():
            _submit(key, prepare, folder, key, leaves, treedef, static)

    call.__wrapped__ = fun
    call.jitted = jitted
    call.ahead = ahead
    call.programs = programs
    _HELD.add(call)  # weakly: a function made on the fly goes with its programs
    return call


# Programs made ready ahead (``cached(...).ahead``): one background thread, which runs
# while the caller's thread waits in XLA (compiling, or computing on the devices), since
# XLA releases Python's lock. One thread: two programs compiling beside the caller's
# would share the same cores.
_PENDING: dict = {}
_POOL: list = []
_LOCK = threading.Lock()


def _submit(key: str, fn, *args) -> None:
    with _LOCK:
        if key in _PENDING:
            return
        if not _POOL:
            _POOL.append(concurrent.futures.ThreadPoolExecutor(
                max_workers=1, thread_name_prefix="errorlab-ahead"))
        _PENDING[key] = _POOL[0].submit(fn, *args)


def _wait(key: str) -> None:
    with _LOCK:
        future = _PENDING.pop(key, None)
    if future is not None:
        # A failure ahead is not reported here: the call makes the program itself,
        # raising the error where it belongs.
        concurrent.futures.wait([future])


def wait_ahead() -> None:
    """Wait for every program being made ahead (before dropping compiled programs)."""
    with _LOCK:
        futures = list(_PENDING.values())
    concurrent.futures.wait(futures)


# Every ``cached`` function's compiled programs, for ``drop_programs``.
_HELD: weakref.WeakSet = weakref.WeakSet()


def drop_programs() -> None:
    """Drop every compiled program the ``cached`` functions hold (``heap.release_programs``):
    a later call loads its program again."""
    for call in list(_HELD):
        call.programs.clear()


# --- compiled programs on disk ------------------------------------------------------------
# A program's compiled code is kept beside its traced program (``*.xla``), so that a later
# run loads it without lowering the traced program and without JAX's compilation cache,
# which hashes the lowered program to find the same code. In a profile of a warm
# paper_validation (cProfile, 00:04-00:08 UTC 2026-12-17) that lowering took 0.45 s and the
# hashing 0.05 s of 1.6 s of program loads; the rest is XLA's own loading, which stays. The
# file's name carries the traced program (``program_digest``) and what changes the compiled
# code but not the traced program (``_xla_digest``): jaxlib's version, the backend and the
# devices' kind, the XLA flags (errorlab.devices sets some) and the JAX settings that
# enter XLA's compile options. It is read with pickle, like JAX's
# own serialized executables: the cache folder is the user's own, as the compilation
# cache is. A program that cannot be serialized (closed-over mutable state or constants
# passed as arguments, which errorlab's programs have not) is loaded through the
# compilation cache, as before.

_COMPILED_HERE = threading.local()
_COMPILES = [0]  # programs compiled in this process (``programs_compiled``)


def programs_compiled() -> int:
    """How many programs this process has compiled (or taken from JAX's compilation
    cache) rather than loaded from their kept compiled code: none in a warm run. The
    study runner reads it to tell a run that compiles (``runner.run_study``)."""
    return _COMPILES[0]


def _on_event(event: str, *args, **kwargs) -> None:
    if event == "/jax/compilation_cache/cache_hits":
        _COMPILED_HERE.hit = True


@functools.cache
def _listening() -> None:
    jax.monitoring.register_event_listener(_on_event)


def _compile(exported, module: str, leaves):
    """``exported`` compiled for ``leaves`` (a ``jax.stages.Compiled``, called through
    JAX's C++ dispatch path as a jit's later calls are), and whether it was compiled
    here (False: JAX found it in its compilation cache). An executable loaded from that
    cache cannot be serialized again whole (XLA's CPU client keeps no object code of a
    loaded program: one written again fails with "Function ... not found"), so each
    program's module is named after its ``program_digest``, as its ``.xla`` file is: a
    program with no ``.xla`` file misses JAX's cache and is compiled here. Only a
    program whose ``.xla`` file was removed while JAX's cache entry stayed is found
    there."""
    _listening()
    _COMPILES[0] += 1
    named = functools.wraps(exported.call)(lambda *a: exported.call(*a))
    named.__name__ = named.__qualname__ = re.sub(r"\W", "_", module)
    _COMPILED_HERE.hit = False
    compiled = jax.jit(named).lower(*leaves).compile()
    return compiled, not _COMPILED_HERE.hit


# JAX settings that enter XLA's compile options (jax._src.compiler.get_compile_options)
# and so the compiled code, though not the traced program
_COMPILE_SETTINGS = ("jax_use_shardy_partitioner", "jax_exec_time_optimization_effort",
                     "jax_memory_fitting_effort", "jax_optimization_level",
                     "jax_memory_fitting_level", "jax_enable_remat_opt_pass",
                     "jax_xla_profile_version", "jax_disable_most_optimizations")


def _xla_digest() -> str:
    import jaxlib

    settings = [repr(jax.config.values.get(name)) for name in _COMPILE_SETTINGS]
    # the backend, its version (CUDA's on a GPU) and the devices (kinds and ids, which
    # the file's header refers to): one cache folder may serve CPU and GPU runs
    devices = jax.devices()
    text = "|".join([jaxlib.__version__, jax.default_backend(),
                     str(devices[0].client.platform_version),
                     repr(sorted((d.device_kind, d.id) for d in devices)),
                     os.environ.get("XLA_FLAGS", ""), *settings])
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _store_executable(path: Path, compiled) -> None:
    import pickle

    from jax.experimental import serialize_executable

    try:
        data, in_tree, out_tree = serialize_executable.serialize(compiled)
        devices = [d.id for d in compiled._executable._unloaded_executable.device_list]
    except (ValueError, NotImplementedError, AttributeError):
        return  # loaded through the compilation cache instead (above)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        # zlib at level 1: the model's 4.7 MB program in 0.6 MB, 21 ms to write and
        # 13 ms to read back (the compilation cache compresses its entries too)
        blob = zlib.compress(pickle.dumps((in_tree, out_tree, data),
                                          protocol=pickle.HIGHEST_PROTOCOL), 1)
        tmp.write_bytes(json.dumps({"devices": devices}).encode() + b"\n" + blob)
        tmp.replace(path)
    except (pickle.PicklingError, TypeError, AttributeError, OSError) as error:
        # the file only saves a later run's lowering: the call goes on without it
        _discard(tmp, f"{path}: compiled program not kept ({type(error).__name__}: "
                 f"{error}); a later run loads it through JAX's cache", stacklevel=5)


def _arguments_digest(leaves) -> str:
    """A hash of the arguments' values (dtype, shape and bytes of each array)."""
    import numpy as np

    digest = hashlib.sha256()
    for leaf in leaves:
        value = np.asarray(leaf)
        digest.update(f"{value.dtype.str}{value.shape}".encode())
        digest.update(np.ascontiguousarray(value).tobytes())
    return digest.hexdigest()[:32]


def _read_result(path: Path):
    """The outputs kept at ``path`` (on the devices they were on), or None: none kept, or
    an unreadable file, which is removed (the call then computes them again)."""
    import pickle

    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as error:
        warnings.warn(f"{path}: kept result not readable ({error.strerror}); computing it "
                      "again", stacklevel=4)
        return None
    try:
        out_tree, arrays, device_ids = pickle.loads(data)
        by_id = {d.id: d for d in jax.devices()}
        leaves = [jax.device_put(a, by_id[i]) for a, i in zip(arrays, device_ids,
                                                               strict=True)]
        out = jax.tree_util.tree_unflatten(out_tree, leaves)
    except Exception as error:  # a truncated or foreign file: errorlab's own, removed
        _discard(path, f"{path}: unreadable kept result ({type(error).__name__}); removed, "
                 "computing it again", stacklevel=5)
        return None
    _mark_used(path)
    return out


def _write_result(path: Path, out) -> None:
    """Keep ``out`` at ``path`` for a later call with the same arguments; nothing where an
    output is not an array on one device, and a warning where the folder refuses it."""
    import pickle

    import numpy as np

    leaves, out_tree = jax.tree_util.tree_flatten(out)
    if not all(isinstance(leaf, jax.Array) and len(leaf.sharding.device_set) == 1
               for leaf in leaves):
        return
    arrays = [np.asarray(leaf) for leaf in leaves]
    device_ids = [next(iter(leaf.sharding.device_set)).id for leaf in leaves]
    tmp = path.with_name(f"{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")
    try:
        tmp.write_bytes(pickle.dumps((out_tree, arrays, device_ids),
                                     protocol=pickle.HIGHEST_PROTOCOL))
        tmp.replace(path)
    except (pickle.PicklingError, TypeError, AttributeError, OSError) as error:
        _discard(tmp, f"{path}: result not kept ({type(error).__name__}: {error}); a later "
                 "run computes it again", stacklevel=5)


def _mark_used(*paths: Path) -> None:
    """Set the files' times to now: the cache's housekeeping removes what no run has
    used for a while (``errorlab.cache.prune``), and reading a file does not always update
    its access time (``noatime`` mounts, or ``relatime`` within a day)."""
    for path in paths:
        with contextlib.suppress(OSError):  # gone, or a read-only cache: nothing to mark
            os.utime(path)


def _discard(path: Path, message: str, stacklevel: int) -> None:
    """Remove errorlab's own cache file ``path`` (if there) and warn with ``message``."""
    path.unlink(missing_ok=True)
    warnings.warn(message, stacklevel=stacklevel)


def _load_executable(path: Path):
    """The compiled program kept at ``path``, or None: none kept, or an unreadable file,
    which is removed (the program is then compiled, or loaded from JAX's compilation
    cache, again)."""
    import pickle

    from jax.experimental import serialize_executable

    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as error:  # unreadable: the program is made again, and said so
        warnings.warn(f"{path}: compiled program not readable ({error.strerror}); "
                      "loading the program again", stacklevel=5)
        return None
    try:
        head, _, blob = data.partition(b"\n")
        by_id = {d.id: d for d in jax.devices()}  # the file's name holds this process's
        devices = [by_id[i] for i in json.loads(head)["devices"]]
        in_tree, out_tree, serialized = pickle.loads(zlib.decompress(blob))
        return serialize_executable.deserialize_and_load(serialized, in_tree, out_tree,
                                                         execution_devices=devices)
    except Exception as error:  # a truncated or foreign file: errorlab's own, removed
        _discard(path, f"{path}: unreadable compiled program ({type(error).__name__}); "
                 "removed, loading the program again", stacklevel=6)
        return None


def _arguments(static_argnums, static, dynamic):
    statics, dyn = iter(static), iter(dynamic)
    return [next(statics) if i in static_argnums else next(dyn)
            for i in range(len(static) + len(dynamic))]


# The output tree's node types (NamedTuples, pytree dataclasses) are written in front of
# the program so that a fresh process can register them for deserialisation.
_REGISTERED: set = set()


def _node_types(treedef, found: dict) -> dict:
    kind = treedef.node_data()
    if kind is not None and kind[0] not in (tuple, list, dict, type(None)):
        cls = kind[0]
        found[f"{cls.__module__}:{cls.__qualname__}"] = cls
    for child in treedef.children():
        _node_types(child, found)
    return found


def _register(path: str, cls=None) -> None:
    if path in _REGISTERED:
        return
    from jax import export

    if cls is None:
        module, qualname = path.split(":")
        cls = importlib.import_module(module)
        for part in qualname.split("."):
            cls = getattr(cls, part)
    if dataclasses.is_dataclass(cls):
        export.register_pytree_node_serialization(
            cls, serialized_name=path,
            serialize_auxdata=lambda aux: json.dumps(list(aux)).encode(),
            deserialize_auxdata=lambda data: tuple(json.loads(data)))
    else:
        export.register_namedtuple_serialization(cls, serialized_name=path)
    _REGISTERED.add(path)


# The fields of ``jax.export.Exported`` that the digest hashes (by their repr; none holds
# an address), and those it does not: the serialized module (hashed as its text without
# source locations), the function's name (always "flat", below) and the VJP's closure.
# tests/test_traced.py requires every field to be in one of the two, so a field a later
# JAX adds is placed here by hand.
_HASHED = ("in_tree", "in_avals", "out_tree", "out_avals", "_has_named_shardings",
           "_in_named_shardings", "_out_named_shardings", "in_shardings_hlo",
           "out_shardings_hlo", "nr_devices", "platforms", "ordered_effects",
           "unordered_effects", "disabled_safety_checks", "calling_convention_version",
           "module_kept_var_idx", "uses_global_constants")
_UNHASHED = frozenset({"mlir_module_serialized", "fun_name", "_get_vjp"})


def program_digest(exported) -> str:
    """A hash of an exported program itself: its StableHLO without source locations, the
    other fields of the ``Exported`` its call is lowered from (``_HASHED``: which flat
    arguments the module keeps, ``module_kept_var_idx``, since a program that reads
    another argument of the same shape has the same text; its trees, avals, shardings,
    device count, platforms, effects, calling convention), the full names of its output's
    node classes (the trees show only their bare names) and the JAX version. Two keys
    whose programs agree (a change of errorlab's code elsewhere, or one that only moves
    lines) share one compiled code (``*.xla``), which is named by this hash and by what
    compiles it (``_xla_digest``)."""
    from jax.interpreters import mlir

    try:
        with mlir.make_ir_context():
            text = exported.mlir_module(serialized=False).operation.get_asm(
                enable_debug_info=False)
    except (AttributeError, TypeError):
        # a JAX without these (older than the one errorlab is tested on): the text with
        # its source locations, so a moved line makes another compiled program (more
        # compiling after an edit)
        text = exported.mlir_module()
    h = hashlib.sha256(f"{jax.__version__}|{text}".encode())
    for name in _HASHED:
        h.update(f"|{name}={getattr(exported, name, None)!r}".encode())
    h.update(f"|classes={sorted(_node_types(exported.out_tree, {}))}".encode())
    return h.hexdigest()[:32]


def _head(path: Path) -> dict | None:
    """The first line of a traced program's file (its output's node types and its
    program's digest), or None: no file, or not one this errorlab wrote."""
    try:
        with path.open("rb") as f:
            head = json.loads(f.readline())
    except (OSError, ValueError):
        return None
    return head if isinstance(head, dict) else None


def _checked_digest(head: dict | None) -> str | None:
    """The program digest a head line names, if it is one (32 hex digits: it becomes
    part of a file name)."""
    digest = head.get("program") if isinstance(head, dict) else None
    return digest if isinstance(digest, str) and re.fullmatch(r"[0-9a-f]{32}", digest) else None


def _kept_digest(path: Path) -> str | None:
    return _checked_digest(_head(path))


def _load_or_export(path: Path, fun, static_argnums, static, treedef, leaves):
    """The exported program kept at ``path`` (traced and written there when missing or
    unreadable) and its ``program_digest``."""
    from jax import export

    if path.exists():
        data = path.read_bytes()
        head, _, blob = data.partition(b"\n")
        try:
            head = json.loads(head)
            for type_path in head["types"]:
                _register(type_path)
            program = export.deserialize(bytearray(blob))
            _mark_used(path)
            # a head without a digest (none this errorlab writes): the digest of the
            # program as read back, whose shardings fields are filled where a fresh
            # export's are None, so at worst another compiled code (a cache miss)
            return program, _checked_digest(head) or program_digest(program)
        except Exception as error:  # a truncated or foreign file: export it again, say so
            warnings.warn(f"{path}: unreadable traced program ({type(error).__name__}); "
                          "tracing again", stacklevel=4)

    def flat(*flat_leaves):
        dynamic = jax.tree_util.tree_unflatten(treedef, flat_leaves)
        return fun(*_arguments(static_argnums, static, dynamic))

    program = export.export(jax.jit(flat))(*leaves)
    types = _node_types(program.out_tree, {})
    for type_path, cls in types.items():
        _register(type_path, cls)
    digest = program_digest(program)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        head = json.dumps({"types": sorted(types), "program": digest})
        tmp.write_bytes(head.encode() + b"\n" + program.serialize())
        tmp.replace(path)  # another process may write the same program: the last stays
    except OSError as error:  # a read-only or full cache folder: traced again next time
        _discard(tmp, f"{path}: traced program not kept ({type(error).__name__}: {error})",
                 stacklevel=5)
    return program, digest
