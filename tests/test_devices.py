"""How errorlab configures XLA before JAX starts (errorlab/devices.py): one CPU device per
core and the loop emitters, the user's own XLA_FLAGS winning. Each case is a fresh
process, since XLA reads its flags once."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from errorlab import devices

_SHOW = ("import os, sys; from errorlab.devices import configure_xla; "
         "ok = configure_xla({n}); print(ok, os.environ.get('XLA_FLAGS', ''))")


def _configured(xla_flags: str | None, n="None") -> tuple[str, list[str]]:
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    if xla_flags is not None:
        env["XLA_FLAGS"] = xla_flags
    out = subprocess.run([sys.executable, "-c", _SHOW.format(n=n)], env=env, text=True,
                         capture_output=True, check=True).stdout.split()
    return out[0], out[1:]


@pytest.mark.skipif(not devices.loop_emitters_known(), reason="untested jaxlib: no flag")
def test_the_loop_emitters_and_one_device_per_core_are_asked_for():
    ok, flags = _configured(None, n="3")
    assert ok == "True"
    assert flags == ["--xla_cpu_use_fusion_emitters=false",
                     "--xla_force_host_platform_device_count=3"]


def test_the_users_flags_win_and_are_kept():
    user = "--xla_cpu_use_fusion_emitters=true --xla_force_host_platform_device_count=5 --foo=1"
    ok, flags = _configured(user, n="3")
    assert ok == "True"
    assert flags == user.split()


def test_one_device_adds_no_device_flag():
    _, flags = _configured("--foo=1", n="1")
    assert "--foo=1" in flags
    assert not any(f.startswith("--xla_force_host_platform_device_count") for f in flags)


def test_too_late_once_jax_is_imported():
    # this test process has imported JAX (conftest): nothing may change
    before = os.environ.get("XLA_FLAGS")
    assert devices.configure_xla(4) is False
    assert os.environ.get("XLA_FLAGS") == before


def test_the_flag_in_effect_is_read_from_xla_flags(monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--a=1 --xla_cpu_use_fusion_emitters=true")
    assert devices.emitter_flag_in_effect() == "--xla_cpu_use_fusion_emitters=true"
    monkeypatch.setenv("XLA_FLAGS", "--a=1")
    assert devices.emitter_flag_in_effect() == ""


def test_the_tests_run_with_the_command_lines_emitters():
    # conftest configured this process as the command line configures itself
    assert devices.emitter_flag_in_effect() == devices.compiler_flags()


_EVALUATE = """
import sys
import numpy as np
from errorlab.devices import configure_xla
configure_xla(n_devices=1)
import errorlab
from errorlab.cache import enable_compilation_cache
errorlab.enable_x64()
enable_compilation_cache()
from errorlab.model.workflow import make_scenario
from errorlab.propagate.montecarlo import perturbation_samples
from errorlab.propagate.problem import Problem, evaluate_rows_task
from errorlab.sources import REGISTRY
sc = make_scenario([[170, 0], [175, 90], [168, 200]], [180, 0])
pr = Problem(sc, {n: s.default for n, s in REGISTRY.items()})
x = perturbation_samples(pr, 512, 3, chunk_size=512)
out, flags = evaluate_rows_task(pr.scenario, pr.nominal_trocar, x)
np.save(sys.argv[1], np.asarray(out))
"""


@pytest.mark.slow  # compiles the model twice, once per emitter, in fresh processes
@pytest.mark.skipif(not devices.loop_emitters_known(), reason="untested jaxlib: no flag")
def test_the_two_emitters_agree_to_rounding(tmp_path):
    """The loop emitters are a compile-time choice, not a model change: the model's
    errors (mm, deg) under XLA's fusion emitters agree with the loop emitters' to
    rounding, every source active at its default spread."""
    got = {}
    for flag in ("false", "true"):
        env = {**os.environ, "XLA_FLAGS": f"--xla_cpu_use_fusion_emitters={flag}"}
        path = tmp_path / f"{flag}.npy"
        subprocess.run([sys.executable, "-c", _EVALUATE, str(path)], env=env, check=True,
                       capture_output=True, text=True)
        got[flag] = np.load(path)
    assert np.isfinite(got["false"]).mean() > 0.9
    np.testing.assert_array_equal(np.isnan(got["false"]), np.isnan(got["true"]))
    np.testing.assert_allclose(got["false"], got["true"], rtol=0, atol=1e-11,
                               equal_nan=True)


def test_an_untested_jaxlib_keeps_xlas_default_and_the_command_line_says_so():
    """XLA aborts on a flag it does not know, so on a jaxlib errorlab has not measured
    the flag is not set; the command line says so in one note line, and runs."""
    code = ("import os, sys; import errorlab.devices as d; d._EMITTER_JAXLIB = ((0, 1), (0, 2))\n"
            "from errorlab.cli import main\n"
            "rc = main(['sources'])\n"
            "print('FLAGS', os.environ.get('XLA_FLAGS', ''), 'RC', rc)")
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    done = subprocess.run([sys.executable, "-c", code], env=env, text=True,
                          capture_output=True)
    assert done.returncode == 0, done.stderr
    notes = [line for line in done.stderr.splitlines() if line.startswith("errorlab: note:")]
    assert len(notes) == 1 and "XLA's default emitters" in notes[0], done.stderr
    assert "jaxlib 0." in notes[0]
    last = done.stdout.splitlines()[-1]
    assert "RC 0" in last and "fusion_emitters" not in last
