"""The study tables of the ``calibration`` kind: ``[calibration]`` (which experiments
are fitted and predicted, the NUTS settings) and ``[parameters.NAME]`` (what is
inferred, with its prior in the source's unit), checked at parse time."""

from __future__ import annotations

from typing import NamedTuple

from ..errors import InputError
from ..outputs import JOINTS
from ..propagate.inference import PARAMETER_KINDS, PRIORS, Parameter, Prior
from ..schema import Choice, Integer, Names, Number, as_table, check_table, reject
from ..seed import MEASURED
from ..sources import REGISTRY
from ..study import NAME_TEXT, valid_name
from .montecarlo import parse_variants

EXPERIMENTS = tuple(MEASURED)
CALIBRATION = {
    "experiment": Choice("seed experiment that the study's own [sources] describe "
                         "(required)", options=EXPERIMENTS),
    "fit": Names("experiments whose measured means and SDs enter the likelihood "
                 "(default: experiment)", None, options=EXPERIMENTS),
    "predict": Names("experiments predicted out of sample from the posterior (default: "
                     "the variants' experiments not fitted)", None, options=EXPERIMENTS,
                     min_length=0),
    "outputs": Names("outputs whose measured mean and SD are fitted", list(JOINTS),
                     options=JOINTS),
    "seed": Integer("seed of NUTS and of the predictive draws", 0),
    "chains": Integer("NUTS chains (run one after the other; R-hat needs two or more)", 4,
                      low=2, high=16),
    "warmup": Integer("NUTS warm-up (adaptation) steps per chain", 500, low=50, high=10**5),
    "samples": Integer("NUTS draws kept per chain", 1000, low=100, high=10**6),
    "predictive_draws": Integer("posterior draws for the predictive checks, each one "
                                "simulated experiment through the full model", 2000,
                                low=100, high=10**6),
    "interval": Number("level of the posterior and predictive intervals", 0.9, low=0.0,
                       high=1.0, low_open=True, high_open=True),
}
SOURCE_NAMES = tuple(REGISTRY)
PARAMETER = {
    "kind": Choice("scale (a factor on the SDs of sources), sd (one source's SD) or mean "
                   "(one source's mean)", options=PARAMETER_KINDS),
    "sources": Names("the sources a scale acts on", None, options=SOURCE_NAMES,
                     options_text="source names"),
    "source": Choice("the source an sd or mean parameter sets", options=SOURCE_NAMES),
    "prior": Choice("prior distribution", options=tuple(PRIORS)),
    "mean": Number("prior mean (normal), in the parameter's unit"),
    "sd": Number("prior SD (normal) or scale (halfnormal)", low=0.0, low_open=True),
    "median": Number("prior median (lognormal)", low=0.0, low_open=True),
    "sd_log": Number("SD of the prior's log (lognormal)", low=0.0, low_open=True),
    "low": Number("lower end of a uniform prior"),
    "high": Number("upper end of a uniform prior"),
}
MAX_PARAMETERS = 8
POSITIVE_PRIORS = ("lognormal", "halfnormal", "uniform")
UNIT_SUFFIX = {"deg": "_deg", "mm": "_mm", "%": "_percent"}


class Setting(NamedTuple):
    """The sources of one experiment: the study's own (``base``) or a variant's."""

    name: str
    experiment: str
    sources: dict  # {name: SourceSpec}


class Config(NamedTuple):
    settings: dict  # {experiment: Setting}
    fit: list
    predict: list
    outputs: list
    parameters: list  # [Parameter]
    nuts: dict  # seed, chains, warmup, samples
    predictive_draws: int
    interval: float


def missing(path: str, key: str, allowed: str) -> InputError:
    return InputError(f"{path}: {key} is missing (allowed: {allowed})")


def parse(ctx) -> Config:
    path = ctx.path
    table = check_table(path, "calibration", ctx.table("calibration"), CALIBRATION)
    if table["experiment"] is None:
        raise missing(path, "calibration.experiment", CALIBRATION["experiment"].allowed())
    settings = {table["experiment"]: Setting("base", table["experiment"], ctx.sources)}
    for vname, v in parse_variants(ctx).items():
        if v.experiment is None:
            raise missing(path, f"variants.{vname}.experiment",
                          "the seed experiment these sources describe: "
                          + " / ".join(EXPERIMENTS))
        if v.experiment in settings:
            raise reject(path, f"variants.{vname}.experiment", v.experiment,
                         "an experiment no other variant (or calibration.experiment) "
                         "describes")
        settings[v.experiment] = Setting(vname, v.experiment, v.sources)
    described = list(settings)
    fit = table["fit"] or [table["experiment"]]
    for i, e in enumerate(fit):
        if e not in settings:
            raise reject(path, f"calibration.fit[{i}]", e, "an experiment with sources: "
                         + " / ".join(described))
    predict = table["predict"]
    if predict is None:
        predict = [e for e in described if e not in fit]
    for i, e in enumerate(predict):
        if e not in settings or e in fit:
            raise reject(path, f"calibration.predict[{i}]", e, "an experiment with sources "
                         "that is not fitted: " + " / ".join(e for e in described
                                                             if e not in fit))
    params = parse_parameters(path, ctx.table("parameters"))
    check_reach(path, params, [settings[e] for e in fit + predict])
    nuts = {k: table[k] for k in ("seed", "chains", "warmup", "samples")}
    return Config(settings, fit, predict, table["outputs"], params, nuts,
                  table["predictive_draws"], table["interval"])


