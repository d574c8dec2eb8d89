"""Each reward term of Tab. X against a hand-computed value on a constructed state."""

import jax.numpy as jnp
import numpy as np
import pytest

pytest.importorskip("jax")
from codesign.env.config import REWARD_WEIGHTS, EnvConfig, EnvConfigError  # noqa: E402
from codesign.env.rewards import REWARDS, Quantities  # noqa: E402


def quantities(**over):
    base = dict(
        command=jnp.array([0.5, 0.0, 0.2]), local_lin_vel=jnp.array([0.3, 0.1, 0.05]),
        local_ang_vel=jnp.array([0.1, -0.2, 0.4]), quat=jnp.array([0.99, 0.1, 0.05, 0.0]),
        motor_torque=jnp.zeros(12).at[2].set(2.0), motor_vel=jnp.zeros(12).at[2].set(3.0),
        action=jnp.full(12, 0.2), last_action=jnp.full(12, 0.1), motor_pos=jnp.arange(12) * 0.1,
        standing=jnp.zeros(12), first_contact=jnp.array([True, False, False, True]),
        contact=jnp.array([True, False, True, True]), air_time=jnp.array([0.3, 0.2, 0.0, 0.05]),
        swing_peak=jnp.array([0.12, 0.0, 0.0, 0.05]), step_height_target=jnp.array(0.09),
        foot_vel_xy=jnp.array([[0.1, 0.0], [1.0, 1.0], [0.0, 0.2], [0.0, 0.0]]), done=jnp.array(True),
        step=jnp.array(100), sigma=0.25, early_steps=500)
    base.update(over)
    return Quantities(**base)


def test_each_term_by_hand():
    q = quantities()
    r = {k: float(fn(q)) for k, fn in REWARDS.items()}
    assert r["tracking_lin_vel"] == pytest.approx(np.exp(-(0.2**2 + 0.1**2) / 0.25), rel=1e-6)
    assert r["tracking_ang_vel"] == pytest.approx(np.exp(-(0.2 - 0.4) ** 2 / 0.25), rel=1e-6)
    assert r["lin_vel_z"] == pytest.approx(0.0025, rel=1e-5)
    assert r["ang_vel_xy"] == pytest.approx(0.05, rel=1e-5)
    assert r["orientation"] == pytest.approx(0.1**2 + 0.05**2, rel=1e-5)
    p = (2.0 / 0.87) ** 2 * 0.45 + 0.53 * 2.0 * 3.0 / 0.87  # Eq. 4, one motor
    assert r["torques"] == pytest.approx(p, rel=1e-5)
    assert r["action_rate"] == pytest.approx(12 * 0.01, rel=1e-5)
    assert r["feet_air_time"] == pytest.approx((0.3 - 0.1) + (0.05 - 0.1), rel=1e-5)
    assert r["hip_close_to_initial"] == pytest.approx(0.0 + 0.3 + 0.6 + 0.9, rel=1e-5)
    assert r["stand_still"] == 0.0  # moving command
    assert r["step_height"] == pytest.approx((0.12 - 0.09) ** 2 + (0.05 - 0.09) ** 2, rel=1e-5)
    assert r["termination"] == 1.0
    assert r["foot_slip"] == pytest.approx(0.01 + 0.04 + 0.0, rel=1e-5)


def test_standing_terms_switch_with_a_zero_command():
    q = quantities(command=jnp.zeros(3))
    assert float(REWARDS["stand_still"](q)) == pytest.approx(float(jnp.sum(jnp.arange(12) * 0.1)), rel=1e-6)
    assert float(REWARDS["feet_air_time"](q)) == 0.0
    assert float(REWARDS["termination"](quantities(step=jnp.array(600)))) == 0.0


def test_every_weighted_term_has_a_function_and_config_refusals():
    assert set(REWARD_WEIGHTS) == set(REWARDS)
    with pytest.raises(EnvConfigError, match="unknown key"):
        EnvConfig.from_dict({"steps": 3})
    with pytest.raises(EnvConfigError, match="observation_noise"):
        EnvConfig.from_dict({"observation_noise": 2.0})
    with pytest.raises(EnvConfigError, match="unknown term"):
        EnvConfig.from_dict({"reward_weights": {"height": 1.0}})
    with pytest.raises(EnvConfigError, match="command_vx"):
        EnvConfig.from_dict({"command_vx": [1.0, -1.0]})
    assert EnvConfig.from_dict({"design_bank_size": 64}).design_bank_size == 64
