"""``[calibrated]``: a study's sources at a calibration's posterior, so that "what
tolerance do we need" rests on a budget that reproduces the measurements.

``summary_json`` names the ``summary.json`` of a ``kind = "calibration"`` result. Each of
its parameters sets the sources it was fitted on, at its posterior mean, the way the
calibration's likelihood applied it (``propagate.inference.source_moments``): a
``scale`` sets each of its sources' SD to the factor times the SD the calibration study
gave the source (whatever this study's own [sources] say), an ``sd`` sets the source's
SD, a ``mean`` moves the source so that its expectation is the value; each keeps the
shape of its distribution in this study. This
is a plug-in of the posterior mean: the posterior uncertainty of the magnitudes is not
propagated (a study that needs it runs over posterior draws itself). A calibration that
did not converge (R-hat > 1.01) is refused.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from ..errors import InputError
from ..schema import Text, check_table, shown_text
from .sourcespecs import SourceSpec

CALIBRATED = {
    "summary_json": Text("a calibration result's summary.json, relative to the study file: "
                         "its posterior means set the sources it fitted (plug-in; "
                         "docs/model.md 11a)", None),
}


def apply_calibrated(path: str, table, sources: dict, notes: list) -> dict:
    """``sources`` with the calibrated parameters of ``[calibrated]`` applied (``table``
    None: unchanged)."""
    if table is None:
        return sources
    given = check_table(path, "calibrated", table, CALIBRATED)
    value = given["summary_json"]
    if value is None:
        raise InputError(f"{path}: calibrated.summary_json is missing (allowed: the path of "
                         "a calibration result's summary.json)")
    key = f"{path}: calibrated.summary_json = {shown_text(value)}"
    file = Path(path).parent / value
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else "not JSON"
        raise InputError(f"{key}: cannot be read ({why}; allowed: the summary.json of an "
                         "errorlab calibration result)") from None
    block = data.get("calibration") if isinstance(data, dict) else None
    if not isinstance(block, dict) or not isinstance(block.get("parameters"), dict):
        raise InputError(f"{key}: not the summary of a calibration (allowed: the summary.json "
                         "of a study with kind = \"calibration\")")
    if block.get("converged") is not True:
        raise InputError(f"{key}: the calibration did not converge (R-hat > 1.01; allowed: a "
                         "converged calibration: run it with more warm-up or samples)")
    out = dict(sources)
    for name, p in block["parameters"].items():
        for src in p["sources"]:
            if src not in out:
                raise InputError(f"{key}: its parameter {name} sets {src}, which this "
                                 f"study's [sources] does not draw (allowed: add {src} to "
                                 "[sources])")
            base = data.get("sources", {}).get(src, {}).get("sd_equivalent")
            out[src] = _applied(key, name, p, out[src], base)
    notes.append(f"{path}: sources {', '.join(sorted(set(out) - _same(out, sources)))} at "
                 f"the posterior means of {value} (plug-in; their posterior uncertainty is "
                 "not propagated)")
    return out


def _same(new: dict, old: dict) -> set:
    return {n for n in new if new[n] is old.get(n)}


def _applied(key: str, name: str, p: dict, spec: SourceSpec, base) -> SourceSpec:
    d, v = spec.distribution, float(p["posterior_mean"])
    if p["kind"] in ("scale", "sd"):
        if d.sd_equivalent == 0.0:
            raise InputError(f"{key}: its parameter {name} sets the SD of a source fixed in "
                             "this study (allowed: a random source)")
        if p["kind"] == "scale":
            if not isinstance(base, int | float):
                raise InputError(f"{key}: its parameter {name} scales a source the summary "
                                 "gives no SD of (allowed: an errorlab calibration summary)")
            v = v * float(base)
        d = d.scaled(v / d.sd_equivalent)
    else:
        d = d.shifted(v - d.expectation)
    return dataclasses.replace(spec, distribution=d)
