"""A corpus of bad studies and CLI calls, as a careless or unlucky user makes them.

Every case must give exit status 2 and one line on stderr that names the file (for a
study), the key and the value, with no traceback; and nothing may be created or deleted:
the sandbox's canary files survive byte for byte, and no temporary or parent folder is
left behind (issue 10).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

import pytest
from helpers import CALIBRATION_STUDY as CAL

from errorlab.cli import main

KIN = 'sources = ["joint_offset_theta2_deg", "joint_offset_theta4_deg"]'

MC = """\
[study]
kind = "montecarlo"
[scenario]
targets_deg = [[170, 0], [170, 180]]
centre_deg = [180, 0]
[sources.joint_offset_theta2_deg]
sd = 0.5
[sources.eye_tilt_x_deg]
distribution = "uniform"
low = -0.1
high = 0.1
[analysis]
samples = 2048
seed = 4
[analysis.thresholds]
theta2_deg = [0.5, 1.0]
"""

TOL = """\
[study]
kind = "tolerance"
[scenario]
targets_deg = [[170, 90]]
centre_deg = [180, 0]
[sources.joint_offset_theta2_deg]
sd = 1.0
[sources.instrument_offset_x_mm]
sd = 0.3
[analysis]
samples = 2048
[tolerance]
output = "theta2_deg"
limit = 1.0
probability = 0.95
"""

SWEEP = """\
[study]
kind = "sweep"
[scenario]
targets_deg = [[170, 0], [170, 90]]
centre_deg = [180, 0]
[sweep]
trocar_roll_deg = [-1, 0, 1]
"""

MAP = """\
[study]
kind = "map"
[scenario]
targets_deg = [[180, 0]]
[sources]
trocar_roll_deg = "default"
[analysis]
samples = 256
[map]
theta_max_deg = 20
theta_step_deg = 10
phi_step_deg = 90
"""

SOBOL = """\
[study]
kind = "sobol"
[scenario]
targets_deg = [[170, 0]]
centre_deg = [180, 0]
[sources]
trocar_roll_deg = "default"
eye_radius_mm = "default"
[analysis]
samples = 256
"""

DESIGN = """\
[study]
kind = "design"
[scenario]
targets_deg = [[165, 90]]
centre_deg = [180, 0]
[sources]
trocar_roll_deg = "default"
[design]
samples = 256
[design.variables]
trocars.ring_radius_mm = [8.3, 9.0]
[design.objective]
measure = "probability"
outputs = ["tip_error_mm"]
limits = [0.5]
"""



class Case(NamedTuple):
    base: str
    patches: tuple[tuple[str, str], ...]  # (old, new) replacements in the base
    expect: tuple[str, ...]  # substrings of the one line (key, value, what is allowed)


def C(base, old, new, *expect):
    return Case(base, ((old, new),), expect)


def TOL_ADD(text, *expect):  # noqa: N802 (a case constructor, like C)
    """The tolerance study with ``text`` added after its [tolerance] probability."""
    return C(TOL, "probability = 0.95\n", "probability = 0.95\n" + text, *expect)


def without(text, section):
    """``text`` without the TOML table ``[section]`` (up to the next table)."""
    head, _, rest = text.partition(f"[{section}]\n")
    tail = rest[rest.index("\n["):] if "\n[" in rest else ""
    return head + tail.lstrip("\n")


# Each case: the study text is the base with one edit; `expect` holds the key and the value.
STUDY_CASES = {
    # --- 2. wrong shapes: a table where a scalar belongs, or the reverse -----------------
    "study_is_scalar": C(MC, "[study]\nkind = \"montecarlo\"\n", "study = 5\n", "study", "5"),
    "scenario_is_string": C(MC, "[scenario]\ntargets_deg = [[170, 0], [170, 180]]\n"
                            "centre_deg = [180, 0]\n", "scenario = \"eye\"\n", "scenario",
                            "'eye'"),
    "analysis_is_string": C(MC, "[analysis]\nsamples = 2048\nseed = 4\n[analysis.thresholds]\n"
                            "theta2_deg = [0.5, 1.0]\n", "analysis = \"fast\"\n", "analysis",
                            "'fast'"),
    "correlation_is_number": C(MC, "[study]", "correlation = 5\n[study]", "correlation", "5"),
    "variants_is_number": C(MC, "[study]", "variants = 5\n[study]", "variants", "5"),
    "sweep_is_number": C(SWEEP, "[sweep]\ntrocar_roll_deg = [-1, 0, 1]\n", "", "sweep"),
    "sweep_top_scalar": C(without(SWEEP, "sweep"), "[study]", "sweep = 5\n[study]", "sweep",
                          "5"),
    "sources_is_number": C(MC, "[study]", "sources = 3\n[study]", "sources", "3"),
    "compare_is_string": C(MC, "[study]", "compare = \"function5\"\n[study]", "compare",
                           "'function5'"),
    "tolerance_is_number": C(without(TOL, "tolerance"), "[study]", "tolerance = 1\n[study]",
                             "tolerance", "1"),
    "map_is_list": C(without(MAP, "map"), "[study]", "map = [1, 2]\n[study]", "map",
                     "[1, 2]"),
    "unknown_top_key": C(MC, "[study]", "[scenery]\nx = 1\n[study]", "scenery",
                         "did you mean 'scenario'"),
    "eye_is_number": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\neye = 5\n",
                       "scenario.eye", "5"),
    "trocars_is_string": C(MC, "centre_deg = [180, 0]\n",
                           "centre_deg = [180, 0]\ntrocars = \"x\"\n", "scenario.trocars",
                           "'x'"),
    "thresholds_is_number": C(MC, "[analysis.thresholds]\ntheta2_deg = [0.5, 1.0]\n",
                              "thresholds = 3\n", "analysis.thresholds", "3"),
    "source_is_number": C(MC, "[sources.eye_tilt_x_deg]\ndistribution = \"uniform\"\n"
                          "low = -0.1\nhigh = 0.1\n", "[sources]\neye_tilt_x_deg = 5\n",
                          "sources.eye_tilt_x_deg", "5"),
    "source_default_misspelt": C(MC, "[sources.eye_tilt_x_deg]\ndistribution = \"uniform\"\n"
                                 "low = -0.1\nhigh = 0.1\n",
                                 "[sources]\neye_tilt_x_deg = \"defualt\"\n",
                                 "sources.eye_tilt_x_deg", "'defualt'"),
    "kind_is_table": C(MC, "kind = \"montecarlo\"", "kind = {a = 1}", "study.kind", "{'a': 1}"),
    "kind_is_number": C(MC, "kind = \"montecarlo\"", "kind = 5", "study.kind", "5"),
    "kind_misspelt": C(MC, "kind = \"montecarlo\"", "kind = \"montecarl\"", "study.kind",
                       "did you mean 'montecarlo'"),
    "name_traverses": C(MC, "kind = \"montecarlo\"", "kind = \"montecarlo\"\nname = \"../../x\"",
                        "study.name", "'../../x'"),
    "name_empty": C(MC, "kind = \"montecarlo\"", "kind = \"montecarlo\"\nname = \"\"",
                    "study.name", "''"),
    "description_number": C(MC, "kind = \"montecarlo\"",
                            "kind = \"montecarlo\"\ndescription = 5", "study.description", "5"),
    # --- distributions -----------------------------------------------------------------
    "distribution_list": C(MC, "sd = 0.5", "distribution = [\"normal\"]\nsd = 0.5",
                           "sources.joint_offset_theta2_deg.distribution", "['normal']"),
    "distribution_unknown": C(MC, "sd = 0.5", "distribution = \"gauss\"\nsd = 0.5",
                              "sources.joint_offset_theta2_deg.distribution", "'gauss'"),
    "sd_string": C(MC, "sd = 0.5", "sd = \"0.5\"", "sources.joint_offset_theta2_deg.sd",
                   "'0.5'"),
    "sd_bool": C(MC, "sd = 0.5", "sd = true", "sources.joint_offset_theta2_deg.sd", "True"),
    "sd_negative": C(MC, "sd = 0.5", "sd = -0.5", "sources.joint_offset_theta2_deg.sd",
                     "-0.5"),
    "sd_nan": C(MC, "sd = 0.5", "sd = nan", "sources.joint_offset_theta2_deg.sd", "nan"),
    "sd_on_fixed": C(MC, "sd = 0.5", "distribution = \"fixed\"\nvalue = 1.0\nsd = 0.5",
                     "sources.joint_offset_theta2_deg.sd", "0.5", "fixed"),
    "low_on_normal": C(MC, "sd = 0.5", "sd = 0.5\nlow = -1.0",
                       "sources.joint_offset_theta2_deg.low", "-1.0", "normal"),
    "sd_on_uniform": C(MC, "low = -0.1\nhigh = 0.1", "low = -0.1\nhigh = 0.1\nsd = 0.1",
                       "sources.eye_tilt_x_deg.sd", "0.1", "uniform"),
    "uniform_without_high": C(MC, "low = -0.1\nhigh = 0.1", "low = -0.1",
                              "sources.eye_tilt_x_deg", "high"),
    "uniform_low_above_high": C(MC, "low = -0.1\nhigh = 0.1", "low = 0.1\nhigh = -0.1",
                                "sources.eye_tilt_x_deg.low", "0.1"),
    "truncnormal_sd_zero": C(MC, "sd = 0.5", "distribution = \"truncnormal\"\nsd = 0.0\n"
                             "low = -1.0\nhigh = 1.0", "sources.joint_offset_theta2_deg.sd",
                             "0.0"),
    "unknown_source": C(MC, "[sources.joint_offset_theta2_deg]",
                        "[sources.joint_offset_theta9_deg]", "sources.joint_offset_theta9_deg",
                        "'joint_offset_theta9_deg'", "did you mean"),
    "unknown_source_key": C(MC, "sd = 0.5", "sd = 0.5\nsigma = 1.0",
                            "sources.joint_offset_theta2_deg.sigma", "1.0"),
    "cost_in_montecarlo": C(MC, "sd = 0.5", "sd = 0.5\ncost = 2.0",
                            "sources.joint_offset_theta2_deg.cost", "2.0"),
    "no_random_source": C(without(MC, "sources.eye_tilt_x_deg"), "sd = 0.5",
                          "distribution = \"fixed\"\nvalue = 0.1", "sources",
                          "no random source"),
    # --- 2. nested lists and strings in numeric lists --------------------------------------
    "offsets_nested": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                        "[scenario.trocars]\noffsets_deg = [[-20.0], [0.0]]\n",
                        "scenario.trocars.offsets_deg[0]", "[-20.0]"),
    "offsets_empty": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                       "[scenario.trocars]\noffsets_deg = []\n",
                       "scenario.trocars.offsets_deg", "[]"),
    "offsets_coincide": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                          "[scenario.trocars]\noffsets_deg = [0.0, 0.0]\n",
                          "scenario.trocars.offsets_deg", "[0.0, 0.0]", "distinct"),
    "correlation_sources_nested": C(MC, "[analysis]", "[correlation]\nsources = [[\"a\"]]\n"
                                    "matrix = [[1.0]]\n[analysis]",
                                    "correlation.sources", "[['a']]"),
    "correlation_unknown_source": C(MC, "[analysis]",
                                    "[correlation]\nsources = [\"joint_offset_theta2_deg\", "
                                    "\"eye_tilt_y_deg\"]\nmatrix = [[1.0, 0.1], [0.1, 1.0]]\n"
                                    "[analysis]", "correlation.sources[1]", "'eye_tilt_y_deg'"),
    "correlation_not_pd": C(MC, "[analysis]",
                            "[correlation]\nsources = [\"joint_offset_theta2_deg\", "
                            "\"eye_tilt_x_deg\"]\nmatrix = [[1.0, 1.5], [1.5, 1.0]]\n"
                            "[analysis]", "correlation.matrix", "[-1, 1]"),
    "correlation_matrix_string": C(MC, "[analysis]",
                                   "[correlation]\nsources = [\"joint_offset_theta2_deg\", "
                                   "\"eye_tilt_x_deg\"]\nmatrix = [[1.0, \"x\"], [0.1, 1.0]]\n"
                                   "[analysis]", "correlation.matrix[0][1]", "'x'"),
    "correlation_matrix_ragged": C(MC, "[analysis]",
                                   "[correlation]\nsources = [\"joint_offset_theta2_deg\", "
                                   "\"eye_tilt_x_deg\"]\nmatrix = [[1.0], [0.1, 1.0]]\n"
                                   "[analysis]", "correlation.matrix[0]", "[1.0]"),
    "correlation_missing_matrix": C(MC, "[analysis]",
                                    "[correlation]\nsources = [\"joint_offset_theta2_deg\", "
                                    "\"eye_tilt_x_deg\"]\n[analysis]", "correlation.matrix",
                                    "missing"),
    "targets_string": C(MC, "[[170, 0], [170, 180]]", "[[170, \"0\"], [170, 180]]",
                        "scenario.targets_deg[0]", "[170, '0']"),
    "targets_bool": C(MC, "[[170, 0], [170, 180]]", "[[true, 0], [170, 180]]",
                      "scenario.targets_deg[0]", "[True, 0]"),
    "targets_flat": C(MC, "[[170, 0], [170, 180]]", "[170, 0]",
                      "scenario.targets_deg[0]", "170"),
    "targets_empty": C(MC, "[[170, 0], [170, 180]]", "[]", "scenario.targets_deg", "[]"),
    "targets_missing": C(MC, "targets_deg = [[170, 0], [170, 180]]\n", "",
                         "scenario.targets_deg", "missing"),
    "target_anterior": C(MC, "[[170, 0], [170, 180]]", "[[80, 0], [170, 180]]",
                         "scenario.targets_deg[0]", "[80, 0]", "[90, 180]"),
    "centre_short": C(MC, "centre_deg = [180, 0]", "centre_deg = [180]",
                      "scenario.centre_deg", "[180]"),
    "side_twelve": C(MC, "centre_deg = [180, 0]", "centre_deg = [180, 0]\nside = 12",
                     "scenario.side", "12"),
    "through_image_string": C(MC, "centre_deg = [180, 0]",
                              "centre_deg = [180, 0]\nthrough_image = \"yes\"",
                              "scenario.through_image", "'yes'"),
    "tol_specs_string": C(TOL, "limit = 1.0\nprobability = 0.95\n",
                          "specs = [[\"1.0\", 0.95]]\n", "tolerance.specs[0]", "['1.0', 0.95]"),
    # --- TOML true / inf / nan are not numbers ---------------------------------------------
    "threshold_true": C(MC, "theta2_deg = [0.5, 1.0]", "theta2_deg = [true]",
                        "analysis.thresholds.theta2_deg[0]", "True"),
    "threshold_inf": C(MC, "theta2_deg = [0.5, 1.0]", "theta2_deg = [inf]",
                       "analysis.thresholds.theta2_deg[0]", "inf"),
    "threshold_nan": C(MC, "theta2_deg = [0.5, 1.0]", "theta2_deg = [nan]",
                       "analysis.thresholds.theta2_deg[0]", "nan"),
    "threshold_zero": C(MC, "theta2_deg = [0.5, 1.0]", "theta2_deg = [0.0]",
                        "analysis.thresholds.theta2_deg[0]", "0.0"),
    "threshold_unknown_output": C(MC, "theta2_deg = [0.5, 1.0]", "theta3_deg = [0.5]",
                                  "analysis.thresholds.theta3_deg", "did you mean"),
    "radius_inf": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n[scenario.eye]\n"
                    "radius_mm = inf\n", "scenario.eye.radius_mm", "inf"),
    # --- analysis keys -------------------------------------------------------------------
    "samples_string": C(MC, "samples = 2048", "samples = \"many\"", "analysis.samples",
                        "'many'"),
    "samples_fraction": C(MC, "samples = 2048", "samples = 1500.5", "analysis.samples",
                          "1500.5"),
    "samples_bool": C(MC, "samples = 2048", "samples = true", "analysis.samples", "True"),
    "samples_one": C(MC, "samples = 2048", "samples = 1", "analysis.samples", "1"),
    "seed_negative": C(MC, "seed = 4", "seed = -1", "analysis.seed", "-1"),
    "seed_too_big": C(MC, "seed = 4", "seed = 9223372036854775807\nsampler = 3",
                      "analysis.sampler", "3"),
    "sampler_unknown": C(MC, "seed = 4", "seed = 4\nsampler = \"halton\"", "analysis.sampler",
                         "'halton'"),
    "chunk_zero": C(MC, "seed = 4", "seed = 4\nchunk_size = 0", "analysis.chunk_size", "0"),
    "quantile_above_one": C(MC, "seed = 4", "seed = 4\nquantiles = [0.5, 1.5]",
                            "analysis.quantiles[1]", "1.5"),
    "quantiles_nested": C(MC, "seed = 4", "seed = 4\nquantiles = [[0.5]]",
                          "analysis.quantiles[0]", "[0.5]"),
    "quantiles_string": C(MC, "seed = 4", "seed = 4\nquantiles = \"0.5\"",
                          "analysis.quantiles", "'0.5'"),
    "keep_samples_string": C(MC, "seed = 4", "seed = 4\nkeep_samples = \"yes\"",
                             "analysis.keep_samples", "'yes'"),
    "compare_linear_number": C(MC, "seed = 4", "seed = 4\ncompare_linear = 1",
                               "analysis.compare_linear", "1"),
    "analysis_key_misspelt": C(MC, "seed = 4", "seed = 4\nsamplez = 3", "analysis.samplez",
                               "did you mean 'samples'"),
    "compare_unknown_experiment": C(MC, "[analysis]", "[compare]\nexperiment = \"mars\"\n"
                                    "[analysis]", "compare.experiment", "'mars'"),
    # --- which kind uses what ------------------------------------------------------------
    "bootstrap_in_montecarlo": C(MC, "seed = 4", "seed = 4\nbootstrap = 50",
                                 "analysis.bootstrap", "50", "sobol"),
    "map_table_in_montecarlo": C(MC, "[analysis]", "[map]\nthreshold_mm = 1.0\n[analysis]",
                                 "map", "threshold_mm"),
    "samples_in_sweep": C(SWEEP, "[sweep]", "[analysis]\nsamples = 10\n[sweep]",
                          "analysis.samples", "10"),
    "sources_in_sweep": C(SWEEP, "[sweep]", "[sources]\ntrocar_roll_deg = \"default\"\n[sweep]",
                          "sources", "trocar_roll_deg"),
    "variants_in_sobol": C(SOBOL, "[analysis]", "[variants.a]\nexperiment = \"function5\"\n"
                           "[analysis]", "variants", "kind = sobol"),
    "convergence_in_sobol": C(SOBOL, "samples = 256", "samples = 256\nconvergence = true",
                              "analysis.convergence", "True"),
    "bootstrap_negative": C(SOBOL, "samples = 256", "samples = 256\nbootstrap = -1",
                            "analysis.bootstrap", "-1"),
    "sobol_not_power_of_two": C(SOBOL, "samples = 256", "samples = 300", "analysis.samples",
                                "300", "power of two"),
    # --- 2. tolerance keys, at parse time --------------------------------------------------
    "tol_outputs_limits_lengths": C(TOL, "output = \"theta2_deg\"\nlimit = 1.0\n",
                                    "outputs = [\"theta2_deg\", \"theta4_deg\"]\n"
                                    "limits = [1.0]\n", "tolerance.limits", "[1.0]"),
    "tol_unknown_output": C(TOL, "output = \"theta2_deg\"", "output = \"theta5_deg\"",
                            "tolerance.output", "'theta5_deg'"),
    "tol_unknown_outputs": C(TOL, "output = \"theta2_deg\"", "outputs = [\"tip\"]",
                             "tolerance.outputs[0]", "'tip'"),
    "tol_limits_string": C(TOL, "output = \"theta2_deg\"\nlimit = 1.0\n",
                           "outputs = [\"theta2_deg\"]\nlimits = [\"one\"]\n",
                           "tolerance.limits[0]", "'one'"),
    "tol_specs_probability": C(TOL, "limit = 1.0\nprobability = 0.95\n",
                               "specs = [[1.0, 1.5]]\n", "tolerance.specs[0]", "[1.0, 1.5]"),
    "tol_specs_probability_zero": C(TOL, "limit = 1.0\nprobability = 0.95\n",
                                    "specs = [[1.0, 0]]\n", "tolerance.specs[0]", "[1.0, 0]"),
    "tol_verify_zero": C(TOL, "probability = 0.95", "probability = 0.95\nverify_samples = 0",
                         "tolerance.verify_samples", "0"),
    "tol_output_and_outputs": C(TOL, "output = \"theta2_deg\"", "output = \"theta2_deg\"\n"
                                "outputs = [\"theta4_deg\"]", "tolerance.output",
                                "tolerance.outputs"),
    "tol_limit_with_specs": C(TOL, "probability = 0.95\n", "specs = [[1.0, 0.9]]\n",
                              "tolerance.limit", "tolerance.specs"),
    "tol_cost_without_costs": C(TOL, "probability = 0.95", "probability = 0.95\n"
                                "allocation = \"cost\"", "tolerance.allocation", "'cost'"),
    "tol_cost_with_equal": C(TOL, "sd = 0.3", "sd = 0.3\ncost = 2.0",
                             "sources.instrument_offset_x_mm.cost", "2", "equal"),
    "tol_probability_one": C(TOL, "probability = 0.95", "probability = 1.0",
                             "tolerance.probability", "1.0"),
    "tol_limit_negative": C(TOL, "limit = 1.0", "limit = -1.0", "tolerance.limit", "-1.0"),
    "tol_combined_limits": TOL_ADD("[[tolerance.combined]]\noutputs = [\"tip_error_mm\", "
                                   "\"tip_gap_mm\"]\nlimits = [0.5]\n",
                                   "tolerance.combined[0].limits", "[0.5]",
                                   "one limit per output"),
    "tol_combined_unknown_output": TOL_ADD("[[tolerance.combined]]\noutputs = [\"tip_gap\"]\n"
                                           "limits = [0.5]\n",
                                           "tolerance.combined[0].outputs[0]", "'tip_gap'",
                                           "did you mean 'tip_gap_mm'"),
    "tol_combined_missing_limits": TOL_ADD("[[tolerance.combined]]\noutputs = [\"tip_gap_mm\"]\n",
                                           "tolerance.combined[0].limits", "missing"),
    "tol_combined_not_tables": TOL_ADD("combined = [1, 2]\n", "tolerance.combined", "[1, 2]"),
    "tol_combined_unknown_key": TOL_ADD("[[tolerance.combined]]\noutputs = [\"tip_gap_mm\"]\n"
                                        "limits = [0.5]\nlimt = 1\n",
                                        "tolerance.combined[0].limt", "did you mean 'limits'"),
    "tol_conditional_unknown": C(TOL, "probability = 0.95", "probability = 0.95\n"
                                 "conditional = [\"joint_offset_theta2\"]",
                                 "tolerance.conditional[0]", "'joint_offset_theta2'",
                                 "did you mean 'joint_offset_theta2_deg'"),
    "tol_conditional_not_random": C(TOL, "probability = 0.95", "probability = 0.95\n"
                                    "conditional = [\"trocar_roll_deg\"]",
                                    "tolerance.conditional[0]", "'trocar_roll_deg'",
                                    "a random source of the study"),
    "tol_conditional_group_of_all": C(TOL, "probability = 0.95", "probability = 0.95\n"
                                      "conditional = [[\"joint_offset_theta2_deg\", "
                                      "\"instrument_offset_x_mm\"]]",
                                      "tolerance.conditional[0]", "leaves some source held"),
    "tol_conditional_number": C(TOL, "probability = 0.95", "probability = 0.95\n"
                                "conditional = [3]", "tolerance.conditional[0]", "3"),
    "tol_floor_above_sd": C(TOL, "sd = 0.3", "sd = 0.3\nfloor = 0.5",
                            "sources.instrument_offset_x_mm.floor", "0.5", "<= the source's SD"),
    "tol_floor_negative": C(TOL, "sd = 0.3", "sd = 0.3\nfloor = -0.1",
                            "sources.instrument_offset_x_mm.floor", "-0.1"),
    "floor_in_montecarlo": C(MC, "sd = 0.5\n", "sd = 0.5\nfloor = 0.1\n",
                             "sources.joint_offset_theta2_deg.floor", "kind = montecarlo"),
    "landing_not_a_flag": C(MC, "seed = 4\n", "seed = 4\nlanding = 1\n", "analysis.landing",
                            "true or false"),
    "tol_in_montecarlo": C(MC, "[analysis]", "[tolerance]\nlimit = 1.0\n[analysis]",
                           "tolerance", "kind = tolerance"),
    # --- 2. sweeps, at parse time ----------------------------------------------------------
    "sweep_nan": C(SWEEP, "[-1, 0, 1]", "[-1, nan, 1]", "sweep.trocar_roll_deg[1]", "nan"),
    "sweep_string": C(SWEEP, "[-1, 0, 1]", "[-1, \"0\", 1]", "sweep.trocar_roll_deg[1]",
                      "'0'"),
    "sweep_not_list": C(SWEEP, "[-1, 0, 1]", "5", "sweep.trocar_roll_deg", "5"),
    "sweep_unknown_source": C(SWEEP, "trocar_roll_deg", "trocar_rol_deg",
                              "sweep.trocar_rol_deg", "did you mean 'trocar_roll_deg'"),
    "sweep_angle_huge": C(SWEEP, "[-1, 0, 1]", "[-1, 0, 100]", "sweep.trocar_roll_deg[2]",
                          "100"),
    "sweep_radius_negative": C(SWEEP, "trocar_roll_deg = [-1, 0, 1]",
                               "eye_radius_mm = [-20, 0, 1]", "sweep.eye_radius_mm[0]", "-20"),
    "sweep_in_montecarlo": C(MC, "[analysis]", "[sweep]\ntrocar_roll_deg = [0, 1]\n"
                             "[analysis]", "sweep", "kind = sweep"),
    # --- 3. physical limits ----------------------------------------------------------------
    "radius_negative": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                         "[scenario.eye]\nradius_mm = -12.1\n", "scenario.eye.radius_mm",
                         "-12.1"),
    "laterality_unknown": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                            "[scenario.eye]\nlaterality = \"lft\"\n",
                            "scenario.eye.laterality", "'lft'", "did you mean 'left'"),
    "radius_zero": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                     "[scenario.eye]\nradius_mm = 0\n", "scenario.eye.radius_mm", "0"),
    "radius_inside_ring": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                            "[scenario.eye]\nradius_mm = 5\n", "scenario.eye.radius_mm", "5"),
    "ring_outside_eye": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                          "[scenario.trocars]\nring_radius_mm = 13.0\n",
                          "scenario.trocars.ring_radius_mm", "13.0"),
    "instrument_negative": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                             "[scenario.instrument]\nlength_mm = -35\n",
                             "scenario.instrument.length_mm", "-35"),
    "insert_negative": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                         "[scenario.instrument]\ninsert_mm = -1\n",
                         "scenario.instrument.insert_mm", "-1"),
    "insert_deeper_than_instrument": C(MC, "centre_deg = [180, 0]\n",
                                       "centre_deg = [180, 0]\n[scenario.instrument]\n"
                                       "insert_mm = 40\n", "scenario.instrument.insert_mm",
                                       "40"),
    "nodal_negative": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                        "through_image = true\n[scenario.eye]\nnodal_mm = -1\n",
                        "scenario.eye.nodal_mm", "-1"),
    "nodal_outside_eye": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                           "through_image = true\n[scenario.eye]\nnodal_mm = 30\n",
                           "scenario.eye.nodal_mm", "30"),
    "kappa_89": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                  "through_image = true\n[scenario.eye]\nkappa_deg = 89\n",
                  "scenario.eye.kappa_deg", "89"),
    "d_pixel_zero": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                      "through_image = true\n[scenario.image]\nd_pixel = 0\n",
                      "scenario.image.d_pixel", "0"),
    "fov_200": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                 "through_image = true\n[scenario.image]\nfov_deg = 200\n",
                 "scenario.image.fov_deg", "200"),
    "tilt_limit_90": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                       "[scenario.planner]\ntilt_limit_deg = 90\n",
                       "scenario.planner.tilt_limit_deg", "90"),
    "max_depth_zero": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                        "[scenario.planner]\nmax_depth_mm = 0\n",
                        "scenario.planner.max_depth_mm", "0"),
    "selection_unknown": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                           "[scenario.planner]\ntrocar_selection = \"closest\"\n",
                           "scenario.planner.trocar_selection", "'closest'"),
    "stroke_zero": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                     "[scenario.robot]\nstroke_mm = 0\n", "scenario.robot.stroke_mm", "0"),
    "stroke_offset_beyond_stroke": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                                     "[scenario.robot]\nstroke_offset_mm = 20\n",
                                     "scenario.robot.stroke_offset_mm", "20"),
    "grid_step_beyond_stroke": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                                 "[scenario.robot]\ngrid_step_mm = 50\n",
                                 "scenario.robot.grid_step_mm", "50"),
    "robot_key_unknown": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                           "[scenario.robot]\nlever = 80\n", "scenario.robot.lever",
                           "did you mean 'lever_mm'"),
    "radius_source_too_wide": C(MC, "[analysis]", "[sources.eye_radius_mm]\nsd = 2.0\n"
                                "[analysis]", "sources.eye_radius_mm", "sd 2"),
    "kappa_source_too_wide": Case(MC, (("centre_deg = [180, 0]\n",
                                        "centre_deg = [180, 0]\nthrough_image = true\n"),
                                       ("[analysis]", "[sources.kappa_deg]\ndistribution = "
                                        "\"uniform\"\nlow = -30\nhigh = 30\n[analysis]")),
                                  ("sources.kappa_deg", "uniform(-30, 30)")),
    "roll_source_too_wide": C(MC, "[analysis]", "[sources.trocar_roll_deg]\ndistribution = "
                              "\"uniform\"\nlow = -90\nhigh = 90\n[analysis]",
                              "sources.trocar_roll_deg", "uniform(-90, 90)"),
    "kappa_source_without_image": C(MC, "[analysis]", "[sources.kappa_deg]\nsd = 1.0\n"
                                    "[analysis]", "sources.kappa_deg", "through_image"),
    "d_pixel_sweep_without_image": C(SWEEP, "trocar_roll_deg", "d_pixel_percent",
                                     "sweep.d_pixel_percent", "through_image"),
    "image_without_image": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                             "[scenario.image]\nfov_deg = 60\n", "scenario.image",
                             "through_image"),
    "clicks_outside_image": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                              "through_image = true\n[scenario.image]\nfov_deg = 5\n",
                              "scenario.targets_deg", "outside the fundus image"),
    # --- 4. resource limits ----------------------------------------------------------------
    "samples_1e15": C(MC, "samples = 2048", "samples = 1000000000000000", "analysis.samples",
                      "1000000000000000"),
    "samples_long_run": C(MC, "samples = 2048", "samples = 2000000000", "analysis.samples",
                          "2000000000", "--allow-long"),
    "lhs_huge": C(MC, "samples = 2048", "samples = 400000000\nsampler = \"lhs\"",
                  "analysis.samples", "400000000", "GiB"),
    "sobol_sampler_beyond_scipy": C(MC, "samples = 2048", "samples = 2147483648\n"
                                    "sampler = \"sobol\"", "analysis.samples", "2147483648"),
    "chunk_1e10": C(MC, "seed = 4", "seed = 4\nchunk_size = 10000000000",
                    "analysis.chunk_size", "10000000000"),
    "chunk_times_targets": Case(MC, (("samples = 2048", "chunk_size = 1048576\n"
                                      "samples = 2097152"),
                                     ("[[170, 0], [170, 180]]",
                                      "[[170, 0], [170, 90], [170, 180], [170, 270], "
                                      "[160, 0]]")),
                                ("analysis.chunk_size", "1048576", "5 targets")),
    "keep_samples_huge": C(MC, "samples = 2048", "keep_samples = true\n"
                           "samples = 2000000", "analysis.keep_samples", "True"),
    "map_step_tiny": C(MAP, "theta_step_deg = 10", "theta_step_deg = 0.0001",
                       "map.theta_step_deg", "0.0001"),
    "map_step_beyond_max": C(MAP, "theta_step_deg = 10", "theta_step_deg = 30",
                             "map.theta_step_deg", "30"),
    "map_samples_memory": C(MAP, "samples = 256", "samples = 1000000", "analysis.samples",
                            "1000000", "GiB"),
    "map_phi_negative": C(MAP, "phi_step_deg = 90", "phi_step_deg = -90", "map.phi_step_deg",
                          "-90"),
    "sobol_memory": C(SOBOL, "samples = 256", "samples = 268435456", "analysis.samples",
                      "268435456", "GiB"),
    "offsets_almost_equal": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                              "[scenario.trocars]\noffsets_deg = [0.0, 1e-12]\n",
                              "scenario.trocars.offsets_deg[1]", "1e-12"),
    "offsets_equal_modulo_360": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                                  "[scenario.trocars]\noffsets_deg = [180.0, -179.9999999]\n",
                                  "scenario.trocars.offsets_deg[1]", "-179.9999999"),
    "targets_duplicated": C(MC, "[[170, 0], [170, 180]]", "[[170, 0], [170, 360]]",
                            "scenario.targets_deg[1]", "[170.0, 360.0]"),
    "soft_temperature_tiny": C(MC, "centre_deg = [180, 0]\n", "centre_deg = [180, 0]\n"
                               "[scenario.planner]\ntrocar_selection = \"soft\"\n"
                               "selection_temperature_mm = 1e-300\n",
                               "scenario.planner.selection_temperature_mm", "1e-300"),
    "sweep_one_value": C(SWEEP, "[-1, 0, 1]", "[0]", "sweep.trocar_roll_deg", "[0]"),
    "sweep_repeated_value": C(SWEEP, "[-1, 0, 1]", "[1, 1, 1]", "sweep.trocar_roll_deg",
                              "[1, 1, 1]", "two different"),
    "correlation_diagonal_off": C(MC, "[analysis]",
                                  "[correlation]\nsources = [\"joint_offset_theta2_deg\", "
                                  "\"eye_tilt_x_deg\"]\nmatrix = [[1.000009, 0.1], [0.1, 1.0]]\n"
                                  "[analysis]", "correlation.matrix", "[0][0] = 1.000009"),
    "correlation_asymmetric": C(MC, "[analysis]",
                                "[correlation]\nsources = [\"joint_offset_theta2_deg\", "
                                "\"eye_tilt_x_deg\"]\nmatrix = [[1.0, 0.5], [0.500004, 1.0]]\n"
                                "[analysis]", "correlation.matrix", "0.500004"),
    "key_with_escape": C(MC, "seed = 4", "seed = 4\n\"\\u001b[31mred\" = 1",
                         "analysis.\\x1b[31mred"),
    # --- variants ----------------------------------------------------------------------------
    "variant_bad_experiment": C(MC, "[analysis]", "[variants.v]\nexperiment = \"mars\"\n"
                                "[analysis]", "variants.v.experiment", "'mars'"),
    "variant_bad_sd": C(MC, "[analysis]", "[variants.v.sources.trocar_roll_deg]\nsd = -1\n"
                        "[analysis]", "variants.v.sources.trocar_roll_deg.sd", "-1"),
    "variant_unknown_key": C(MC, "[analysis]", "[variants.v]\nexperimen = \"function5\"\n"
                             "[analysis]", "variants.v.experimen", "did you mean 'experiment'"),
    "variant_bad_name": C(MC, "[analysis]", "[variants.\"a b\"]\nexperiment = \"function5\"\n"
                          "[analysis]", "variants.a b", "name"),
    "variant_is_number": C(MC, "[analysis]", "[variants]\nv = 5\n[analysis]", "variants.v",
                           "5"),
    "variant_sources_scalar": C(MC, "[analysis]", "[variants.v]\nsources = 3\n[analysis]",
                                "variants.v.sources", "3"),
    "variant_unknown_source": C(MC, "[analysis]", "[variants.v.sources.trocar_rol_deg]\n"
                                "sd = 1\n[analysis]", "variants.v.sources.trocar_rol_deg",
                                "did you mean"),
    # --- issue 12: belief options, scopes, the experiment design, findings by option ---
    "belief_unknown_option": C(MC, "[analysis]", "[scenario.belief]\nrcm = \"trocar\"\n"
                               "[analysis]", "scenario.belief.rcm", "'trocar'",
                               "true_trocar / believed_trocar"),
    "belief_unknown_key": C(MC, "[analysis]", "[scenario.belief]\ntrocar_positon = "
                            "\"tracked\"\n[analysis]", "scenario.belief.trocar_positon",
                            "did you mean 'trocar_position'"),
    "belief_flag_not_bool": C(MC, "[analysis]", "[scenario.belief]\nplacement_known = 1\n"
                              "[analysis]", "scenario.belief.placement_known", "1",
                              "true or false"),
    "belief_tracked_unknown_placement": C(MC, "[analysis]", "[scenario.belief]\n"
                                          "trocar_position = \"tracked\"\n"
                                          "placement_known = false\n[analysis]",
                                          "scenario.belief.placement_known", "False",
                                          "tracker sees the planted trocar"),
    "scope_unknown": C(MC, "sd = 0.5\n", "sd = 0.5\nscope = \"experiment\"\n",
                       "sources.joint_offset_theta2_deg.scope", "'experiment'",
                       "session / trial / target"),
    "scope_not_string": C(MC, "sd = 0.5\n", "sd = 0.5\nscope = 3\n",
                          "sources.joint_offset_theta2_deg.scope", "3"),
    "correlated_scopes_differ": C(MC, "[analysis]", "[correlation]\nsources = "
                                  "[\"joint_offset_theta2_deg\", \"eye_tilt_x_deg\"]\n"
                                  "matrix = [[1, 0.2], [0.2, 1]]\n[analysis]",
                                  "correlation.sources[1]", "'eye_tilt_x_deg'",
                                  "scope 'target'"),
    "compare_trials_too_few": C(MC, "[analysis]", "[compare]\nexperiment = \"function5\"\n"
                                "trials = 1\n[analysis]", "compare.trials", "1",
                                "an integer in [2, 1000]"),
    "compare_replications_float": C(MC, "[analysis]", "[compare]\nexperiment = "
                                    "\"function5\"\nreplications = 10.5\n[analysis]",
                                    "compare.replications", "10.5"),
    "compare_interval_one": C(MC, "[analysis]", "[compare]\nexperiment = \"function5\"\n"
                              "interval = 1.0\n[analysis]", "compare.interval", "1.0",
                              "(0, 1)"),
    "linear_compare_trials": C(MC.replace('kind = "montecarlo"', 'kind = "linear"').split(
        "[analysis]")[0], "[sources.joint_offset_theta2_deg]", "[compare]\nexperiment = "
        "\"function5\"\ntrials = 4\n[sources.joint_offset_theta2_deg]", "compare.trials"),
    "findings_options_without_seed_sweep": C(SWEEP, "[sweep]", "[findings]\n"
                                             "belief_options = true\n[sweep]",
                                             "findings.belief_options", "True",
                                             "sweeps every source"),
    "findings_unknown_key": C(SWEEP, "[sweep]", "[findings]\nbelief = true\n[sweep]",
                              "findings.belief", "did you mean 'belief_options'"),
    # --- the design kind (issue 15) ---------------------------------------------------------
    "design_bounds_reversed": C(DESIGN, "ring_radius_mm = [8.3, 9.0]", "ring_radius_mm = "
                                "[9.0, 8.3]", "design.variables.trocars.ring_radius_mm",
                                "[9.0, 8.3]", "low < high"),
    "design_bounds_miss_baseline": C(DESIGN, "ring_radius_mm = [8.3, 9.0]", "ring_radius_mm "
                                     "= [8.3, 8.5]", "design.variables.trocars.ring_radius_mm",
                                     "[8.3, 8.5]", "8.77141 mm"),
    "design_bound_off_the_eye": C(DESIGN, "ring_radius_mm = [8.3, 9.0]", "ring_radius_mm = "
                                  "[8.3, 12.5]", "design.variables.trocars.ring_radius_mm",
                                  "12.5"),
    "design_unknown_parameter": C(DESIGN, "trocars.ring_radius_mm", "trocars.radius_mm",
                                  "design.variables.trocars.radius_mm",
                                  "trocars.ring_radius_mm"),
    "design_no_variables": C(DESIGN, "[design.variables]\ntrocars.ring_radius_mm = "
                             "[8.3, 9.0]\n", "", "design.variables is missing",
                             "trocars.ring_radius_mm"),
    "design_missing_objective": Case(without(DESIGN, "design.objective"), (),
                                     ("design.objective is missing", "probability")),
    "design_objective_without_limits": C(DESIGN, "limits = [0.5]\n", "",
                                         "design.objective.limits", "missing"),
    "design_objective_unknown_output": C(DESIGN, '["tip_error_mm"]', '["tip_mm"]',
                                         "design.objective.outputs", "tip_mm"),
    "design_offset_boxes_overlap": C(DESIGN, "[design.objective]", "trocars.offsets_deg = "
                                     "[[-40, -11], [-12, 10], [11, 40]]\n[design.objective]",
                                     "design.variables.trocars.offsets_deg[1]",
                                     "[-12.0, 10.0]"),
    "design_temperatures_rising": C(DESIGN, "samples = 256", "samples = 256\n"
                                    "temperatures = [0.05, 0.2]", "design.temperatures",
                                    "[0.05, 0.2]", "decreasing"),
    "design_constraint_unknown_flag": C(DESIGN, "[design.objective]", "[design.constraints]\n"
                                        "tilt_limited = 0.1\n[design.objective]",
                                        "design.constraints.tilt_limited", "0.1"),
    "design_region_with_centre": C(DESIGN, "[design.objective]", "[design.region]\n"
                                   "pole_angle_max_deg = 20\n[design.objective]",
                                   "scenario.centre_deg", "[180, 0]"),

    # --- the calibration kind ---------------------------------------------------------
    "cal_no_experiment": C(CAL, 'experiment = "function5"\n', "",
                           "calibration.experiment", "missing"),
    "cal_chains_one": C(CAL, "chains = 2", "chains = 1", "calibration.chains", "1",
                        "[2, 16]"),
    "cal_warmup_too_small": C(CAL, "warmup = 100", "warmup = 5", "calibration.warmup", "5"),
    "cal_interval_one": C(CAL, "chains = 2", "interval = 1.0", "calibration.interval", "1.0"),
    "cal_fit_unknown": C(CAL, "chains = 2", 'fit = ["function6"]', "calibration.fit[0]",
                         "'function6'"),
    "cal_fit_without_sources": C(CAL, "chains = 2", 'fit = ["silicon_phantom"]',
                                 "calibration.fit[0]", "'silicon_phantom'",
                                 "with sources"),
    "cal_predict_fitted": C(CAL, "chains = 2", 'predict = ["function5"]',
                            "calibration.predict[0]", "'function5'", "not fitted"),
    "cal_variant_no_experiment": C(CAL, 'experiment = "whole_workflow"\n', "",
                                   "variants.other.experiment", "missing"),
    "cal_variant_same_experiment": C(CAL, 'experiment = "whole_workflow"',
                                     'experiment = "function5"', "variants.other.experiment",
                                     "'function5'"),
    "cal_no_parameters": Case(without(without(CAL, "parameters.kinematics_scale"),
                                      "parameters.alignment_mean_deg"), (),
                              ("parameters", "[]", "1 to 8")),
    "cal_parameter_kind": C(CAL, 'kind = "scale"', 'kind = "factor"',
                            "parameters.kinematics_scale.kind", "'factor'"),
    "cal_parameter_kind_missing": C(CAL, 'kind = "scale"\n', "",
                                    "parameters.kinematics_scale.kind", "missing"),
    "cal_scale_with_source": C(CAL, KIN,
                               'source = "joint_offset_theta2_deg"',
                               "parameters.kinematics_scale.source", "sources"),
    "cal_unknown_source": C(CAL, KIN,
                            'sources = ["joint_offset_theta9_deg"]',
                            "parameters.kinematics_scale.sources[0]",
                            "'joint_offset_theta9_deg'"),
    "cal_scale_of_fixed_source": C(CAL, KIN,
                                   'sources = ["joint_offset_depth_mm"]',
                                   "parameters.kinematics_scale.sources",
                                   "'joint_offset_depth_mm'",
                                   "random"),
    "cal_scale_normal_prior": C(CAL, 'prior = "lognormal"\nmedian = 1.0\nsd_log = 1.0',
                                'prior = "normal"\nmean = 1.0\nsd = 1.0',
                                "parameters.kinematics_scale.prior", "'normal'",
                                "positive"),
    "cal_prior_key_missing": C(CAL, "sd_log = 1.0\n", "",
                               "parameters.kinematics_scale.sd_log", "missing"),
    "cal_prior_key_foreign": C(CAL, "sd_log = 1.0", "sd_log = 1.0\nmean = 2.0",
                               "parameters.kinematics_scale.mean", "2.0", "lognormal"),
    "cal_prior_sd_negative": C(CAL, "mean = 0.0\nsd = 1.0", "mean = 0.0\nsd = -1.0",
                               "parameters.alignment_mean_deg.sd", "-1.0"),
    "cal_uniform_reversed": C(CAL, 'prior = "normal"\nmean = 0.0\nsd = 1.0',
                              'prior = "uniform"\nlow = 1.0\nhigh = 0.5',
                              "parameters.alignment_mean_deg.high", "0.5", "low"),
    "cal_name_without_unit": C(CAL, "[parameters.alignment_mean_deg]",
                               "[parameters.alignment_mean]", "parameters.alignment_mean",
                               "_deg"),
    "cal_two_means_one_source": C(CAL, "[variants.other]", "[parameters.second_deg]\n"
                                  'kind = "mean"\nsource = "robot_alignment_z_deg"\n'
                                  'prior = "normal"\nmean = 0.0\nsd = 1.0\n[variants.other]',
                                  "parameters.second_deg.source", "robot_alignment_z_deg",
                                  "alignment_mean_deg"),
    "cal_parameter_bad_name": C(CAL, "[parameters.alignment_mean_deg]",
                                '[parameters."bad name_deg"]', "parameters.bad name_deg"),
    "cal_compare_table": C(CAL, "[variants.other]", '[compare]\nexperiment = "function5"\n'
                           "[variants.other]", "compare"),
    "cal_correlation_table": C(CAL, "[variants.other]", "[correlation]\nx = 1\n[variants.other]",
                               "correlation"),
}


def _tree(root: Path) -> dict:
    """Every path under root with its content hash (folders as None)."""
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_symlink() or not p.is_file():  # folders, FIFOs: their presence
            out[str(p.relative_to(root))] = "dir" if p.is_dir() else "other"
        else:
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture()
def sandbox(tmp_path, monkeypatch):
    """A working folder with the user's files in it, and HOME inside the tmp tree."""
    root = tmp_path / "work"
    (root / "results" / "old").mkdir(parents=True)
    (root / "notes.txt").write_text("my notes\n")
    (root / "results" / "old" / "data.csv").write_text("1,2,3\n")
    (root / "report.pdf").write_bytes(b"%PDF-1.4 not errorlab's")
    home = tmp_path / "home"
    home.mkdir()
    (home / "thesis.tex").write_text("\\documentclass{article}")
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.chdir(root)
    return root


