"""Errors that the CLI reports as one line (exit status 2) instead of a traceback."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input from a user: a file, key or value that is not allowed.

    The message names the file (if any), the key, the value and what is allowed.
    """


class GeometryError(ValueError):
    """A geometry that cannot be planned (reported, never turned into NaN)."""