def parse_parameters(path: str, raw) -> list:
    table = as_table(path, "parameters", raw, "a table of [parameters.NAME] tables")
    if not 1 <= len(table) <= MAX_PARAMETERS:
        raise reject(path, "parameters", list(table),
                     f"1 to {MAX_PARAMETERS} [parameters.NAME] tables")
    out, claimed = [], {}
    for name, pt in table.items():
        key = f"parameters.{name}"
        if not valid_name(name):
            raise reject(path, key, "{...}", NAME_TEXT)
        p = check_table(path, key, pt, PARAMETER, fill=False)
        for k in ("kind", "prior"):
            if k not in p:
                raise missing(path, f"{key}.{k}", PARAMETER[k].allowed())
        kind = p["kind"]
        sources = parameter_sources(path, key, kind, p)
        unit = "1" if kind == "scale" else REGISTRY[sources[0]].unit
        if kind != "scale" and not name.endswith(UNIT_SUFFIX[unit]):
            raise reject(path, key, name, f"a name ending in {UNIT_SUFFIX[unit]} (the unit "
                         f"of {sources[0]})")
        for n in sources:
            group = "mean" if kind == "mean" else "spread"
            if (n, group) in claimed:
                raise reject(path, f"{key}.{'sources' if kind == 'scale' else 'source'}", n,
                             f"a source no other parameter sets the {group} of "
                             f"(parameters.{claimed[n, group]} does)")
            claimed[n, group] = name
        out.append(Parameter(name, kind, tuple(sources), parse_prior(path, key, kind, p),
                             unit))
    return out


def parameter_sources(path: str, key: str, kind: str, p: dict) -> list:
    want, other = ("sources", "source") if kind == "scale" else ("source", "sources")
    if other in p:
        raise reject(path, f"{key}.{other}", p[other], f"{want} (for kind = {kind!r})")
    if want not in p:
        raise missing(path, f"{key}.{want}", PARAMETER[want].allowed())
    return list(p["sources"]) if kind == "scale" else [p["source"]]


def parse_prior(path: str, key: str, kind: str, p: dict) -> Prior:
    prior = p["prior"]
    if kind != "mean" and prior not in POSITIVE_PRIORS:
        raise reject(path, f"{key}.prior", prior, f"a prior on positive values for kind = "
                     f"{kind!r}: " + " / ".join(POSITIVE_PRIORS))
    keys = PRIORS[prior]
    for k in ("mean", "sd", "median", "sd_log", "low", "high"):
        if k in p and k not in keys:
            raise reject(path, f"{key}.{k}", p[k], f"the keys of a {prior} prior: "
                         + ", ".join(keys))
    for k in keys:
        if k not in p:
            raise missing(path, f"{key}.{k}", f"{PARAMETER[k].allowed()} ({prior} prior)")
    vals = [p[k] for k in keys]
    if prior == "uniform":
        if not vals[0] < vals[1]:
            raise reject(path, f"{key}.high", vals[1], f"a number > low = {vals[0]:g}")
        if kind != "mean" and vals[0] < 0:
            raise reject(path, f"{key}.low", vals[0], f"a number >= 0 for kind = {kind!r}")
    return Prior(prior, *vals)


def check_reach(path: str, params: list, settings: list) -> None:
    """A scale or sd acts on a source's spread: the source must be random in every
    experiment the calibration fits or predicts."""
    for p in params:
        if p.kind == "mean":
            continue
        for n in p.sources:
            for s in settings:
                spec = s.sources.get(n)
                if spec is None or not spec.distribution.random:
                    where = "sources" if s.name == "base" else f"variants.{s.name}.sources"
                    field = "sources" if p.kind == "scale" else "source"
                    raise reject(path, f"parameters.{p.name}.{field}", n, "a source that is "
                                 f"random in [{where}] (experiment {s.experiment}): a {p.kind} "
                                 "parameter scales its spread")