def _one_line(err: str) -> str:
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def _study_text(case: Case) -> str:
    text = case.base
    for old, new in case.patches:
        assert old in text, old
        text = text.replace(old, new, 1)
    return text


@pytest.fixture()
def no_compute(monkeypatch):
    """A study that passes validation must not run here: fail fast instead."""
    import errorlab.runner

    def refuse(*args, **kwargs):
        raise AssertionError("the bad study passed validation")

    monkeypatch.setattr(errorlab.runner, "compute", refuse)


@pytest.mark.parametrize("name", sorted(STUDY_CASES))
def test_bad_study(name, sandbox, no_compute, capsys):
    case = STUDY_CASES[name]
    path = sandbox / "bad study.toml"
    path.write_text(_study_text(case))
    before = _tree(sandbox.parent)
    rc = main(["run", str(path), "--out", "results/new/run"])
    line = _one_line(capsys.readouterr().err)
    assert rc == 2
    assert str(path) in line, line
    for text in case.expect:
        assert text in line, (text, line)
    assert _tree(sandbox.parent) == before


# --- CLI calls -------------------------------------------------------------------------------

def _good(sandbox: Path) -> Path:
    p = sandbox / "good.toml"
    p.write_text(MC)
    return p


CLI_CASES = {
    "out_empty": (["run", "{good}", "--out", ""], ("--out ''",)),
    "out_current_folder": (["run", "{good}", "--out", "."], ("--out .", "current folder")),
    "out_parent_folder": (["run", "{good}", "--out", ".."], ("--out ..", "above it")),
    "out_home": (["run", "{good}", "--out", "~"], ("--out ~", "home folder")),
    "out_root": (["run", "{good}", "--out", "/"], ("--out /", "root")),
    "out_is_a_file": (["run", "{good}", "--out", "notes.txt"], ("--out notes.txt", "file")),
    "out_foreign_folder": (["run", "{good}", "--out", "results"],
                           ("--out results", "did not write", "old")),
    "out_file_below": (["run", "{good}", "--out", "notes.txt/sub"],
                       ("--out notes.txt/sub", "is a file")),
    "out_proc": (["run", "{good}", "--out", "/proc/errorlab-x"],
                 ("--out /proc/errorlab-x", "cannot create")),
    "samples_negative": (["run", "{good}", "--samples", "-5", "--out", "o"],
                         ("--samples", "-5")),
    "samples_not_a_number": (["run", "{good}", "--samples", "abc"], ("--samples", "'abc'")),
    "seed_negative": (["run", "{good}", "--seed", "-1", "--out", "o"], ("--seed", "-1")),
    "seed_negative_exponent": (["run", "{good}", "--seed", "-1e3"], ("--seed", "'-1e3'")),
    "samples_negative_infinity": (["run", "{good}", "--samples", "-inf"],
                                  ("--samples", "'-inf'")),
    "samples_two_signs": (["run", "{good}", "--samples", "+-5"],
                          ("--samples", "'+-5'", "an integer in decimal digits")),
    "samples_5000_digits": (["run", "{good}", "--samples", "9" * 5000],
                            ("--samples", "'9999", "...'", "an integer in decimal digits")),
    "locate_fov_not_a_number": (["locate", "notes.txt", "--target", "1,2", "--fov-deg", "abc"],
                                ("--fov-deg", "'abc'", "a finite decimal number")),
    "locate_fov_arabic_digits": (["locate", "notes.txt", "--target", "1,2", "--fov-deg", "٤٥"],
                                 ("--fov-deg", "'٤٥'", "a finite decimal number")),
    "locate_reference_infinite": (["locate", "notes.txt", "--target", "1,2",
                                   "--reference-mm", "inf"],
                                  ("--reference-mm", "'inf'", "a finite decimal number")),
    "locate_target_negative_infinity": (["locate", "notes.txt", "--target", "-inf,5"],
                                        ("--target", "'-inf,5'", "finite")),
    "reports_studies_empty": (["reports", "--studies", "", "--out", "rp"],
                              ("--studies ''", "empty")),
    "new_out_empty": (["new", "sweep", "--out", ""], ("--out ''", "not a file name")),
    "new_out_a_folder_name": (["new", "sweep", "--out", "nowhere/"],
                              ("--out 'nowhere/'", "not a file name")),
    "new_out_below_a_file": (["new", "sweep", "--out", "notes.txt/s.toml"],
                             ("--out notes.txt/s.toml", "notes.txt is not a folder")),
    "new_out_name_too_long": (["new", "sweep", "--out", "n" * 300 + ".toml"],
                              ("--out nnnn", "File name too long")),
    "cache_prune_negative_infinity": (["cache", "--prune", "-inf"],
                                      ("--prune", "'-inf'", "number >= 0")),
    "cache_prune_negative_exponent": (["cache", "--prune", "-2E1"], ("--prune", "'-2E1'")),
    "samples_override_not_power_of_two": (["run", "{sobol}", "--samples", "300", "--out", "o"],
                                          ("--samples", "300", "power of two")),
    "study_missing": (["run", "missing.toml"], ("missing.toml", "no such study file")),
    "new_unknown_kind": (["new", "sweeep"], ("KIND", "'sweeep'", "did you mean 'sweep'")),
    "new_over_a_file": (["new", "sweep", "--out", "notes.txt"],
                        ("--out notes.txt", "already exists")),
    "new_in_a_missing_folder": (["new", "sweep", "--out", "nowhere/s.toml"],
                                ("--out nowhere/s.toml", "does not exist")),
    "check_missing": (["check", "missing.toml"], ("missing.toml", "no such study file")),
    "check_bad_key": (["check", "{tol_typo}"], ("tolerance.limt", "did you mean 'limit'")),
    "study_is_folder": (["run", "results"], ("results", "folder")),
    "study_binary": (["run", "{binary}"], ("binary.toml", "UTF-8")),
    "study_bad_toml": (["run", "{badtoml}"], ("bad.toml", "not valid TOML")),
    "unknown_command": (["frobnicate"], ("frobnicate",)),
    "unknown_flag": (["run", "{good}", "--sample", "5"], ("--sample",)),
    "bench_samples_negative": (["bench", "--samples", "-5"], ("--samples", "-5")),
    "bench_samples_zero": (["bench", "--samples", "0"], ("--samples", "0")),
    "bench_loop_zero": (["bench", "--loop-samples", "0"], ("--loop-samples", "0")),
    "reports_no_folder": (["reports", "--studies", "nowhere"], ("nowhere", "no such folder")),
    "reports_out_empty": (["reports", "--studies", "studies", "--out", ""], ("--out ''",)),
    "reports_out_foreign": (["reports", "--studies", "studies", "--out", "results"],
                            ("(for study old: results/old)", "did not write", "data.csv")),
    "locate_missing_image": (["locate", "nope.png", "--target", "1,2"], ("nope.png",)),
    "locate_bad_target": (["locate", "notes.txt", "--target", "x"], ("--target", "'x'")),
    # -1,2 is read as the target (argparse before 3.13: "expected one argument")
    "locate_negative_target": (["locate", "notes.txt", "--target", "-1,2"],
                               ("notes.txt", "not an image file")),
    "study_fifo": (["run", "{fifo}"], ("fifo.toml", "not a regular file")),
    "study_device": (["run", "/dev/null"], ("/dev/null", "not a regular file")),
    "study_name_too_long": (["run", "x" * 300 + ".toml"], ("xxxx", "File name too long")),
    "study_nested_deeply": (["run", "{deep}"], ("deep.toml", "nested too deeply")),
    "study_too_large": (["run", "{huge}"], ("huge.toml", "larger than 1 MiB")),
    "out_name_too_long": (["run", "{good}", "--out", "a" * 256], ("--out aaaa", "too long")),
    "out_middle_too_long": (["run", "{good}", "--out", "x/" + "c" * 300 + "/y"],
                            ("--out x/cccc", "too long")),
    "out_unknown_user": (["run", "{good}", "--out", "~nosuchuser/x"],
                         ("--out ~nosuchuser/x", "not a known home folder")),
    "out_inside_a_result": (["run", "{good}", "--out", "res/inner"],
                            ("--out res/inner", "inside the errorlab result")),
    "out_old_result_with_user_file": (["run", "{good}", "--out", "oldres"],
                                      ("--out oldres", "did not write", "measurements.csv")),
    "samples_unicode_digits": (["run", "{good}", "--samples", "٢٠٤٨"], ("--samples",)),
    "samples_for_a_sweep": (["run", "{sweep}", "--samples", "5000", "--out", "o"],
                            ("--samples 5000", "not used by kind = sweep")),
    "default_out_is_foreign": (["run", "{named_results}"],
                               ("the default output folder out/old", "did not write")),
    "reports_out_root": (["reports", "--studies", "studies", "--out", "/"],
                         ("--out /", "root")),
    "reports_out_home": (["reports", "--studies", "studies", "--out", "~"],
                         ("--out ~", "home folder")),
    "reports_duplicate_names": (["reports", "--studies", "dupes", "--out", "rp"],
                                ("study.name = 'same'", "also the name of")),
    "reports_studies_too_long": (["reports", "--studies", "q" * 300], ("--studies", "qqq")),
    "locate_path_too_long": (["locate", "p" * 300 + ".png", "--target", "1,1"], ("pppp",)),
    "bench_samples_huge": (["bench", "--samples", "10000000000"], ("--samples",)),
    "bench_chunk_below_a_block": (["bench", "--chunk-size", "100"],
                                  ("--chunk-size = 100", "[1024, 5e+07]")),
    "bench_chunk_huge": (["bench", "--chunk-size", "100000000"], ("--chunk-size",)),
    "bench_chunk_not_integer": (["bench", "--chunk-size", "2e5"], ("--chunk-size", "2e5")),
    "bench_sobol_with_chunk": (["bench", "--sobol", "--chunk-size", "4096"],
                               ("bench --sobol: --chunk-size", "not used")),
    "bench_sobol_with_no_study": (["bench", "--sobol", "--no-study"], ("--no-study",)),
    "bench_sobol_n_without_sobol": (["bench", "--sobol-n", "1024"],
                                    ("--sobol-n", "add --sobol")),
}


