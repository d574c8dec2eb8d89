"""The knee's parallel spring (thesis Eq. 1) and the feed-forward that cancels it (Sec. III-C3).

Shared by training and the robot: every function takes the array namespace `xp` (numpy or
jax.numpy), uses only `xp` operations and accepts batched design parameters.

Knee kinematics: the knee motor drives the shank through a parallelogram, so the joint coordinates
are hip_pitch θ1 (thigh angle) and knee_motor θ2 (shank angle), and the knee flexion is q = θ1 − θ2.
The spring's torque opposes flexion; its generalized force is −τs on θ1 and +τs on θ2, and the
feed-forward is its negative: +τs on hip_pitch, −τs on knee_motor, 0 on hip abduction.
"""

from __future__ import annotations

from typing import Any

C_S = 4180.0  # spring stiffness c_s, N/m (Sec. III-A2)
_JOINTS_PER_LEG = 3
_HIP_PITCH, _KNEE_MOTOR = 1, 2


def spring_torque(xp: Any, knee_flexion: Any, wheel_diameter_mm: Any, offset_mm: Any,
                  c_s: float = C_S) -> Any:
    """Eq. 1: the magnitude of the spring torque opposing knee flexion, N·m.

    τ = max(c_s · r · (r·q + o), 0) with r = ø/2 and o in metres (= max(¼ø²c_s q + ½ø c_s o, 0)).

    Args:
      xp: numpy or jax.numpy.
      knee_flexion: q, knee flexion from straight, rad (any shape).
      wheel_diameter_mm: ø in mm (broadcasts with q); 0 means no spring.
      offset_mm: o, wire clamp offset in mm (broadcasts with q).
      c_s: spring stiffness, N/m.
    """
    r = xp.asarray(wheel_diameter_mm) / 2000.0
    o = xp.asarray(offset_mm) / 1000.0
    return xp.maximum(c_s * r * (r * xp.asarray(knee_flexion) + o), 0.0)


def joint_stiffness(xp: Any, wheel_diameter_mm: Any, c_s: float = C_S) -> Any:
    """dτ/dq of Eq. 1 where the spring is engaged: c_s·ø²/4, N·m/rad."""
    r = xp.asarray(wheel_diameter_mm) / 2000.0
    return c_s * r * r


def knee_flexion(xp: Any, q_motor: Any) -> Any:
    """Knee flexion per leg, θ1 − θ2, shape (..., 4), from joint positions (..., 12)."""
    legs = xp.reshape(xp.asarray(q_motor), xp.asarray(q_motor).shape[:-1] + (-1, _JOINTS_PER_LEG))
    return legs[..., _HIP_PITCH] - legs[..., _KNEE_MOTOR]


def spring_feedforward(xp: Any, q_motor: Any, wheel_mm: Any, offset_mm: Any, gain: Any = 1.0,
                       c_s: float = C_S) -> Any:
    """The 12 motor feed-forward torques that cancel the knee springs, N·m.

    Args:
      xp: numpy or jax.numpy.
      q_motor: joint positions (..., 12) in actuator order (3*leg + joint).
      wheel_mm: ø in mm, scalar or batched with shape (...).
      offset_mm: o in mm, scalar or batched with shape (...).
      gain: scale of the compensation (1 cancels the spring; scalar or (...)).
      c_s: spring stiffness, N/m.

    Returns:
      (..., 12): 0 on hip abduction, +gain·τs on hip pitch, −gain·τs on the knee motor.
    """
    q = xp.asarray(q_motor)
    wheel = xp.asarray(wheel_mm)[..., None]
    offset = xp.asarray(offset_mm)[..., None]
    g = xp.asarray(gain)[..., None]
    tau = g * spring_torque(xp, knee_flexion(xp, q), wheel, offset, c_s)  # (..., 4)
    per_leg = xp.stack([xp.zeros_like(tau), tau, -tau], axis=-1)  # (..., 4, 3)
    return xp.reshape(per_leg, per_leg.shape[:-2] + (per_leg.shape[-2] * _JOINTS_PER_LEG,))
