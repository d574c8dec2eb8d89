"""The thesis's power model (Eq. 2-4) and cost of transport, for numpy and jax.numpy alike.

P_mech = Σ_i [(τ_i/K_T)²·R + K_v·τ_i·q̇_i/K_T],  P_total = P_mech + P_system,
CoT = E_total/Δs (J/m),  CoT_mech = E_mech/Δs.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

R_OHM = 0.45
K_T = 0.87  # N·m/A
K_V = 0.53  # V·s/rad
P_SYSTEM_W = 16.2


class EnergyError(ValueError):
    """Invalid input to an energy or cost-of-transport computation."""


@dataclasses.dataclass(frozen=True)
class PowerModel:
    """Constants of Eq. 4 and the constant electronics power of Eq. 3 (thesis Sec. III-D3).

    Attributes:
      resistance_ohm: R, winding resistance, Ω.
      torque_constant: K_T, N·m/A.
      velocity_constant: K_v (back-EMF constant), V·s/rad.
      system_power_w: P_system, the constant draw of the computer and other electronics, W.
    """

    resistance_ohm: float = R_OHM
    torque_constant: float = K_T
    velocity_constant: float = K_V
    system_power_w: float = P_SYSTEM_W

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise EnergyError(f"PowerModel.{field.name} must be a number, got {value!r}")
            if not math.isfinite(value) or value < 0.0:
                raise EnergyError(f"PowerModel.{field.name} = {value!r} is out of range; allowed: a finite value >= 0")
        if self.torque_constant == 0.0:
            raise EnergyError("PowerModel.torque_constant = 0 is out of range; allowed: > 0")

    def to_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def motor_power_terms(torque: Any, joint_velocity: Any, model: PowerModel = PowerModel()) -> Any:
    """The per-motor terms of Eq. 4, (τ/K_T)²·R + K_v·τ·q̇/K_T, W, same shape as `torque`.

    Only arithmetic operators: numpy and jax.numpy arrays alike (the MJX step calls it jitted).
    """
    current = torque / model.torque_constant
    return current * current * model.resistance_ohm + model.velocity_constant * current * joint_velocity


def motor_power(xp: Any, torque: Any, joint_velocity: Any, model: PowerModel = PowerModel()) -> Any:
    """P_mech of Eq. 4 summed over the last axis (the motors), W.

    Args:
      xp: numpy or jax.numpy (lists are converted with it).
      torque: motor torques (..., n), N·m.
      joint_velocity: motor speeds (..., n), rad/s.
      model: the constants.
    """
    return xp.sum(motor_power_terms(xp.asarray(torque), xp.asarray(joint_velocity), model), axis=-1)


def total_power(xp: Any, torque: Any, joint_velocity: Any, model: PowerModel = PowerModel()) -> Any:
    """P_total of Eq. 3, W."""
    return motor_power(xp, torque, joint_velocity, model) + model.system_power_w


def cost_of_transport(energy_j: float, distance_m: float) -> float:
    """Eq. 2, J/m; infinite when the robot did not move."""
    if distance_m <= 0.0:
        return float("inf")
    return float(energy_j) / float(distance_m)
