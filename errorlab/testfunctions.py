"""Analytic benchmark functions for validating sensitivity and propagation code.

References
----------
.. [1] T. Ishigami, T. Homma, "An importance quantification technique in uncertainty analysis
   for computer models", Proc. ISUMA'90, 398-403, 1990.
.. [2] A. Saltelli, K. Chan, E. M. Scott (eds.), *Sensitivity Analysis*, Wiley, 2000, sec. 2.9.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["AnalyticIndices", "ishigami", "ishigami_indices", "ishigami_partial_variances"]


class AnalyticIndices(NamedTuple):
    """Analytic Sobol' indices: ``first`` (:math:`S_i`) and ``total`` (:math:`S_{T,i}`)."""

    first: np.ndarray
    total: np.ndarray


def ishigami(x: np.ndarray, a: float = 7.0, b: float = 0.1) -> np.ndarray:
    """Ishigami function.

    .. math:: f(x) = \\sin x_1 + a \\sin^2 x_2 + b\\, x_3^4 \\sin x_1,
              \\qquad x_i \\sim U(-\\pi, \\pi) \\text{ independent.}

    Parameters
    ----------
    x : array_like
        Shape ``(..., 3)``, nominally in :math:`[-\\pi, \\pi]^3`.
    a, b : float, optional
        Coefficients (the classic choice is ``a=7, b=0.1``).

    Returns
    -------
    numpy.ndarray
        Shape ``x.shape[:-1]``.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.shape[-1] != 3:
        raise ValueError(f"ishigami needs x[..., 3], got shape {x.shape}")
    x1, x2, x3 = x[..., 0], x[..., 1], x[..., 2]
    return np.sin(x1) + a * np.sin(x2) ** 2 + b * x3**4 * np.sin(x1)


def ishigami_partial_variances(a: float = 7.0, b: float = 0.1) -> dict[str, float]:
    """Closed-form ANOVA partial variances of the Ishigami function.

    Write :math:`f = \\sin x_1 (1 + b x_3^4) + a \\sin^2 x_2` with :math:`x_i \\sim U(-\\pi,\\pi)`
    and use :math:`E\\sin x = 0`, :math:`E\\sin^2 x = 1/2`, :math:`E\\sin^4 x = 3/8`,
    :math:`E x^4 = \\pi^4/5`, :math:`E x^8 = \\pi^8/9`.  Then

    .. math::

        V_1 &= V[E(f|x_1)] = \\tfrac12 (1 + b\\pi^4/5)^2
             = \\tfrac12 + \\tfrac{b\\pi^4}{5} + \\tfrac{b^2\\pi^8}{50}, \\\\
        V_2 &= a^2 V(\\sin^2 x_2) = a^2 (3/8 - 1/4) = a^2/8, \\\\
        V_3 &= 0 \\quad (E(f|x_3) \\text{ is constant}), \\\\
        V_{13} &= E[\\sin^2 x_1 (1 + b x_3^4)^2] - V_1
               = b^2\\pi^8 (\\tfrac1{18} - \\tfrac1{50}), \\\\
        V &= V_1 + V_2 + V_{13} = \\tfrac{a^2}{8} + \\tfrac{b\\pi^4}{5}
            + \\tfrac{b^2\\pi^8}{18} + \\tfrac12,

    and all other partial variances vanish.

    Returns
    -------
    dict of str to float
        Keys ``V1, V2, V3, V12, V13, V23, V123, V``.
    """
    e_sin2, e_sin4 = 0.5, 3.0 / 8.0
    e_x4, e_x8 = np.pi**4 / 5.0, np.pi**8 / 9.0
    # Moments of the x1-x3 product term; computed from the uniform moments rather than typed
    # in, so a changed (a, b) cannot drift from the derivation above.
    e_g = 1.0 + b * e_x4  # E[1 + b x3^4]
    e_g2 = 1.0 + 2.0 * b * e_x4 + b**2 * e_x8  # E[(1 + b x3^4)^2]
    v1 = e_sin2 * e_g**2
    v2 = a**2 * (e_sin4 - e_sin2**2)
    v13 = e_sin2 * e_g2 - v1
    return {
        "V1": float(v1),
        "V2": float(v2),
        "V3": 0.0,
        "V12": 0.0,
        "V13": float(v13),
        "V23": 0.0,
        "V123": 0.0,
        "V": float(v1 + v2 + v13),
    }


def ishigami_indices(a: float = 7.0, b: float = 0.1) -> AnalyticIndices:
    """Analytic first-order and total Sobol' indices of :func:`ishigami`.

    From :func:`ishigami_partial_variances`: :math:`S_i = V_i/V`,
    :math:`S_{T,1} = (V_1 + V_{13})/V`, :math:`S_{T,2} = V_2/V`, :math:`S_{T,3} = V_{13}/V`.
    For ``a=7, b=0.1``: :math:`S \\approx (0.3139, 0.4424, 0)` and
    :math:`S_T \\approx (0.5576, 0.4424, 0.2437)`.

    Returns
    -------
    AnalyticIndices
        ``first`` and ``total``, each of shape ``(3,)``.
    """
    p = ishigami_partial_variances(a, b)
    v = p["V"]
    first = np.array([p["V1"], p["V2"], p["V3"]]) / v
    total = (
        np.array(
            [
                p["V1"] + p["V12"] + p["V13"] + p["V123"],
                p["V2"] + p["V12"] + p["V23"] + p["V123"],
                p["V3"] + p["V13"] + p["V23"] + p["V123"],
            ]
        )
        / v
    )
    return AnalyticIndices(first=first, total=total)
