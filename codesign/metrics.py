"""Energy and cost of transport (thesis Eq. 2–4 and 8, constants of Sec. III-D3).

The power model of one CyberGear motor i, from its current I = τ/K_T and voltage V = I·R + K_v·q̇
(App. A, Eq. 5–7):

    P_mech,i = (τ_i / K_T)² · R + K_v · τ_i · q̇_i / K_T

summed over the twelve motors, plus the constant draw of the rest of the electronics:

    P_total = P_mech + P_system.

Energy is the left Riemann sum of the power over the control steps (Eq. 8), E = Σ_t P(t)·Δt, and the
cost of transport is energy over ground distance: CoT = E_total / Δs, CoT_mech = E_mech / Δs, in J/m.
How an episode's Δs and E are measured (the route walked; the sampled or integrated power) is
`robot.measure`, the one definition every command uses.

Regeneration: the back-EMF term K_v·τ·q̇/K_T is negative whenever the motor brakes (τ and q̇ of
opposite sign), and when it outweighs the winding loss the motor's power is negative. The formula is
kept exactly as the thesis writes it, so braking is credited as energy returned. Real drivers may
dissipate that energy instead; a design that brakes a lot is therefore slightly favoured by this
model, as it was in the thesis.

`power` uses only arithmetic operators and `.sum`, so the MJX environment calls it on jax.numpy
arrays inside a jitted step; the episode functions below are host-side numpy.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from robot.energy import EnergyError, PowerModel, motor_power_terms  # one Eq. 4 for robot and training

N_MOTORS = 12
JOULES_PER_WH = 3600.0


MetricError = EnergyError  # one error class for bad energy input, on the robot and in training

DEFAULT_POWER_MODEL = PowerModel()


def power(tau: Any, qvel: Any, model: PowerModel = DEFAULT_POWER_MODEL, *, per_motor: bool = False) -> Any:
    """Motor power P_mech (Eq. 4), for numpy or jax.numpy arrays alike.

    Args:
      tau: motor torques, shape (..., 12), N·m.
      qvel: joint velocities at the motors, same shape, rad/s.
      model: the power-model constants.
      per_motor: return the per-motor terms (..., 12) instead of their sum over the last axis.

    Returns:
      P_mech in W, shape (...) (or (..., 12) with `per_motor`). P_total is this plus
      `model.system_power_w`. Negative values mean net regeneration (see the module docstring).
    """
    per = motor_power_terms(tau, qvel, model)
    return per if per_motor else per.sum(axis=-1)


def _as_steps_by_motors(name: str, value: Any) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != N_MOTORS:
        raise MetricError(f"{name} must have shape (steps, {N_MOTORS}), got {arr.shape}")
    return arr


def _check_positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise MetricError(f"{name} must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or x <= 0.0:
        raise MetricError(f"{name} = {x!r} is out of range; allowed: a finite value > 0")
    return x


def _check_distance(distance_m: float) -> float:
    if isinstance(distance_m, bool) or not isinstance(distance_m, (int, float, np.floating, np.integer)):
        raise MetricError(f"distance_m must be a number, got {distance_m!r}")
    d = float(distance_m)
    if not math.isfinite(d) or d < 0.0:
        raise MetricError(f"distance_m = {d!r} is out of range; allowed: a finite value >= 0 m")
    return d


def _per_metre(energy_j: float, distance_m: float) -> float:
    if distance_m == 0.0:
        return math.inf if energy_j >= 0.0 else -math.inf
    return energy_j / distance_m


def episode_energy_j(
    tau: Any, qvel: Any, dt: float, *, constants: PowerModel = DEFAULT_POWER_MODEL
) -> tuple[float, float]:
    """E_total and E_mech in J over an episode (Eq. 8, left Riemann sum).

    Args:
      tau: motor torques, (steps, 12), N·m.
      qvel: joint velocities, (steps, 12), rad/s.
      dt: duration of one step, s.
      constants: power-model constants.

    Returns:
      (E_total, E_mech) in J.
    """
    t = _as_steps_by_motors("tau", tau)
    v = _as_steps_by_motors("qvel", qvel)
    if t.shape != v.shape:
        raise MetricError(f"tau {t.shape} and qvel {v.shape} must have the same shape")
    step = _check_positive("dt", dt)
    e_mech = float(np.sum(power(t, v, constants)) * step)
    e_total = e_mech + constants.system_power_w * step * t.shape[0]
    return e_total, e_mech


def cost_of_transport(
    tau: Any,
    qvel: Any,
    dt: float,
    distance_m: float,
    *,
    constants: PowerModel = DEFAULT_POWER_MODEL,
) -> tuple[float, float]:
    """CoT and CoT_mech in J/m (Eq. 2).

    Args:
      tau: motor torques, (steps, 12), N·m.
      qvel: joint velocities, (steps, 12), rad/s.
      dt: duration of one step, s (the 50 Hz control step is 0.02).
      distance_m: Δs, distance travelled, m (robot.measure.distance). 0 gives inf.
      constants: power-model constants.

    Returns:
      (cot, cot_mech), J/m.
    """
    distance = _check_distance(distance_m)
    e_total, e_mech = episode_energy_j(tau, qvel, dt, constants=constants)
    return _per_metre(e_total, distance), _per_metre(e_mech, distance)
