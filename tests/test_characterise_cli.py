"""``errorlab characterise`` and ``python -m errorlab.image``: the D_pixel
characterisation printout and its bad input (one line on stderr, exit status 2)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from errorlab.cli import main
from errorlab.image import characterise_d_pixel, markdown_table

BAD = {
    "noise_letters": (["--noise", "a,b"], ("--noise", "'a,b'")),
    "noise_empty": (["--noise", ""], ("--noise", "''")),
    "noise_empty_item": (["--noise", "0,,0.1"], ("--noise", "'0,,0.1'")),
    "noise_negative": (["--noise", "0,-0.1"], ("--noise", "'0,-0.1'")),
    "noise_nan": (["--noise", "nan"], ("--noise", "'nan'")),
    "noise_inf": (["--noise", "0.1,inf"], ("--noise", "'0.1,inf'")),
    "n_images_zero": (["--n-images", "0"], ("--n-images", "0")),
    "n_images_negative": (["--n-images", "-3"], ("--n-images", "-3")),
    "n_images_not_int": (["--n-images", "two"], ("--n-images", "'two'")),
    "size_negative": (["--size-px", "-5"], ("--size-px", "-5")),
    "size_too_small": (["--size-px", "8"], ("--size-px", "8")),
    "size_too_large": (["--size-px", "200000"], ("--size-px", "200000")),
    "bench_size_zero": (["--bench-size-px", "0"], ("--bench-size-px", "0")),
    "seed_negative": (["--seed", "-1"], ("--seed", "-1")),
    "reference_unknown": (["--reference", "iris"], ("--reference", "'iris'")),
}


def _run(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's usage errors
        return exc.code


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_input_one_line(name, capsys):
    argv, expect = BAD[name]
    assert _run(["characterise", *argv]) == 2
    out, err = capsys.readouterr()
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for text in expect:
        assert text in lines[0], (text, lines[0])


def _python_m(*args):
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(root)}
    return subprocess.run([sys.executable, "-m", "errorlab.image", *args], cwd=root,
                          env=env, capture_output=True, text=True, timeout=300)


# One case through a fresh interpreter (the entry point itself); the in-process corpus
# above covers the other bad flags.
@pytest.mark.parametrize("argv", [["--n-images", "0"]])
def test_python_m_bad_input_one_line(argv):
    p = _python_m(*argv)
    assert p.returncode == 2, p.stderr
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
    assert lines[0].startswith("errorlab: error: " + argv[0])


def test_characterise_prints_the_table_and_the_speed(capsys):
    argv = ["--noise", "0,0.1", "--n-images", "2", "--size-px", "200", "--seed", "3",
            "--bench-size-px", "200"]
    assert main(["characterise", *argv]) == 0
    out = capsys.readouterr().out
    assert out.startswith("D_pixel characterisation (fundus, 2 images of 200 px per noise "
                          "level, seed 3; ")
    df = characterise_d_pixel([0.0, 0.1], n_images=2, size_px=200, seed=3)
    assert "\n" + markdown_table(df) + "\n" in out
    assert "\nspeed: 200 x 200 px fundus image: detect " in out
    assert out.rstrip().endswith("s per image (median of 5)")
