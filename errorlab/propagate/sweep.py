"""One-at-a-time sweeps (the seed's protocol, Discussion, Fig. errorsourse).

Each source in turn is set to each value of its sweep (all others zero), the workflow
is planned and executed, and a least-squares line error = slope * input + intercept
is fitted per source, target and joint (``errorlab.seed.findings`` reads the seed's
findings off the slopes).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import jax
import numpy as np

from ..model.scene import PERTURBATION_FIELDS
from ..model.workflow import Scenario
from ..outputs import JOINTS, OUTPUT_NAMES
from ..sources import get_source
from .problem import Problem

if TYPE_CHECKING:  # pandas is imported where it is used (0.4 s at start-up)
    import pandas as pd

def run_sweep(scenario: Scenario, sweeps: dict) -> pd.DataFrame:
    """Long table: source, value, target, theta_deg, phi_deg and every output."""
    import pandas as pd

    rows, names, values = [], [], []
    for name, vals in sweeps.items():
        get_source(name)
        for v in vals:
            x = np.zeros(len(PERTURBATION_FIELDS))
            x[PERTURBATION_FIELDS.index(name)] = v
            rows.append(x)
            names.append(name)
            values.append(float(v))
    xs = jax.device_put(np.array(rows))  # put, not converted: no program of its own
    p = Problem(scenario, {})
    outs = np.asarray(p.evaluate_jit(xs).outputs)  # (n, T, K)
    t = np.asarray(scenario.targets_deg)
    frames = []
    for j in range(outs.shape[1]):
        d = {"source": names, "value": values, "target": j, "theta_deg": t[j, 0],
             "phi_deg": t[j, 1]}
        d.update({k: outs[:, j, i] for i, k in enumerate(OUTPUT_NAMES)})
        frames.append(pd.DataFrame(d))
    return pd.concat(frames, ignore_index=True)


def fit_lines(table: pd.DataFrame, outputs=JOINTS) -> pd.DataFrame:
    """Least-squares line per (source, target, output): slope, intercept, R^2, and the
    largest deviation from the line (a measure of nonlinearity)."""
    import pandas as pd

    out = []
    for (src, tgt), g in table.groupby(["source", "target"], sort=False):
        x = g["value"].to_numpy()
        for k in outputs:
            y = g[k].to_numpy()
            slope, intercept = np.polyfit(x, y, 1)
            resid = y - (slope * x + intercept)
            ss = np.sum((y - y.mean()) ** 2)
            # a joint the source does not move (|y| ~ 1e-16) is fitted exactly by a
            # flat line: R^2 = 1 rather than the ratio of two rounding errors
            flat = np.max(np.abs(y - y.mean())) < 1e-9
            r2 = 1.0 if flat else 1.0 - np.sum(resid**2) / ss
            if flat:
                slope = 0.0
            out.append({"source": src, "target": tgt, "output": k, "slope": slope,
                        "intercept": intercept, "r2": r2,
                        "max_deviation": float(np.max(np.abs(resid)))})
    return pd.DataFrame(out)
