"""``[sources]`` and ``[correlation]``: the distribution of every named error source,
checked against the values the model is valid for (``sources.value_range``), and the
Gaussian copula between them."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import InputError
from ..model.workflow import Scenario
from ..schema import (
    Field,
    Matrix,
    Names,
    as_table,
    check_table,
    is_number,
    reject,
    shown,
    suggest,
)
from ..sources import (
    REGISTRY,
    SCOPES,
    Correlation,
    Distribution,
    check_correlation,
    distribution_reach,
    value_range,
)
from .scenario import FUNCTION1_SOURCES, unused_without_image

CORRELATION_SCHEMA: dict[str, Field] = {
    "sources": Names("random sources of the study", options=tuple(REGISTRY), min_length=2,
                     max_length=len(REGISTRY), options_text="source names"),
    "matrix": Matrix("symmetric, unit diagonal, positive definite (a Gaussian copula)"),
}
DISTRIBUTION_KEYS = {"normal": ("mean", "sd"), "uniform": ("low", "high"),
                     "truncnormal": ("mean", "sd", "low", "high"), "fixed": ("value",)}


@dataclasses.dataclass(frozen=True)
class SourceSpec:
    distribution: Distribution
    cost: float = 1.0  # relative cost of tightening (tolerance.allocation = "cost")
    cost_given: bool = False
    floor: float = 0.0  # the smallest SD the source can be made (tolerance allocations)
    scope: str = "trial"  # session / trial / target: how often an experiment redraws it


def parse_sources(path: str, section: str, table, scenario: Scenario, kind) -> dict:
    """``{name: SourceSpec}`` of a sources table (``[sources]``, a variant's)."""
    return _sources(path, section, table, scenario, kind)


def _sources(path: str, section: str, table, scenario: Scenario, kind) -> dict:
    table = as_table(path, section, table, "a table of sources (names from "
                     "'errorlab sources')")
    if len(table) > len(REGISTRY):  # pragma: no cover - names are unique keys
        raise reject(path, section, list(table), "each source at most once")
    return {n: _source_spec(path, f"{section}.{n}", n, t, scenario, kind)
            for n, t in table.items()}


def _source_spec(path: str, key: str, name: str, table, scenario: Scenario,
                 kind) -> SourceSpec:
    if name not in REGISTRY:
        raise unknown_source(path, key, name)
    if name in FUNCTION1_SOURCES and not scenario.through_image:
        raise unused_without_image(path, key)
    cost = floor = None
    scope = REGISTRY[name].scope
    if table == "default":
        dist = REGISTRY[name].default
    else:
        table = as_table(path, key, table, 'a table {distribution = ..., ...} or "default"')
        given = dict(table)
        scope = given.pop("scope", scope)
        if not isinstance(scope, str) or scope not in SCOPES:
            raise reject(path, f"{key}.scope", scope, " / ".join(SCOPES) + " (how often an "
                         "experiment draws the source anew)")
        if given == {}:
            dist = REGISTRY[name].default  # only the scope given: the default distribution
            check_reach(path, key, name, dist, scenario)
            return SourceSpec(dist, 1.0, False, scope=scope)
        dkind = given.pop("distribution", "normal")
        if not isinstance(dkind, str) or dkind not in DISTRIBUTION_KEYS:
            raise reject(path, f"{key}.distribution", dkind, " / ".join(DISTRIBUTION_KEYS))
        cost = given.pop("cost", None)
        floor = given.pop("floor", None)
        if floor is not None:
            if "sources.floor" not in kind.shared:
                raise InputError(f"{path}: {key}.floor = {shown(floor)} is not used by kind = "
                                 f"{kind.kind} (allowed: only with a kind that allocates "
                                 "tolerances, e.g. tolerance; remove it)")
            if not is_number(floor) or floor < 0:
                raise reject(path, f"{key}.floor", floor,
                             f"a finite number >= 0 (an SD in {REGISTRY[name].unit})")
        if cost is not None:
            if "sources.cost" not in kind.shared:
                raise InputError(f"{path}: {key}.cost = {shown(cost)} is not used by kind = "
                                 f"{kind.kind} (allowed: only with a kind that allocates "
                                 "by cost, e.g. tolerance with allocation = cost; remove it)")
            if not is_number(cost) or cost <= 0:
                raise reject(path, f"{key}.cost", cost, "a finite number > 0")
        keys = DISTRIBUTION_KEYS[dkind]
        for k, v in given.items():
            if k not in keys:
                allowed = ", ".join(("distribution",) + keys + ("cost", "floor", "scope"))
                raise InputError(f"{path}: {key}.{k} = {shown(v)} is not used by a {dkind} "
                                 f"distribution (allowed for {dkind}: {allowed})")
            if not is_number(v):
                raise reject(path, f"{key}.{k}", v, f"a finite number in {REGISTRY[name].unit}")
        needed = [k for k in keys if k not in given and k != "mean"]
        if needed:
            raise InputError(f"{path}: {key} needs {', '.join(needed)} for a {dkind} "
                             f"distribution (in {REGISTRY[name].unit})")
        if "sd" in given and given["sd"] < 0:
            raise reject(path, f"{key}.sd", given["sd"], f"sd >= 0 (in {REGISTRY[name].unit})")
        if dkind == "truncnormal" and given["sd"] == 0:
            raise reject(path, f"{key}.sd", 0.0, "sd > 0 for a truncnormal distribution")
        if "low" in given and not given["low"] < given["high"]:
            raise reject(path, f"{key}.low", given["low"],
                         f"less than high = {given['high']:g}")
        if dkind == "truncnormal" and not given["low"] <= given.get("mean", 0.0) <= \
                given["high"]:
            raise reject(path, f"{key}.mean", given.get("mean", 0.0),
                         f"within [low, high] = [{given['low']:g}, {given['high']:g}]")
        dist = Distribution(dkind, **{k: float(v) for k, v in given.items()})
    check_reach(path, key, name, dist, scenario)
    if floor is not None and floor > dist.sd_equivalent + 1e-12:
        raise reject(path, f"{key}.floor", floor, f"<= the source's SD "
                     f"{dist.sd_equivalent:g} {REGISTRY[name].unit} (the floor is the best "
                     "the source can be made)")
    return SourceSpec(dist, 1.0 if cost is None else float(cost), cost is not None,
                      0.0 if floor is None else float(floor), scope)


def unknown_source(path: str, key: str, name: str) -> InputError:
    """The error for a name that is not an error source (with a 'did you mean')."""
    return InputError(f"{path}: {key}: unknown source {name!r} (allowed: "
                      f"{suggest(name, list(REGISTRY))}a source listed by 'errorlab sources')")


def check_reach(path: str, key: str, name: str, dist: Distribution, scenario) -> None:
    """The distribution's values (a normal's mean +- 6 sd) stay where the model is valid."""
    low, high, why = value_range(name, scenario)
    lo, hi = distribution_reach(dist)
    if lo < low - 1e-12 or hi > high + 1e-12:
        reach = "mean +- 6 sd = " if dist.kind == "normal" else ""
        raise InputError(f"{path}: {key} = {dist.describe()} is not allowed: {reach}"
                         f"[{lo:g}, {hi:g}] {REGISTRY[name].unit} leaves the physical range "
                         f"(allowed: {why})")


def parse_correlation(path: str, data: dict, sources: dict) -> Correlation | None:
    """The validated ``Correlation`` of a study's ``[correlation]`` table, or None."""
    if "correlation" not in data:
        return None
    ct = check_table(path, "correlation", data["correlation"], CORRELATION_SCHEMA)
    for k in ("sources", "matrix"):
        if ct[k] is None:
            raise InputError(f"{path}: correlation.{k} is missing (allowed: "
                             f"{CORRELATION_SCHEMA[k].allowed()})")
    for i, n in enumerate(ct["sources"]):
        if n not in sources or not sources[n].distribution.random:
            raise reject(path, f"correlation.sources[{i}]", n,
                         "a source given a random distribution in [sources]")
    corr = Correlation(tuple(ct["sources"]), np.asarray(ct["matrix"], dtype=float))
    try:
        check_correlation(corr)
    except ValueError as exc:
        raise InputError(f"{path}: correlation.matrix: {exc}") from None
    scopes = {sources[n].scope for n in ct["sources"]}
    if len(scopes) > 1:
        i = next(i for i, n in enumerate(ct["sources"]) if sources[n].scope != sources[
            ct["sources"][0]].scope)
        raise reject(path, f"correlation.sources[{i}]", ct["sources"][i],
                     f"a source of scope {sources[ct['sources'][0]].scope!r} like "
                     f"{ct['sources'][0]!r} (correlated sources are drawn together; set "
                     "[sources.NAME] scope)")
    return corr
