"""Package attributes imported on first use (PEP 562): a package's ``__getattr__``.

errorlab's packages import nothing heavy: the command line configures XLA before JAX
starts, and the figure-writing workers import no JAX at all (``report.saving``)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from importlib import import_module


def lazy_getattr(namespace: dict, module_of: Mapping[str, str],
                 aliases: Mapping[str, str] | None = None) -> Callable:
    """A module ``__getattr__`` that imports ``module_of[name]`` on first use and keeps
    its attribute (named ``aliases.get(name, name)`` there) in ``namespace``."""
    aliases = aliases or {}

    def __getattr__(name: str):
        if name in module_of:
            value = getattr(import_module(module_of[name]), aliases.get(name, name))
            namespace[name] = value
            return value
        raise AttributeError(f"module {namespace['__name__']!r} has no attribute {name!r}")

    return __getattr__
