"""``errorlab check STUDY``: validate a study and print it resolved, as errorlab will run
it (every default filled in, a left eye mirrored), with the compiled shapes and the
estimated run time. Nothing is written: no result, no compilation cache."""

from __future__ import annotations

import argparse
import dataclasses
import math

import numpy as np


def _value(v) -> str:
    """A value as TOML writes it."""
    if isinstance(v, bool | np.bool_):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, tuple | list | np.ndarray):
        return "[" + ", ".join(_value(x) for x in np.asarray(v, dtype=object).tolist()) + "]"
    if v is None:
        return '"none"'
    if isinstance(v, float | np.floating):
        return f"{float(v):.10g}"
    return str(v)


def _fields(obj) -> dict:
    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}


def _scenario_lines(study) -> list:
    sc = study.scenario
    left = study.laterality == "left"
    out = ["[scenario]" + ("  # a left eye: the study's clock angles, side, trocar offsets "
                           "and kappa mirrored, as run (docs/model.md section 13)"
                           if left else "")]
    out.append(f"targets_deg = {_value(np.asarray(sc.targets_deg).round(10))}")
    out.append(f"centre_deg = {_value(np.asarray(sc.centre_deg).round(10))}")
    out.append(f"side = {sc.layout.side}")
    out.append(f"through_image = {_value(sc.through_image)}")
    out.append(f"compensate_kappa = {_value(sc.planner.compensate_kappa)}")
    sub = {"eye": {**_fields(sc.eye), "laterality": study.laterality},
           "image": {k: v for k, v in _fields(sc.image).items() if k in ("d_pixel", "fov_deg")},
           "trocars": {"ring_radius_mm": sc.layout.ring_radius_mm,
                       "offsets_deg": list(sc.layout.offsets_deg)},
           "planner": {k: v for k, v in _fields(sc.planner).items() if k != "compensate_kappa"},
           "robot": _fields(sc.robot), "instrument": _fields(sc.instrument)}
    for name, values in sub.items():
        out += ["", f"[scenario.{name}]"] + [f"{k} = {_value(v)}" for k, v in values.items()]
    return out


def _config_lines(config, prefix: str = "") -> list:
    """A kind's typed config as `key = value` lines (nested NamedTuples flattened)."""
    if config is None:
        return []
    items = config._asdict().items() if hasattr(config, "_asdict") else (
        vars(config).items() if hasattr(config, "__dict__") else [("value", config)])
    out = []
    for k, v in items:
        if hasattr(v, "_asdict") and not hasattr(v, "label"):
            out += _config_lines(v, f"{prefix}{k}.")
        elif isinstance(v, tuple | list) and v and hasattr(v[0], "label"):
            out += [f"{prefix}{k} = {_value([x.label for x in v])}"]
        else:
            out.append(f"{prefix}{k} = {_value(v)}")
    return out


def resolved_lines(study) -> list:
    """The study as errorlab runs it, as TOML-like lines."""
    out = [f"# {study.path}, resolved: every key errorlab uses, defaults filled in", "",
           "[study]", f"name = {_value(study.name)}", f"kind = {_value(study.kind)}",
           f"description = {_value(study.description)}", ""]
    out += _scenario_lines(study)
    if study.sources:
        out += ["", "[sources]"]
        for n, s in study.sources.items():
            extra = (f", cost {s.cost:g}" if s.cost_given else "") + (
                f", floor {s.floor:g}" if s.floor else "")
            out.append(f"{n} = {_value(s.distribution.describe() + extra)}  "
                       f"# SD {s.distribution.sd_equivalent:.4g}")
    if study.correlation is not None:
        out += ["", "[correlation]", f"sources = {_value(list(study.correlation.names))}",
                f"matrix = {_value(np.asarray(study.correlation.matrix))}"]
    if study.analysis:
        out += ["", "[analysis]"] + [f"{k} = {_value(v)}" for k, v in study.analysis.items()]
    cfg = _config_lines(study.config)
    if cfg:
        out += ["", f"# the {study.kind} kind's own settings, as parsed"] + cfg
    return out


def cost_lines(study) -> list:
    from ..study.limits import ROWS_PER_S

    cost = study.analysis_kind.estimate(study)
    seconds = cost.evaluations / ROWS_PER_S
    out = ["", "# what a run needs"]
    shapes = getattr(cost, "shapes", "") or ""
    if shapes:
        out.append(f"# compiled shapes: {shapes}")
    out.append(f"# model evaluations (sample x target): {cost.evaluations:,}")
    out.append(f"# memory held at once: {cost.memory_bytes / 2**20:,.0f} MiB "
               f"({cost.memory_what})")
    out.append(f"# estimated run time: about {max(1, math.ceil(seconds)):,} s of evaluation "
               f"(at {ROWS_PER_S:.0e} evaluations per second, the 2-core machine's rate), "
               "plus compilation (typically 10-60 s there)")
    return out


def cmd_check(args) -> int:
    from ..study import load_study

    study = load_study(args.study, allow_long=args.allow_long)
    for note in study.notes:
        print(f"# note: {note}")
    print("\n".join(resolved_lines(study) + cost_lines(study)))
    print(f"\n# {study.path}: valid; nothing was written")
    return 0


def add_parser(sub) -> argparse.ArgumentParser:
    s = sub.add_parser("check", help="validate a study and print it resolved (every default, "
                       "compiled shapes, estimated run time); writes nothing")
    s.add_argument("study", help="study TOML file")
    s.add_argument("--allow-long", action="store_true",
                   help="accept a study estimated to take more than 30 minutes")
    s.set_defaults(func=cmd_check)
    return s