def _run(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's usage errors
        return exc.code


@pytest.mark.parametrize("name", sorted(CLI_CASES))
def test_bad_cli_call(name, sandbox, no_compute, capsys):
    argv, expect = CLI_CASES[name]
    good = _good(sandbox)
    (sandbox / "studies").mkdir()
    (sandbox / "studies" / "a.toml").write_text(MC.replace("[study]", "[study]\nname = \"old\""))
    sobol = sandbox / "sobol.toml"
    sobol.write_text(SOBOL)
    binary = sandbox / "binary.toml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe\x00\x01")
    bad = sandbox / "bad.toml"
    bad.write_text("[study\nkind=")
    os.mkfifo(sandbox / "fifo.toml")
    (sandbox / "deep.toml").write_text("[scenario]\ntargets_deg = " + "[" * 600 + "]" * 600)
    (sandbox / "huge.toml").write_text(MC + "# " + "x" * 2**20 + "\n")
    (sandbox / "sweep.toml").write_text(SWEEP)
    (sandbox / "tol_typo.toml").write_text(TOL.replace("limit = 1.0", "limt = 1.0"))
    (sandbox / "named.toml").write_text(MC.replace("[study]", "[study]\nname = \"old\""))
    (sandbox / "out" / "old").mkdir(parents=True)
    (sandbox / "out" / "old" / "mine.txt").write_text("mine")
    (sandbox / "dupes").mkdir()
    for n in ("a", "b"):
        (sandbox / "dupes" / f"{n}.toml").write_text(
            MC.replace("[study]", "[study]\nname = \"same\""))
    _result_folder(sandbox / "res")
    old = sandbox / "oldres"  # an errorlab 0.1 result: no list of its files
    old.mkdir()
    (old / "summary.json").write_text('{"schema_version": 1, "errorlab_version": "0.1.0"}')
    (old / "measurements.csv").write_text("1,2\n")
    argv = [a.format(good=good, sobol=sobol, binary=binary, badtoml=bad,
                     fifo=sandbox / "fifo.toml", deep=sandbox / "deep.toml",
                     huge=sandbox / "huge.toml", sweep=sandbox / "sweep.toml",
                     named_results=sandbox / "named.toml",
                     tol_typo=sandbox / "tol_typo.toml") for a in argv]
    before = _tree(sandbox.parent)
    rc = _run(argv)
    line = _one_line(capsys.readouterr().err)
    assert rc == 2, line
    for text in expect:
        assert text in line, (text, line)
    assert _tree(sandbox.parent) == before


