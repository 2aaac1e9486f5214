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

from ...lazy import lazy_getattr

_NAMES = {
    "calibration": ("plot_marginal", "posterior_figure"),
    "convergence": ("convergence_figure", "plot_convergence"),
    "design": ("design_map_figure", "plot_design_path", "plot_design_points",
               "plot_variable_path"),
    "distributions": ("distributions_figure", "plot_histogram", "rebin_histogram"),
    "fundus": ("PROJECTION", "fundus_figure", "plot_fundus_map", "plot_landing_ellipses"),
    "predictive": ("plot_predictive", "predictive_figure"),
    "sensitivity": ("plot_sobol", "plot_tornado", "plot_variance_shares",
                    "select_sobol_sources", "sobol_figure", "tornado_figure",
                    "variance_figure"),
    "style": ("COLUMN_WIDTH_IN", "DPI", "NOISE", "STYLE", "new_figure", "output_label",
              "png_width_px", "save_figure", "source_label"),
    "sweep": ("plot_slopes", "plot_sweep", "plot_visible_sweep",
              "slopes_figure", "sweep_figure", "sweep_legend_handles", "visible_sweep_figure"),
    "tolerance": ("FLAT_P", "SPEC_COLOURS", "allocation_factor", "allocation_figure",
                  "flat_sources", "plot_allocation", "plot_probability", "probability_figure",
                  "spec_colour", "unallocated_sources"),
}
_MODULE_OF = {name: module for module, names in _NAMES.items() for name in names}


__getattr__ = lazy_getattr(globals(), {n: f"{__name__}.{m}" for n, m in _MODULE_OF.items()})


def __dir__():
    return sorted(list(globals()) + list(_MODULE_OF))


__all__ = sorted(_MODULE_OF)
