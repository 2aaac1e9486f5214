"""The hot path's closed forms against the trigonometry they replace, on random inputs.

The Monte Carlo path never evaluates a planned joint angle, the bend angle or the
working-angle limits: it carries their (sin, cos) and compares sines. Each identity
is checked here against NumPy's sin/cos/arctan of the angles themselves.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from errorlab.model.execute import Instrument, bend_angle_rad, bend_sincos
from errorlab.model.fastmath import sincos
from errorlab.model.plan import joint_angles, joint_sincos_local, robot_frame, turn_to_side
from errorlab.model.robot import (
    RobotModel,
    initial_position,
    initial_position_sincos,
    working_angle_rad,
    working_angle_sin,
)
from errorlab.model.rotations import angle_sum, atan2_sincos, rotz
from errorlab.types import SinCos

RNG = np.random.default_rng(20261213)


def test_angle_sum_of_pairs():
    a, b, c = RNG.uniform(-7.0, 7.0, (3, 500))
    want = np.sin(a + b - c), np.cos(a + b - c)
    numpy_pairs = [SinCos(jnp.asarray(np.sin(x)), jnp.asarray(np.cos(x))) for x in (a, b, -c)]
    fastmath_pairs = [sincos(jnp.asarray(x)) for x in (a, b, -c)]
    for pairs in [numpy_pairs, fastmath_pairs]:
        got = angle_sum(*pairs)
        assert isinstance(got, SinCos)
        np.testing.assert_allclose(got, want, atol=2e-15)


def test_atan2_sincos_is_sincos_of_atan2_including_axes_and_origin():
    y, x = RNG.normal(size=(2, 400)) * np.exp(RNG.uniform(-20, 20, (2, 400)))
    y = np.concatenate([y, [0.0, 0.0, 1.0, -2.0, 0.0]])
    x = np.concatenate([x, [3.0, -3.0, 0.0, 0.0, 0.0]])
    s, c = atan2_sincos(jnp.asarray(y), jnp.asarray(x))
    t = np.arctan2(y, x)
    np.testing.assert_allclose(s, np.sin(t), atol=4e-16)
    np.testing.assert_allclose(c, np.cos(t), atol=4e-16)


@pytest.mark.parametrize("side", [3, 9])
def test_joint_sincos_equal_the_joint_angles(side):
    v = RNG.normal(size=(300, 3)) * RNG.uniform(0.1, 30.0, (300, 1))
    ini = RNG.uniform(0.1, 0.6)
    frame = robot_frame(jnp.asarray(ini), side)
    t2, t4, k = (np.asarray(x) for x in joint_angles(jnp.asarray(v), frame))
    w = np.asarray(v) @ np.asarray(frame)  # frame^T v, row by row
    (s2, c2), (s4, c4), kk = joint_sincos_local(jnp.asarray(w))
    np.testing.assert_allclose(kk, k, rtol=1e-14)
    for got, want in [(s2, np.sin(t2)), (c2, np.cos(t2)), (s4, np.sin(t4)), (c4, np.cos(t4))]:
        np.testing.assert_allclose(got, want, atol=1e-14)


@pytest.mark.parametrize("side", [3, 9])
def test_turn_to_side_is_the_side_rotation_both_ways(side):
    from errorlab.model.scene import side_rotation_rad

    v = RNG.normal(size=(50, 3))
    psi = side_rotation_rad(side)
    for sign in (1.0, -1.0):
        want = v @ np.asarray(rotz(jnp.asarray(sign * psi))).T
        np.testing.assert_allclose(turn_to_side(side, jnp.asarray(v)), want, atol=1e-15)


def test_working_angle_sin_is_sin_of_the_limits():
    robot = RobotModel()
    s0 = jnp.asarray(RNG.uniform(-20.0, 20.0, 200))
    lo, hi = working_angle_rad(robot, s0)
    slo, shi = working_angle_sin(robot, s0)
    np.testing.assert_allclose(slo, np.sin(np.asarray(lo)), atol=1e-15)
    np.testing.assert_allclose(shi, np.sin(np.asarray(hi)), atol=1e-15)


@pytest.mark.parametrize("instrument",
                         [Instrument(), Instrument(50.0, 20.0), Instrument(10.0, 20.0)])
def test_bend_sincos_is_sincos_of_the_bend_angle(instrument):
    x = jnp.asarray(RNG.normal(0.0, 3.0, 200))
    s, c = bend_sincos(x, instrument)
    b = np.asarray(bend_angle_rad(x, instrument))
    np.testing.assert_allclose(s, np.sin(b), atol=1e-15)
    np.testing.assert_allclose(c, np.cos(b), atol=1e-15)


@pytest.mark.parametrize("mode", ["grid", "exact"])
def test_initial_position_from_a_sincos_pair_equals_from_the_angle(mode):
    robot = RobotModel(initial_position=mode)
    g = jnp.asarray(RNG.uniform(-0.4, 0.4, 300))
    # compiled, as the model runs them (op by op: about 25 one-operation programs each)
    by_angle = jax.jit(jax.vmap(lambda a: initial_position(robot, a)))(g)
    by_pair = jax.jit(jax.vmap(
        lambda a: initial_position_sincos(robot, SinCos(jnp.sin(a), jnp.cos(a)))))(g)
    np.testing.assert_allclose(by_pair.position_mm, by_angle.position_mm, atol=1e-12)
    np.testing.assert_array_equal(by_pair.at_stroke_limit, by_angle.at_stroke_limit)
