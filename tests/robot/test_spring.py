"""Eq. 1 spring torque, its feed-forward, and the Eq. 4 power model."""

import numpy as np
import pytest

from robot import energy
from robot.spring import joint_stiffness, knee_flexion, spring_feedforward, spring_torque


def test_eq1_standing_value_of_the_thesis():
    # ø = 50 mm, o = 10 mm, q = 1.75: 4180 * 0.025 * (0.025 * 1.75 + 0.01) = 5.617 N·m (thesis: 5.62)
    assert spring_torque(np, 1.75, 50.0, 10.0) == pytest.approx(5.617, abs=0.005)


def test_eq1_hand_points():
    assert spring_torque(np, 1.0, 0.0, 0.0) == 0.0  # no spring fitted
    assert spring_torque(np, 0.0, 20.0, 5.0) == pytest.approx(4180 * 0.01 * 0.005)  # preload 0.209
    assert spring_torque(np, -1.0, 20.0, 5.0) == 0.0  # slack wire: clipped at 0
    assert spring_torque(np, 1.75, 33.0, 6.0) == pytest.approx(4180 * 0.0165 * (0.0165 * 1.75 + 0.006))


def test_stiffness_range_of_the_thesis():
    assert joint_stiffness(np, 5.0) == pytest.approx(0.026, abs=0.001)  # "0.03"
    assert joint_stiffness(np, 50.0) == pytest.approx(2.6125)  # "2.62"


def test_feedforward_signs_per_leg():
    q = np.array([0.1, 0.6, -1.15] * 4)  # knee flexion 1.75 on every leg
    ff = spring_feedforward(np, q, 50.0, 10.0)
    tau = 4180 * 0.025 * (0.025 * 1.75 + 0.01)
    assert np.allclose(ff, [0.0, tau, -tau] * 4)
    assert np.allclose(knee_flexion(np, q), 1.75)
    assert np.allclose(spring_feedforward(np, q, 50.0, 10.0, gain=0.5), [0.0, tau / 2, -tau / 2] * 4)


def test_feedforward_batched_designs():
    q = np.tile(np.array([0.0, 0.6, -1.2] * 4), (3, 1))
    wheel, offset = np.array([0.0, 25.0, 50.0]), np.array([0.0, 5.0, 10.0])
    ff = spring_feedforward(np, q, wheel, offset)
    assert ff.shape == (3, 12)
    for i in range(3):
        assert np.allclose(ff[i], spring_feedforward(np, q[i], wheel[i], offset[i]))
    assert np.all(ff[0] == 0)


def test_feedforward_jax_matches_numpy():
    jax = pytest.importorskip("jax")
    q = np.random.default_rng(0).uniform(-1, 2, (5, 12)).astype(np.float32)
    wheel = np.array([0, 10, 20, 33, 50], np.float32)
    out = jax.jit(lambda q, w: spring_feedforward(jax.numpy, q, w, 6.0))(q, wheel)
    assert np.allclose(np.asarray(out), spring_feedforward(np, q, wheel, 6.0), atol=1e-5)


def test_power_model_hand_values():
    # τ = K_T -> 1 A: winding 0.45 W; back-emf 0.53 * 1 A * 10 rad/s = 5.3 W
    p = energy.motor_power(np, np.array([0.87, 0.0]), np.array([10.0, 5.0]))
    assert p == pytest.approx(0.45 + 5.3)
    assert energy.total_power(np, np.zeros(12), np.zeros(12)) == pytest.approx(16.2)
    assert energy.cost_of_transport(3600.0, 30.0) == pytest.approx(120.0)
    assert energy.cost_of_transport(1.0, 0.0) == float("inf")
