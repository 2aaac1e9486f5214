"""Frozen dataclasses registered as JAX pytrees.

Array-valued fields are pytree leaves (so parameters can be traced, vmapped and
differentiated); fields declared with ``static_field()`` are part of the tree
structure (hashable configuration such as a method name or the trocar side).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax


def static_field(**kwargs: Any) -> Any:
    """A dataclass field that is static (not a leaf) in the pytree."""
    metadata = dict(kwargs.pop("metadata", {}))
    metadata["static"] = True
    return dataclasses.field(metadata=metadata, **kwargs)


def pytree_dataclass(cls: type) -> type:
    """Make ``cls`` a frozen dataclass and register it with JAX."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = [field.name for field in fields if not field.metadata.get("static", False)]
    meta = [field.name for field in fields if field.metadata.get("static", False)]
    jax.tree_util.register_dataclass(cls, data_fields=data, meta_fields=meta)
    return cls


def replace(obj: Any, **changes: Any) -> Any:
    """``dataclasses.replace`` re-exported so callers need one import."""
    return dataclasses.replace(obj, **changes)
