"""Run a validated study and write its results atomically.

Results are written by ``errorlab.output``: checked before any work, written into a
temporary folder that replaces ``out`` only once everything is written, and never over a
folder that errorlab did not write.

``summary.json`` (schema version 1):

* ``errorlab_version``, ``study`` {name, kind, file, description}, ``command``
* ``analysis`` {samples, seed, sampler, ...} as run
* ``sources`` {name: {unit, side, meaning, distribution, sd_equivalent}}
* ``nominal_plan`` {alpha_deg, beta_deg, trocar_index, theta_ini_deg, gamma_deg,
  initial_position_mm, theta2_range_deg, flags...}
* ``outputs`` {output: {unit, meaning, mean, sd, sem, quantiles {level: value},
  p_within {threshold: probability}, per_target [{theta_deg, phi_deg, mean, sd, ...}],
  linear {mean, sd}, sensitivities {source: {per_unit, sd_contribution}}}}
  for the outputs theta2_deg, theta4_deg, depth_mm, tip_error_mm, tip_gap_mm,
  visible_centre_error_mm (errors: planned minus required; see docs/model.md).
* ``flags`` {flag: fraction of samples x targets}
* kind-specific blocks: ``sweep`` {fits, findings}, ``sobol`` {output: {source:
  {first, first_ci, total, total_ci}}}, ``tolerance`` {...}, ``comparison`` {...},
  ``convergence`` [...].
* ``files``: every file errorlab wrote in the folder (relative paths).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from . import __version__
from .model.scene import PERTURBATION_FIELDS
from .model.workflow import nominal_plan
from .propagate.linear import linearise
from .propagate.montecarlo import run_montecarlo
from .propagate.problem import FLAGS, OUTPUT_MEANING, OUTPUT_UNITS, OUTPUTS, Problem
from .propagate.sweep import fit_lines, run_sweep, seed_findings
from .results import check_out, listing, write_result
from .seed import MEASURED
from .sources import REGISTRY
from .study import Study


def _f(x):
    if isinstance(x, dict):
        return {str(k): _f(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_f(v) for v in x]
    if isinstance(x, np.ndarray) or hasattr(x, "__jax_array__") or type(x).__name__ == "ArrayImpl":
        return _f(np.asarray(x).tolist())
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating | float):
        x = float(x)
        return x if np.isfinite(x) else None
    return x


def problem_of(study: Study) -> Problem:
    return Problem(study.scenario, study.distributions(), study.correlation)


def plan_summary(study: Study) -> dict:
    p = nominal_plan(study.scenario)
    return _f({
        "alpha_deg": p.alpha_deg, "beta_deg": p.beta_deg,
        "alpha_required_deg": p.alpha_required_deg, "beta_required_deg": p.beta_required_deg,
        "tilt_limited": p.tilt_limited, "trocar_index": p.trocar_index,
        "theta_ini_deg": p.theta_ini_deg, "theta_ini_limited": p.theta_ini_limited,
        "gamma_deg": p.gamma_deg, "initial_position_mm": p.initial_position_mm,
        "initial_position_at_limit": p.initial_position_at_limit,
        "theta2_range_deg": [p.theta2_min_deg, p.theta2_max_deg],
        "theta4_limit_deg": p.theta4_limit_deg,
        "targets": [{"theta_deg": t[0], "phi_deg": t[1], "theta2_deg": a, "theta4_deg": b,
                     "depth_mm": z, "outside_working_angle": w, "outside_visible": v}
                    for t, a, b, z, w, v in zip(np.asarray(study.scenario.targets_deg),
                                                np.asarray(p.theta2_deg),
                                                np.asarray(p.theta4_deg),
                                                np.asarray(p.depth_mm),
                                                np.asarray(p.outside_working_angle),
                                                np.asarray(p.outside_visible), strict=True)],
    })


def sources_summary(study: Study) -> dict:
    out = {}
    for n, spec in study.sources.items():
        s = REGISTRY[n]
        out[n] = {"unit": s.unit, "side": s.side, "meaning": s.meaning,
                  "seed_error": s.seed_error, "distribution": spec.distribution.describe(),
                  "sd_equivalent": spec.distribution.sd_equivalent, "cost": spec.cost}
    return _f(out)


def _sensitivities(lin, k: int) -> dict:
    """Per source: d output / d source (mean over targets) and |J| sigma (RSS over
    targets / sqrt(T), i.e. the RMS contribution)."""
    out = {}
    # Rounding noise (|J| ~ 1e-17 where a source cannot act) is not a sensitivity.
    floor_j = 1e-12 * max(1.0, float(np.max(np.abs(lin.jacobian[:, k, :]))))
    floor_c = 1e-12 * max(1e-300, float(np.max(lin.contribution_sd[:, k, :])))
    for i, n in enumerate(PERTURBATION_FIELDS):
        j = np.where(np.abs(lin.jacobian[:, k, i]) > floor_j, lin.jacobian[:, k, i], 0.0)
        c = np.where(lin.contribution_sd[:, k, i] > floor_c, lin.contribution_sd[:, k, i], 0.0)
        if np.all(j == 0) and np.all(c == 0):
            continue
        out[n] = {"per_unit": float(np.mean(j)), "per_unit_rms": float(np.sqrt(np.mean(j**2))),
                  "per_unit_by_target": j.tolist(),
                  "sd_contribution": float(np.sqrt(np.mean(c**2))),
                  "unit": f"{OUTPUT_UNITS[OUTPUTS[k]]}/{REGISTRY[n].unit}"}
    return out


def montecarlo_outputs(study: Study, mc, lin) -> dict:
    targets = np.asarray(study.scenario.targets_deg)
    outputs = {}
    for k, name in enumerate(OUTPUTS):
        pool = mc.pooled
        entry = {
            "unit": OUTPUT_UNITS[name], "meaning": OUTPUT_MEANING[name],
            "mean": pool["mean"][k], "sd": pool["sd"][k], "sem": pool["sem"][k],
            "min": pool["min"][k], "max": pool["max"][k],
            "quantiles": {f"{q:g}": pool["quantiles"][i, k]
                          for i, q in enumerate(pool["quantile_levels"])},
            "p_within": {f"{t:g}": pool["p_within"][k, i]
                         for i, t in enumerate(mc.thresholds.get(name, []))},
            "per_target": [],
        }
        for t in range(len(targets)):
            pt = mc.per_target
            entry["per_target"].append({
                "theta_deg": targets[t, 0], "phi_deg": targets[t, 1],
                "mean": pt["mean"][t, k], "sd": pt["sd"][t, k],
                "quantiles": {f"{q:g}": pt["quantiles"][i, t, k]
                              for i, q in enumerate(pt["quantile_levels"])},
                "p_within": {f"{th:g}": pt["p_within"][t, k, i]
                             for i, th in enumerate(mc.thresholds.get(name, []))},
            })
        if lin is not None:
            entry["linear"] = {"mean": float(np.mean(lin.first_order_mean[:, k])),
                               "sd": float(np.sqrt(np.mean(lin.sd[:, k] ** 2))),
                               "sd_by_target": lin.sd[:, k].tolist()}
            entry["sensitivities"] = _sensitivities(lin, k)
        outputs[name] = entry
    return _f(outputs)


def linear_outputs(study: Study, lin) -> dict:
    out = {}
    for k, name in enumerate(OUTPUTS):
        out[name] = _f({"unit": OUTPUT_UNITS[name], "meaning": OUTPUT_MEANING[name],
                        "mean": float(np.mean(lin.first_order_mean[:, k])),
                        "sd": float(np.sqrt(np.mean(lin.sd[:, k] ** 2))),
                        "linear": {"mean": float(np.mean(lin.first_order_mean[:, k])),
                                   "sd": float(np.sqrt(np.mean(lin.sd[:, k] ** 2))),
                                   "sd_by_target": lin.sd[:, k].tolist()},
                        "sensitivities": _sensitivities(lin, k)})
    return out


def comparison(experiment: str | None, outputs: dict, variant: str = "base") -> dict | None:
    if experiment is None:
        return None
    m = MEASURED[experiment]
    rows = {}
    for name in ("theta2_deg", "theta4_deg", "depth_mm"):
        seed_val = getattr(m, name)
        o = outputs[name]
        rows[name] = {"seed_mean": seed_val[0], "seed_sd": seed_val[1],
                      "errorlab_mean": o["mean"], "errorlab_sd": o["sd"]}
    return _f({"experiment": experiment, "variant": variant, "label": m.label,
               "section": m.section, "note": m.note + ". " + comparison_verdict(rows),
               "verdict": comparison_verdict(rows), "rows": rows})


def comparison_verdict(rows: dict) -> str:
    """One sentence: which share of the measured spread the model explains, and which
    measured biases it does not (a bias is 'unexplained' when it exceeds twice the
    standard error of a 16-sample mean of the measured SD and the model predicts none)."""
    sym = {"theta2_deg": "theta2", "theta4_deg": "theta4", "depth_mm": "Z"}
    shares = ", ".join(f"{sym[k]} {r['errorlab_sd'] / r['seed_sd']:.0%}"
                       for k, r in rows.items() if r["seed_sd"] > 0)
    biased = [f"{sym[k]} ({r['seed_mean']:+.2f})" for k, r in rows.items()
              if abs(r["seed_mean"] - r["errorlab_mean"]) > 2 * r["seed_sd"] / 4.0]
    text = f"The modelled sources give these shares of the measured SD: {shares}"
    if biased:
        text += ("; the measured mean errors of " + ", ".join(biased) + " are not explained: "
                 "no modelled source has a non-zero mean, and depth changes only through "
                 "the eye radius, kappa or the depth joint")
    return text + "."


def sensitivity_table(lin) -> pd.DataFrame:
    rows = []
    for k, name in enumerate(OUTPUTS):
        for i, n in enumerate(PERTURBATION_FIELDS):
            for t in range(lin.jacobian.shape[0]):
                if lin.jacobian[t, k, i] == 0 and lin.contribution_sd[t, k, i] == 0:
                    continue
                rows.append({"output": name, "source": n, "target": t,
                             "per_unit": lin.jacobian[t, k, i],
                             "sd_contribution": lin.contribution_sd[t, k, i]})
    return pd.DataFrame(rows)


def per_target_table(study: Study, mc) -> pd.DataFrame:
    rows = []
    t = np.asarray(study.scenario.targets_deg)
    pt = mc.per_target
    for j in range(len(t)):
        for k, name in enumerate(OUTPUTS):
            row = {"target": j, "theta_deg": t[j, 0], "phi_deg": t[j, 1], "output": name,
                   "mean": pt["mean"][j, k], "sd": pt["sd"][j, k], "sem": pt["sem"][j, k]}
            for i, q in enumerate(pt["quantile_levels"]):
                row[f"q{q:g}"] = pt["quantiles"][i, j, k]
            rows.append(row)
    return pd.DataFrame(rows)


def convergence_study(problem: Problem, seed: int, n_max: int = 4096,
                      repeats: int = 16) -> list[dict]:
    """RMS error of the mean of every output vs N for random, sobol and lhs sampling,
    measured against a 2**16-sample Sobol' reference (per-target outputs pooled)."""
    ref = run_montecarlo(problem, 1 << 16, seed=10_000 + seed, sampler="sobol",
                         chunk_size=n_max).pooled["mean"]
    rows = []
    ns = [n for n in (256, 512, 1024, 2048, 4096) if n <= n_max]
    for sampler in ("random", "sobol", "lhs"):
        for n in ns:
            errs = []
            for r in range(repeats):
                m = run_montecarlo(problem, n, seed=seed + 1 + r, sampler=sampler,
                                   chunk_size=n_max).pooled["mean"]
                errs.append(m - ref)
            e = np.sqrt(np.mean(np.square(errs), axis=0))
            rows.append({"sampler": sampler, "samples": n,
                         **{f"rmse_{o}": e[k] for k, o in enumerate(OUTPUTS)}})
    return _f(rows)


