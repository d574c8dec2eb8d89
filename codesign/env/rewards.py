"""Reward terms of thesis Tab. X, as pure functions of named quantities (jax.numpy).

Each `REWARDS[name]` takes a `Quantities` and returns the *unweighted* term; the env multiplies by
the weight of Tab. VIII (`EnvConfig.reward_weights[name]`) and logs the weighted value under the
same name, so every term shows in TensorBoard as `reward/<name>`. None favours a design: there is no
body-height term, and the step-height target scales with the design's standing height.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct

from robot.energy import motor_power


@struct.dataclass
class Quantities:
    command: jax.Array  # (3,) vx, vy, yaw rate
    local_lin_vel: jax.Array  # (3,) torso velocity in the body frame
    local_ang_vel: jax.Array  # (3,)
    quat: jax.Array  # (4,) torso orientation wxyz
    motor_torque: jax.Array  # (12,)
    motor_vel: jax.Array  # (12,)
    action: jax.Array  # (12,)
    last_action: jax.Array  # (12,)
    motor_pos: jax.Array  # (12,)
    standing: jax.Array  # (12,)
    first_contact: jax.Array  # (4,) bool: touched down this step
    contact: jax.Array  # (4,) bool
    air_time: jax.Array  # (4,) s, before this step's touchdown reset
    swing_peak: jax.Array  # (4,) highest foot clearance of the swing that just ended, m
    step_height_target: jax.Array  # () m
    foot_vel_xy: jax.Array  # (4, 2)
    done: jax.Array  # () bool
    step: jax.Array  # () int
    sigma: float
    early_steps: int


def _moving(q: Quantities) -> jax.Array:
    return (jnp.linalg.norm(q.command) > 0.05).astype(jnp.float32)


def tracking_lin_vel(q: Quantities) -> jax.Array:
    err = jnp.sum(jnp.square(q.command[:2] - q.local_lin_vel[:2]))
    return jnp.exp(-err / q.sigma)


def tracking_ang_vel(q: Quantities) -> jax.Array:
    return jnp.exp(-jnp.square(q.command[2] - q.local_ang_vel[2]) / q.sigma)


def lin_vel_z(q: Quantities) -> jax.Array:
    return jnp.square(q.local_lin_vel[2])


def ang_vel_xy(q: Quantities) -> jax.Array:
    return jnp.sum(jnp.square(q.local_ang_vel[:2]))


def orientation(q: Quantities) -> jax.Array:
    return jnp.square(q.quat[1]) + jnp.square(q.quat[2])


def torques(q: Quantities) -> jax.Array:
    """c_heatloss·Στ² + c_mech·Στq̇ with c_heatloss = R/K_T², c_mech = K_v/K_T: P_mech (Eq. 4)."""
    return motor_power(jnp, q.motor_torque, q.motor_vel)


def action_rate(q: Quantities) -> jax.Array:
    return jnp.sum(jnp.square(q.action - q.last_action))


def feet_air_time(q: Quantities) -> jax.Array:
    return jnp.sum((q.air_time - 0.1) * q.first_contact) * _moving(q)


def hip_close_to_initial(q: Quantities) -> jax.Array:
    return jnp.sum(jnp.abs(q.motor_pos[0::3] - q.standing[0::3]))


def stand_still(q: Quantities) -> jax.Array:
    return jnp.sum(jnp.abs(q.motor_pos - q.standing)) * (1.0 - _moving(q))


def step_height(q: Quantities) -> jax.Array:
    return jnp.sum(jnp.square(q.swing_peak - q.step_height_target) * q.first_contact)


def termination(q: Quantities) -> jax.Array:
    return (q.done & (q.step < q.early_steps)).astype(jnp.float32)


def foot_slip(q: Quantities) -> jax.Array:
    return jnp.sum(jnp.sum(jnp.square(q.foot_vel_xy), axis=-1) * q.contact)


REWARDS: dict[str, Callable[[Quantities], jax.Array]] = {
    "tracking_lin_vel": tracking_lin_vel,
    "tracking_ang_vel": tracking_ang_vel,
    "lin_vel_z": lin_vel_z,
    "ang_vel_xy": ang_vel_xy,
    "orientation": orientation,
    "torques": torques,
    "action_rate": action_rate,
    "feet_air_time": feet_air_time,
    "hip_close_to_initial": hip_close_to_initial,
    "stand_still": stand_still,
    "step_height": step_height,
    "termination": termination,
    "foot_slip": foot_slip,
}
