"""Figures of a study, one module per plot family: ``plot_x(data..., ax=None) -> Axes``
for a panel and ``x_figure(...) -> Figure`` for the composed figures the report writes.

Plotting is kept apart from computation: every function takes numbers a study kind has
already computed (histogram counts, fitted lines, indices, ...) and only draws them.
With ``ax=None`` a new figure sized for a journal column (``COLUMN_WIDTH_IN`` = 3.5 in)
is made; an existing Axes is drawn into instead. ``style`` holds what every family
shares (``save_figure``, labels, colours).

The names below load their module (and matplotlib) on first use, so reading and
checking a study never imports matplotlib.
"""

from importlib import import_module

_NAMES = {
    "calibration": ("plot_marginal", "posterior_figure"),
    "convergence": ("convergence_figure", "plot_convergence"),
    "distributions": ("distributions_figure", "plot_histogram", "rebin_histogram"),
    "fundus": ("plot_fundus_map",),
    "predictive": ("plot_predictive", "predictive_figure"),
    "sensitivity": ("plot_sobol", "plot_tornado", "select_sobol_sources", "sobol_figure",
                    "tornado_figure"),
    "style": ("COLUMN_WIDTH_IN", "DPI", "NOISE", "STYLE", "new_figure", "output_label",
              "png_width_px", "save_figure", "source_label"),
    "sweep": ("plot_sweep", "sweep_figure", "sweep_legend_handles"),
    "tolerance": ("plot_allocation", "plot_tolerance_curves"),
}
_MODULE_OF = {name: module for module, names in _NAMES.items() for name in names}


def __getattr__(name: str):
    if name in _MODULE_OF:
        value = getattr(import_module(f"{__name__}.{_MODULE_OF[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_MODULE_OF))


__all__ = sorted(_MODULE_OF)