def run_study(study: Study, out: str | Path, *, progress: bool = False,
              command: str | None = None) -> dict:
    """Run ``study`` and write summary.json, CSV tables, the study and the report.

    ``out`` is checked before any work (``output.check_out``: errorlab replaces only its
    own result folders) and written atomically (``output.write_result``)."""
    check_out(out)
    summary, tables, extras = compute(study, progress=progress)
    summary["command"] = command or " ".join(["errorlab"] + sys.argv[1:])
    write_result(out, lambda tmp: _write(tmp, study, summary, tables, extras))
    return summary


def compute(study: Study, progress: bool = False):
    an = study.analysis
    problem = problem_of(study)
    summary = {
        "schema_version": 1, "errorlab_version": __version__,
        "study": {"name": study.name, "kind": study.kind, "file": study.path,
                  "description": study.description},
        "analysis": _f(an), "sources": sources_summary(study),
        "nominal_plan": plan_summary(study),
    }
    tables: dict[str, pd.DataFrame] = {}
    extras: dict = {"problem": problem}
    if study.kind in ("montecarlo", "tolerance"):
        mc = run_montecarlo(problem, an["samples"], an["seed"], sampler=an["sampler"],
                            chunk_size=an["chunk_size"], thresholds=study.thresholds,
                            quantiles=an["quantiles"], keep_samples=an["keep_samples"],
                            progress=progress)
        lin = linearise(problem) if an["compare_linear"] else None
        summary["outputs"] = montecarlo_outputs(study, mc, lin)
        summary["flags"] = _f(dict(zip(FLAGS, mc.flag_fraction_pooled, strict=True)))
        tables["per_target"] = per_target_table(study, mc)
        if lin is not None:
            tables["sensitivities"] = sensitivity_table(lin)
        if mc.samples is not None:
            tables["samples"] = mc.samples
        extras.update(mc=mc, lin=lin)
        if an["convergence"]:
            summary["convergence"] = convergence_study(problem, an["seed"])
            tables["convergence"] = pd.DataFrame(summary["convergence"])
    elif study.kind == "linear":
        lin = linearise(problem)
        summary["outputs"] = linear_outputs(study, lin)
        tables["sensitivities"] = sensitivity_table(lin)
        extras.update(lin=lin)
    elif study.kind == "sweep":
        table = run_sweep(study.scenario, study.sweep)
        fits = fit_lines(table)
        findings = seed_findings(fits) if _has_seed_sweep(study) else []
        summary["sweep"] = _f({"fits": fits.to_dict(orient="records"), "findings": findings})
        tables["sweep"] = table
        tables["fits"] = fits
        extras.update(sweep=table, fits=fits, findings=findings)
    elif study.kind == "sobol":
        from .propagate.sobol import run_sobol

        res = run_sobol(problem, an["samples"], an["seed"], n_bootstrap=an["bootstrap"])
        summary["sobol"] = _f(res["summary"])
        tables["sobol"] = res["table"]
        extras.update(sobol=res)
    elif study.kind == "map":
        from .fundus_map import fundus_map, grid

        fm = study.fundus_map
        pts, pole, phi = grid(fm["theta_max_deg"], fm["theta_step_deg"], fm["phi_step_deg"])
        df = fundus_map(problem, pts, an["samples"], an["seed"], fm["threshold_mm"])
        summary["map"] = _f({
            "threshold_mm": fm["threshold_mm"], "samples_per_point": an["samples"],
            "grid": {"pole_angle_deg": pole, "theta_deg": sorted(set(pts[:, 0])),
                     "phi_deg": phi},
            "reachable_fraction": float(df.reachable.mean()),
            "tilt_limited_fraction": float(df.tilt_limited.mean()),
            "best": df.loc[df.tip_error_mean_mm.idxmin(), ["theta_deg", "phi_deg",
                                                          "tip_error_mean_mm"]].to_dict(),
            "worst": df.loc[df.tip_error_mean_mm.idxmax(), ["theta_deg", "phi_deg",
                                                           "tip_error_mean_mm"]].to_dict(),
        })
        tables["map"] = df
        extras.update(map=df)
    if study.kind == "tolerance":
        from .tolerance import run_tolerance

        tol = run_tolerance(study, problem, extras.get("lin"), progress=progress)
        summary["tolerance"] = _f(tol["summary"])
        for name, df in tol["tables"].items():
            tables[name] = df
        extras.update(tolerance=tol)
    comparisons = []
    if "outputs" in summary:
        cmp = comparison(study.compare, summary["outputs"])
        if cmp is not None:
            summary["comparison"] = cmp
            comparisons.append(cmp)
    if study.variants:
        summary["variants"] = {}
        extras["variants"] = {}
        for vname, v in study.variants.items():
            vp = Problem(study.scenario, {n: s.distribution for n, s in v["sources"].items()},
                         study.correlation)
            vmc = run_montecarlo(vp, an["samples"], an["seed"], sampler=an["sampler"],
                                 chunk_size=an["chunk_size"], thresholds=study.thresholds,
                                 quantiles=an["quantiles"], progress=progress)
            vout = montecarlo_outputs(study, vmc, None)
            summary["variants"][vname] = {
                "experiment": v["experiment"],
                "sources": {n: s.distribution.describe() for n, s in v["sources"].items()},
                "outputs": {k: {kk: o[kk] for kk in ("mean", "sd", "quantiles", "p_within")}
                            for k, o in vout.items()},
                "flags": _f(dict(zip(FLAGS, vmc.flag_fraction_pooled, strict=True)))}
            extras["variants"][vname] = vmc
            cmp = comparison(v["experiment"], vout, variant=vname)
            if cmp is not None:
                comparisons.append(cmp)
    if comparisons:
        summary["comparisons"] = comparisons
    return summary, tables, extras


def _has_seed_sweep(study: Study) -> bool:
    need = {"robot_alignment_z_deg", "instrument_offset_x_mm", "instrument_offset_y_mm",
            "trocar_roll_deg", "trocar_yaw_deg", "eye_detection_x_deg", "eye_detection_y_deg"}
    return need <= set(study.sweep)


def _write(tmp: Path, study: Study, summary: dict, tables: dict, extras: dict) -> None:
    (tmp / "study.toml").write_text(study.raw, encoding="utf-8")
    for name, df in tables.items():
        df.to_csv(tmp / f"{name}.csv", index=False)
    from .report import write_report

    summary["report"] = write_report(tmp, study, summary, tables, extras)
    # What errorlab wrote: a later run replaces this folder only if it holds no more.
    summary["files"] = sorted(listing(tmp) + ["summary.json"])
    (tmp / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n",
                                      encoding="utf-8")