def test_corpus_covers_every_class():
    assert len(STUDY_CASES) + len(CLI_CASES) >= 80


def test_byte_order_mark_is_accepted(sandbox):
    from errorlab.study import load_study

    p = sandbox / "bom.toml"
    p.write_bytes("\ufeff".encode() + MC.encode())
    assert load_study(p).kind == "montecarlo"


# --- writing: never destructive, nothing left behind -------------------------------------

def _result_folder(path: Path) -> None:
    """A folder as errorlab writes it (its summary lists its files)."""
    (path / "figures").mkdir(parents=True)
    (path / "figures" / "a.png").write_bytes(b"png")
    (path / "per_target.csv").write_text("x\n1\n")
    (path / "summary.json").write_text(
        '{"schema_version": 1, "errorlab_version": "0", '
        '"files": ["figures/a.png", "per_target.csv", "summary.json"]}')


@pytest.mark.parametrize("interrupt", [KeyboardInterrupt, OSError, "signal"])
def test_a_failed_write_leaves_nothing_behind(sandbox, interrupt):
    from errorlab import results

    def write(tmp):
        (tmp / "summary.json").write_text("{}")
        if interrupt == "signal":
            # what the command line's SIGTERM/SIGINT handler does before it exits
            results.abort_writes()
            raise SystemExit(143)
        raise interrupt()

    before = _tree(sandbox.parent)
    with pytest.raises(SystemExit if interrupt == "signal" else interrupt):
        results.write_result("new/deep/out", write)
    assert _tree(sandbox.parent) == before  # no parents, no temporary folder


