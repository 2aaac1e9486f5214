"""``python -m errorlab.cli``: the ``errorlab`` command."""

from . import entry

entry()
