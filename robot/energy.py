"""The thesis's power model (Eq. 2-4) and cost of transport, for numpy and jax.numpy alike.

P_mech = Σ_i [(τ_i/K_T)²·R + K_v·τ_i·q̇_i/K_T],  P_total = P_mech + P_system,
CoT = E_total/Δs (J/m),  CoT_mech = E_mech/Δs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

R_OHM = 0.45
K_T = 0.87  # N·m/A
K_V = 0.53  # V·s/rad
P_SYSTEM_W = 16.2


@dataclasses.dataclass(frozen=True)
class PowerModel:
    """Constants of Eq. 4 and the constant electronics power of Eq. 3."""

    resistance_ohm: float = R_OHM
    torque_constant: float = K_T
    velocity_constant: float = K_V
    system_power_w: float = P_SYSTEM_W

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def motor_power(xp: Any, torque: Any, joint_velocity: Any, model: PowerModel = PowerModel()) -> Any:
    """P_mech of Eq. 4 summed over the last axis (the motors), W.

    Args:
      xp: numpy or jax.numpy.
      torque: motor torques (..., n), N·m.
      joint_velocity: motor speeds (..., n), rad/s.
      model: the constants.
    """
    tau = xp.asarray(torque)
    current = tau / model.torque_constant
    per_motor = current * current * model.resistance_ohm + model.velocity_constant * current * xp.asarray(
        joint_velocity
    )
    return xp.sum(per_motor, axis=-1)


def total_power(xp: Any, torque: Any, joint_velocity: Any, model: PowerModel = PowerModel()) -> Any:
    """P_total of Eq. 3, W."""
    return motor_power(xp, torque, joint_velocity, model) + model.system_power_w


def cost_of_transport(energy_j: float, distance_m: float) -> float:
    """Eq. 2, J/m; infinite when the robot did not move."""
    if distance_m <= 0.0:
        return float("inf")
    return float(energy_j) / float(distance_m)