def test_a_failed_replacement_keeps_the_old_result(sandbox):
    from errorlab.results import write_result

    _result_folder(sandbox / "res")
    before = _tree(sandbox.parent)

    def write(tmp):
        (tmp / "summary.json").write_text("{}")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_result("res", write)
    assert _tree(sandbox.parent) == before


def test_a_result_is_replaced_whole(sandbox):
    from errorlab.results import write_result

    _result_folder(sandbox / "res")

    def write(tmp):
        (tmp / "summary.json").write_text('{"schema_version": 1, "errorlab_version": "0"}')

    write_result("res", write)
    assert sorted(p.name for p in (sandbox / "res").iterdir()) == ["summary.json"]
    assert not list(sandbox.glob(".errorlab-*"))


@pytest.mark.parametrize("extra", ["notes.txt", "figures/mine.txt", "sub/x.csv"])
def test_a_result_with_a_foreign_file_is_refused(sandbox, extra):
    from errorlab.errors import InputError
    from errorlab.results import check_out

    _result_folder(sandbox / "res")
    (sandbox / "res" / extra).parent.mkdir(exist_ok=True)
    (sandbox / "res" / extra).write_text("mine")
    with pytest.raises(InputError, match="did not write"):
        check_out("res")


def _only_errorlab_s_lines(err: str, last: str) -> None:
    """stderr of an interrupted run: errorlab's own lines (notes on the study, then
    ``last``), no traceback and no warning of multiprocessing's resource tracker ("There
    appear to be 6 leaked semaphore objects", printed after errorlab's line until
    2026-12-25: the command's os._exit skipped the semaphores' finalizers)."""
    lines = err.splitlines()
    assert lines and lines[-1] == last, err
    assert all(line.startswith("errorlab: ") for line in lines), err


