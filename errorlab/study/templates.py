"""``errorlab new KIND``: a commented study template for each kind, a valid study that
runs as it is (small sample counts), with every other key of the tables the kind reads
listed as a comment at its default, with its meaning and what is allowed.

The keys come from the schema (``SCHEMA`` and the kinds' tables), so a template cannot
name a key the parser refuses; what each kind needs besides the defaults (a sweep's
values, a map's grid) is in ``REQUIRED``.
"""

from __future__ import annotations

import textwrap

from ..schema import Field, Records, doc_value

TARGETS = "[[170, 0], [170, 90], [170, 180], [170, 270]]"
SOURCES = ("robot_alignment_z_deg", "instrument_offset_x_mm", "trocar_roll_deg",
           "trocar_yaw_deg", "eye_radius_mm")
# What each built-in kind needs set for a quick run, by table ({table: {key: TOML value}}).
REQUIRED = {
    "montecarlo": {"analysis": {"samples": "4096", "seed": "0"}},
    "linear": {},
    "sweep": {"sweep": {"trocar_roll_deg": "[-2, -1, 0, 1, 2]",
                        "trocar_yaw_deg": "[-2, -1, 0, 1, 2]",
                        "instrument_offset_x_mm": "[-0.5, -0.25, 0, 0.25, 0.5]"}},
    "sobol": {"analysis": {"samples": "1024", "seed": "0", "bootstrap": "50"}},
    "tolerance": {"analysis": {"samples": "4096", "seed": "0"},
                  "tolerance": {"output": '"tip_error_mm"', "limit": "1.0",
                                "probability": "0.9", "verify_samples": "4096",
                                "conditional": '["trocar_roll_deg"]'}},
    "map": {"analysis": {"samples": "256", "seed": "0"},
            "map": {"theta_max_deg": "30", "theta_step_deg": "10", "phi_step_deg": "45"}},
    "calibration": {"calibration": {"experiment": '"function5"', "chains": "2",
                                    "warmup": "100", "samples": "200",
                                    "predictive_draws": "100"},
                    "parameters.alignment_sd_deg": {"kind": '"sd"',
                                                    "source": '"robot_alignment_z_deg"',
                                                    "prior": '"halfnormal"', "sd": "2.0"}},
    "design": {"design": {"samples": "256", "verify_samples": "4096", "iterations": "5"},
               "design.variables": {"trocars.ring_radius_mm": "[8.3, 9.0]"},
               "design.objective": {"measure": '"probability"',
                                    "outputs": '["tip_error_mm"]', "limits": "[1.0]"}},
}


def _comment(text: str, width: int = 88) -> list:
    return textwrap.wrap(text, width, initial_indent="# ", subsequent_indent="# ")


def _field_lines(key: str, f: Field, given: dict, table: str = "") -> list:
    if key in given:
        return [f"{key} = {given[key]}  # {f.meaning}"]
    if isinstance(f, Records):
        return [f"# [[{table}.{key}]]: {f.meaning} ({f.allowed()})"]
    default = "..." if f.default is None else doc_value(f.default).replace("`", "")
    return [f"# {key} = {default}  # {f.meaning} (allowed: {f.doc_allowed()})"]


def _table(name: str, fields: dict, given: dict, req: dict | None = None) -> list:
    """The table with the keys in ``given`` set and the others as comments (the header
    too, when nothing is set: an optional table). A field that is itself a table of
    fields (``[parameters.NAME]``, ``[design.variables]``) follows as its own table,
    filled from ``req`` where the kind needs it set (``REQUIRED``, keyed by its full
    name; ``NAME`` a placeholder for the user's own names)."""
    req = req or {}
    plain = {k: f for k, f in fields.items() if not isinstance(f, dict)}
    out = ["", f"[{name}]" if given else f"# [{name}]"] if plain or given else []
    for key, f in plain.items():
        out += _field_lines(key, f, given, name)
    out += [f"{k} = {v}" for k, v in given.items() if k not in fields]
    for key, sub in fields.items():
        if not isinstance(sub, dict):
            continue
        sub_name = f"{name}.{key}"
        filled = {k: v for k, v in req.items() if k.startswith(f"{name}.")
                  and (k == sub_name or key == "NAME")}
        if not filled:
            out += _table(sub_name, sub, {}, req)
        for full, values in filled.items():
            out += _table(full, sub, values, req)
    return out


def template(kind: str) -> str:
    """The commented template of study kind ``kind``."""
    from ..analyses.interface import get
    from . import SCHEMA
    from .sourcespecs import CORRELATION_SCHEMA

    k = get(kind)
    req = REQUIRED.get(kind, {})
    out = _comment(f"A study of kind {kind}: {k.summary_line}. Run it with `errorlab run "
                   f"THIS.toml`; `errorlab check THIS.toml` prints it resolved. Commented "
                   "keys show their defaults (the README has the table of every key).")
    out += ["", "[study]", f'name = "my_{kind}"', f'kind = "{kind}"',
            f'description = "A {kind} study made from the template."']
    sc = {"targets_deg": TARGETS, "centre_deg": "[180, 0]"}
    for section, fields in SCHEMA.items():
        if section == "scenario":
            out += _table(section, fields, sc)
        elif section.startswith("scenario."):
            out += [line if line.startswith("#") or not line else "# " + line
                    for line in _table(section, fields, {})]
    if "sources" in k.uses:
        out += ["", "[sources]"] + _comment(
            'Names from `errorlab sources`; NAME = "default" takes the documented default, '
            "or a table: distribution = normal | uniform | truncnormal | fixed, with mean, "
            "sd, low, high or value (in the source's unit)"
            + ("; cost and floor for the allocation." if "sources.floor" in k.shared
               else "."))
        out += [f'{n} = "default"' for n in SOURCES]
        out += ["# [sources.joint_offset_theta2_deg]", "# sd = 0.2"]
    if "correlation" in k.uses:
        out += [""] + [f"# [correlation] {key}: {f.meaning}"
                       for key, f in CORRELATION_SCHEMA.items()]
    analysis = SCHEMA["analysis"]
    keys = {a: f for a, f in analysis.items() if a in k.analysis_keys}
    if keys:
        out += _table("analysis", keys, req.get("analysis", {}))
    for name, fields in k.tables.items():
        if "." in name and name.split(".")[0] in k.tables:
            continue  # a sub-table, written with its parent's table below
        if fields:
            subs = {t[len(name) + 1:]: f for t, f in k.tables.items()
                    if t.startswith(f"{name}.") and f}
            out += _table(name, {**fields, **subs}, req.get(name, {}), req)
        elif name in req:
            out += ["", f"[{name}]"] + [f"{a} = {v}" for a, v in req[name].items()]
    return "\n".join(out) + "\n"
