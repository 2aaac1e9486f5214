"""Use every CPU core: XLA runs one device per core when asked before JAX starts.

XLA's CPU backend runs a fused elementwise loop on one thread, so errorlab splits
each Monte Carlo chunk across one host "device" per core (``montecarlo`` shards the
block index). Call ``configure_host_devices`` before the first ``import jax``; the
command line does. Results do not depend on the device count (the draws are keyed
by block, and statistics are reduced on the host).
"""

from __future__ import annotations

import os
import sys

_FLAG = "--xla_force_host_platform_device_count"


def configure_host_devices(n: int | None = None) -> bool:
    """Ask XLA for ``n`` (default: usable cores) CPU devices; False if too late."""
    if "jax" in sys.modules:
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    if _FLAG in flags:
        return True
    if n is None:
        n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if n and n > 1:
        os.environ["XLA_FLAGS"] = (flags + f" {_FLAG}={int(n)}").strip()
    return True


def sharding_for(n_rows: int):
    """A sharding that splits a leading axis of n_rows over the devices, or None."""
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = jax.devices()
    if len(devices) < 2 or n_rows % len(devices):
        return None
    return NamedSharding(Mesh(devices, ("d",)), PartitionSpec("d"))