def test_sigterm_during_a_run_leaves_nothing(sandbox):
    study = sandbox / "long.toml"
    study.write_text(MC.replace("samples = 2048", "samples = 3000000"))
    before = _tree(sandbox.parent)
    proc = subprocess.Popen([sys.executable, "-m", "errorlab.cli", "run", str(study), "--out",
                             "new/deep/out", "--quiet"], stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONWARNINGS": "",  # every warning shown
                                 # matplotlib's own font cache, outside the user's tree
                                 "MPLCONFIGDIR": str(sandbox.parent.parent / "mpl")})
    time.sleep(4.0)  # into the computation (import and validation take about 2 s)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    _only_errorlab_s_lines(err, "errorlab: terminated; nothing written")
    assert _tree(sandbox.parent) == before


def _processes_marked(mark: str) -> list[int]:
    """Process ids whose environment holds ``mark`` (the run and its worker processes)."""
    found = []
    for p in Path("/proc").iterdir():
        try:
            if p.name.isdigit() and mark.encode() in (p / "environ").read_bytes():
                found.append(int(p.name))
        except OSError:
            pass
    return found


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/environ").exists() or not Path("/usr/bin/timeout")
                    .exists(), reason="needs Linux's /proc and coreutils' timeout")
def test_sigterm_to_the_process_group_ends_the_run(sandbox):
    """`timeout` (and SLURM's scancel, systemd's stop) sends SIGTERM to the command and to
    its whole process group, figure worker included. The worker, idle and waiting for a
    figure, died holding the pool's task-queue lock, and the command's clean-up then
    waited for that lock forever; it now ends in a few seconds, writes nothing and leaves
    no process behind."""
    study = sandbox / "long.toml"  # about a minute: still computing when timeout signals
    study.write_text(MC.replace("samples = 2048", "samples = 50000000"))
    before = _tree(sandbox.parent)
    mark = f"errorlab-test-{os.getpid()}-{time.monotonic_ns()}"
    proc = subprocess.Popen(["/usr/bin/timeout", "6", sys.executable, "-m", "errorlab.cli",
                             "run", str(study), "--out", "new/out", "--quiet"],
                            stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONWARNINGS": "", "TEST_MARK": mark,
                                 "MPLCONFIGDIR": str(sandbox.parent.parent / "mpl")})
    try:
        _, err = proc.communicate(timeout=60)
    finally:
        for pid in _processes_marked(mark):  # what a hung run left (the code before)
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 124, err  # timeout's own status: it had to signal
    _only_errorlab_s_lines(err, "errorlab: terminated; nothing written")
    time.sleep(1.0)
    assert _processes_marked(mark) == []
    assert _tree(sandbox.parent) == before


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="needs Linux's /proc")
def test_sigterm_while_figures_are_written_leaves_nothing_and_no_worker(sandbox):
    """SIGTERM once the first figure file exists (workers still writing the others): the
    workers are ended before the unfinished folder is removed, and none outlives the run."""
    study = sandbox / "short.toml"
    study.write_text(MC)
    before = _tree(sandbox.parent)
    mark = f"errorlab-test-{os.getpid()}-{time.monotonic_ns()}"
    proc = subprocess.Popen([sys.executable, "-m", "errorlab.cli", "run", str(study), "--out",
                             "new/out", "--quiet"], stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONWARNINGS": "", "TEST_MARK": mark,
                                 "ERRORLAB_FIGURE_PROCESSES": "2",
                                 "MPLCONFIGDIR": str(sandbox.parent.parent / "mpl")})
    deadline = time.monotonic() + 120
    while proc.poll() is None and time.monotonic() < deadline:
        if any((sandbox / "new").glob(".errorlab-new.*/figures/*.png")):
            break
        time.sleep(0.01)
    assert proc.poll() is None, "the run ended before a figure was written"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 143, err
    _only_errorlab_s_lines(err, "errorlab: terminated; nothing written")
    time.sleep(1.0)
    assert _processes_marked(mark) == []
    assert _tree(sandbox.parent) == before
