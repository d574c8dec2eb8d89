"""Cost of transport and power model (thesis Eq. 2–4, 8) against hand-computed answers."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from codesign.metrics import (
    DEFAULT_POWER_MODEL,
    MetricError,
    PowerModel,
    cost_of_transport,
    power,
)

R, KT, KV, PSYS = 0.45, 0.87, 0.53, 16.2


def _one_motor(steps: int, tau: float, qvel: float, motor: int = 0) -> tuple[np.ndarray, np.ndarray]:
    t = np.zeros((steps, 12))
    v = np.zeros((steps, 12))
    t[:, motor] = tau
    v[:, motor] = qvel
    return t, v


def test_thesis_constants():
    m = DEFAULT_POWER_MODEL
    assert (
        m.resistance_ohm,
        m.torque_constant,
        m.velocity_constant,
        m.system_power_w,
    ) == (R, KT, KV, PSYS)
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.resistance_ohm = 1.0  # type: ignore[misc]


def test_constant_torque_zero_velocity():
    # 1 N·m on one motor, standing still, 100 steps of 0.02 s = 2 s, 1 m.
    tau, qvel = _one_motor(100, 1.0, 0.0, motor=7)
    cot, cot_mech = cost_of_transport(tau, qvel, 0.02, 1.0)
    e_mech = (1.0 / KT) ** 2 * R * 2.0  # 1.18906 J
    assert cot_mech == pytest.approx(e_mech, rel=1e-12)
    assert cot == pytest.approx(e_mech + PSYS * 2.0, rel=1e-12)
    assert e_mech == pytest.approx(1.189061, abs=1e-6)


def test_back_emf_term():
    # τ = 2 N·m at q̇ = 3 rad/s on one motor for 50 steps of 0.02 s (1 s), 2 m.
    tau, qvel = _one_motor(50, 2.0, 3.0, motor=2)
    p = (2.0 / KT) ** 2 * R + KV * 2.0 * 3.0 / KT  # 2.3781 + 3.6552 W
    cot, cot_mech = cost_of_transport(tau, qvel, 0.02, 2.0)
    assert cot_mech == pytest.approx(p * 1.0 / 2.0, rel=1e-12)
    assert cot == pytest.approx((p + PSYS) * 1.0 / 2.0, rel=1e-12)


def test_regeneration_is_kept_as_written():
    # Braking: τ·q̇ < 0 and the back-EMF term outweighs the winding loss -> negative motor power.
    tau, qvel = _one_motor(10, 1.0, -10.0)
    p = float(power(tau[0], qvel[0]))
    assert p == pytest.approx((1 / KT) ** 2 * R - KV * 10.0 / KT)
    assert p < 0.0
    _, cot_mech = cost_of_transport(tau, qvel, 0.02, 1.0)
    assert cot_mech == pytest.approx(p * 0.2)


def test_power_sums_motors_and_keeps_leading_axes():
    rng = np.random.default_rng(0)
    tau, qvel = rng.normal(size=(4, 7, 12)), rng.normal(size=(4, 7, 12))
    per = power(tau, qvel, per_motor=True)
    assert per.shape == (4, 7, 12)
    np.testing.assert_allclose(power(tau, qvel), per.sum(-1))
    np.testing.assert_allclose(per, (tau / KT) ** 2 * R + KV * tau * qvel / KT)


def test_power_runs_in_jax_under_jit():
    jax = pytest.importorskip("jax")
    jnp = jax.numpy
    rng = np.random.default_rng(1)
    tau, qvel = rng.normal(size=(8, 12)), rng.normal(size=(8, 12))
    expected = power(tau, qvel)
    got = jax.jit(lambda t, v: power(t, v))(jnp.asarray(tau, jnp.float32), jnp.asarray(qvel, jnp.float32))
    np.testing.assert_allclose(np.asarray(got), expected, rtol=1e-5)


def test_custom_power_model():
    model = PowerModel(
        resistance_ohm=1.0,
        torque_constant=1.0,
        velocity_constant=0.0,
        system_power_w=0.0,
    )
    tau, qvel = _one_motor(10, 2.0, 5.0)
    cot, cot_mech = cost_of_transport(tau, qvel, 0.1, 1.0, constants=model)
    assert cot == cot_mech == pytest.approx(4.0 * 1.0)


@pytest.mark.parametrize(
    "field, value",
    [
        ("resistance_ohm", -1.0),
        ("torque_constant", 0.0),
        ("system_power_w", math.nan),
        ("velocity_constant", "x"),
    ],
)
def test_power_model_refuses_bad_constants(field, value):
    with pytest.raises(MetricError, match=field):
        PowerModel(**{field: value})


def test_zero_distance_gives_inf():
    tau, qvel = _one_motor(5, 1.0, 0.0)
    cot, cot_mech = cost_of_transport(tau, qvel, 0.02, 0.0)
    assert math.isinf(cot) and math.isinf(cot_mech)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"distance_m": -1.0}, "distance_m"),
        ({"distance_m": math.nan}, "distance_m"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -0.02}, "dt"),
        ({"tau": np.zeros((5, 11))}, "tau must have shape"),
        ({"qvel": np.zeros((6, 12))}, "same shape"),
    ],
)
def test_cost_of_transport_refusals(kwargs, match):
    args = {"tau": np.zeros((5, 12)), "qvel": np.zeros((5, 12)), "dt": 0.02, "distance_m": 1.0}
    args.update(kwargs)
    with pytest.raises(MetricError, match=match):
        cost_of_transport(args["tau"], args["qvel"], args["dt"], args["distance_m"])
