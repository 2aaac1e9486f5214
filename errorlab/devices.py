"""How errorlab asks XLA to run, before JAX starts: one CPU device per core, and XLA's
loop emitters for its CPU code.

XLA's CPU backend runs a fused elementwise loop on one thread, so errorlab splits
each Monte Carlo chunk across one host "device" per core (``montecarlo`` shards the
block index). Results do not depend on the device count (the draws are keyed by
block, and statistics are reduced on the host).

XLA (jaxlib 0.10) compiles each fused loop to CPU code through one of two emitters: the
newer MLIR "fusion emitters" (its default) or the older loop emitters
(``--xla_cpu_use_fusion_emitters=false``). errorlab asks for the older ones: most of a
cold run is compilation, and on the 2-core machine they compiled paper_validation's model
chunk in 2.7 s against 4.2 s and its Jacobian in 2.3-2.7 s against 5.3-6.1 s, the
programs then running as fast (README, "Runs that start fast"). The two emitters'
results differ in the last bits (their code contracts and orders operations
differently: up to 2e-14 in the model chunk's errors, mm or deg), so the flag is the
same everywhere errorlab computes: the command line, the tests, the cluster workers
(``emitter_flag_in_effect``; a worker with other emitters is refused).

Call ``configure_xla`` before the first ``import jax``; the command line does. Flags the
user already gives in ``XLA_FLAGS`` win.
"""

from __future__ import annotations

import os
import sys
from importlib.metadata import PackageNotFoundError, version

_DEVICES_FLAG = "--xla_force_host_platform_device_count"
_EMITTER_FLAG = "--xla_cpu_use_fusion_emitters"
# The jaxlib releases whose XLA has the flag and was measured with it; XLA aborts the
# process on a flag it does not know, so others run with XLA's default emitters.
_EMITTER_JAXLIB = ((0, 10), (0, 11))


def _jaxlib_release() -> tuple[int, int] | None:
    try:
        parts = version("jaxlib").split(".")
        return int(parts[0]), int(parts[1])
    except (PackageNotFoundError, ValueError, IndexError):
        return None


def loop_emitters_known() -> bool:
    """Whether the installed jaxlib is one whose XLA takes the loop-emitter flag."""
    release = _jaxlib_release()
    return release is not None and _EMITTER_JAXLIB[0] <= release < _EMITTER_JAXLIB[1]


def jaxlib_note() -> str:
    """Why this process compiles with XLA's default emitters (an untested jaxlib)."""
    release = _jaxlib_release()
    lo, hi = _EMITTER_JAXLIB
    return (f"jaxlib {'.'.join(map(str, release)) if release else '(not found)'} is not one "
            f"errorlab measured XLA's loop emitters on ({lo[0]}.{lo[1]}.x): compiling with "
            "XLA's default emitters (slower to compile; the same numbers to rounding)")


def compiler_flags() -> str:
    """The emitter flag errorlab gives XLA on this jaxlib (empty on untested ones)."""
    return f"{_EMITTER_FLAG}=false" if loop_emitters_known() else ""


def emitter_flag_in_effect() -> str:
    """The emitter flag in this process's ``XLA_FLAGS`` ("" : XLA's default), for the
    processes that must compute the same bits (cluster workers)."""
    for flag in os.environ.get("XLA_FLAGS", "").split():
        if flag.startswith(_EMITTER_FLAG):
            return flag
    return ""


def configure_xla(n_devices: int | None = None) -> bool:
    """Ask XLA for ``n_devices`` (default: usable cores) CPU devices and the loop
    emitters, unless ``XLA_FLAGS`` already sets them; False if JAX is already imported
    (too late: nothing is changed)."""
    if "jax" in sys.modules:
        return False
    flags = os.environ.get("XLA_FLAGS", "").split()
    flags += [] if _EMITTER_FLAG in " ".join(flags) else compiler_flags().split()
    if _DEVICES_FLAG not in " ".join(flags):
        if n_devices is None:
            n_devices = (len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                         else os.cpu_count())
        if n_devices and n_devices > 1:
            flags.append(f"{_DEVICES_FLAG}={int(n_devices)}")
    if flags:
        os.environ["XLA_FLAGS"] = " ".join(flags)
    return True


def sharding_for(n_rows: int):
    """A sharding that splits a leading axis of n_rows over the devices, or None."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.devices()
    if len(devices) < 2 or n_rows % len(devices):
        return None
    return NamedSharding(Mesh(devices, ("d",)), PartitionSpec("d"))
