"""``load_result(DIR)``: an errorlab result folder as pandas tables, for notebooks.

Every CSV table the run wrote (``per_target``, ``sensitivities``, ``sweep``, ``fits``,
``map``, ``sobol``, ``tolerance_allocation``, ...) by its name, and tables built from
summary.json: ``outputs`` (one row per output: mean, SD, SEM, min, max, quantiles,
P(|error| <= t), the linear mean and SD), ``conditional`` (the tolerance kind's
conditional tolerances) and ``sobol_indices`` (pooled indices). ``result.summary`` is
summary.json itself. Tables are read when asked for.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import InputError
from .schema import shown_text

if TYPE_CHECKING:  # pandas is imported where it is used (0.4 s at start-up)
    import pandas as pd

def _outputs(summary: dict) -> pd.DataFrame:
    import pandas as pd

    rows = []
    for name, o in (summary.get("outputs") or {}).items():
        row = {"output": name, "unit": o.get("unit"), "mean": o.get("mean"), "sd": o.get("sd"),
               "sem": o.get("sem"), "min": o.get("min"), "max": o.get("max")}
        row.update({f"q{q}": v for q, v in (o.get("quantiles") or {}).items()})
        row.update({f"p_within_{t}": v for t, v in (o.get("p_within") or {}).items()})
        lin = o.get("linear")
        if lin:
            row.update({"linear_mean": lin.get("mean"), "linear_sd": lin.get("sd")})
        rows.append(row)
    return pd.DataFrame(rows)


def _conditional(summary: dict) -> pd.DataFrame:
    import pandas as pd

    rows = []
    for spec in (summary.get("tolerance") or {}).get("specs", []):
        for c in spec.get("conditional") or []:
            for n in c["sources"]:
                rows.append({"spec": spec["label"], "group": " + ".join(c["sources"]),
                             "source": n, "current_sd": c["current_sd"][n],
                             "allowed_sd": c["allowed_sd"][n] if c["feasible"] else None,
                             "feasible": c["feasible"],
                             "probability_at_floor": c["probability_at_floor"],
                             "blocking": ", ".join(b["source"] for b in c["blocking"])})
    return pd.DataFrame(rows)


def _sobol(summary: dict) -> pd.DataFrame:
    import pandas as pd

    idx = (summary.get("sobol") or {}).get("indices") or {}
    return pd.DataFrame([{"output": o, "source": s, **v} for o, per in idx.items()
                         for s, v in per.items()])


BUILT = {"outputs": _outputs, "conditional": _conditional, "sobol_indices": _sobol}


class Result(Mapping):
    """The tables of one result folder: ``result["per_target"]`` or
    ``result.per_target``; ``list(result)`` names them."""

    def __init__(self, folder: Path, summary: dict):
        self.folder = folder
        self.summary = summary
        files = summary.get("files") or []
        self._csv = {f[:-4]: folder / f for f in files if f.endswith(".csv") and "/" not in f}
        self._built = {n: f for n, f in BUILT.items() if not f(summary).empty}
        self._cache: dict[str, pd.DataFrame] = {}

    def __getitem__(self, name: str) -> pd.DataFrame:
        import pandas as pd

        if name not in self._cache:
            if name in self._csv:
                self._cache[name] = pd.read_csv(self._csv[name])
            elif name in self._built:
                self._cache[name] = self._built[name](self.summary)
            else:
                raise KeyError(f"{name!r}: no such table in {self.folder} (tables: "
                               f"{', '.join(self)})")
        return self._cache[name]

    def __getattr__(self, name: str) -> pd.DataFrame:
        if name.startswith("_"):
            raise AttributeError(name)
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(str(exc)) from None

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._csv) + [n for n in self._built if n not in self._csv])

    def __len__(self) -> int:
        return len(list(iter(self)))

    def __repr__(self) -> str:
        return f"<errorlab result {self.folder}: {', '.join(self)}>"


def load_result(folder: str | Path) -> Result:
    """The tables of the errorlab result in ``folder`` (module docstring)."""
    folder = Path(folder)
    shown = shown_text(str(folder))
    path = folder / "summary.json"
    if not path.is_file():
        raise InputError(f"{shown}: not an errorlab result (no summary.json; allowed: a "
                         "folder written by errorlab run)")
    try:
        summary = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{shown}/summary.json: cannot be read ({exc})") from None
    if not isinstance(summary, dict) or "schema_version" not in summary:
        raise InputError(f"{shown}/summary.json: not an errorlab summary (no schema_version)")
    return Result(folder, summary)
