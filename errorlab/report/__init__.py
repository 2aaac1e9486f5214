"""The report of a study: ``index.html``, ``index.md`` and ``figures/`` (PNG + PDF).

``write_report(out, study, header, result, tables, command)`` (``writer``) writes the
parts every study has around the sections of the study's kind (``Analysis.report``,
given a ``Page``, ``page``). Plotting lives in ``figures`` (one module per plot family),
the document model and its HTML and markdown rendering in ``html``, the sections several
kinds share in ``sections``, and ``saving`` writes the figures' files, in worker
processes while the report goes on.

The names below load their module on first use: the figure-saving workers import
``errorlab.report.figures`` (matplotlib only), not the document model and its imports.
"""

from ..lazy import lazy_getattr

_MODULE_OF = {"Page": "page", "write_report": "writer"}
__all__ = ["Page", "write_report"]


__getattr__ = lazy_getattr(globals(), {n: f"{__name__}.{m}" for n, m in _MODULE_OF.items()})


def __dir__():
    return sorted(__all__)
