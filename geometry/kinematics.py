"""Planar kinematics of one leg: joint positions, the standing pose and the named joint frames.

Conventions (all legs alike, MuJoCo hinges about +y, x forward, z up): a link at angle φ points along
u(φ) = (-sin φ, -cos φ) in the (x, z) leg plane, so φ = 0 is straight down and positive φ swings the
distal end backward.

- hip_pitch θ1: the thigh's angle. The foot is parallel to the thigh (pantograph), also at θ1.
- knee_motor θ2: the shank's angle. The knee motor drives a parallelogram (crank, rod parallel to the
  thigh, lever on the shank, both at `crank_radius`), so its angle *is* the shank's angle.
- knee flexion q = θ1 - θ2 (q of Eq. 1; q = 0 is a straight leg).

Every function takes scalars or arrays of lengths, so the model builder can evaluate many designs at
once with the same code that places the holes of the printed parts.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from geometry.design import Design
from geometry.spec import RobotSpec


@dataclasses.dataclass(frozen=True)
class LegLengths:
    """Joint-to-joint lengths in metres (arrays when built for many designs)."""

    thigh: np.ndarray | float
    shank: np.ndarray | float
    foot: np.ndarray | float

    @classmethod
    def of(cls, design: Design, spec: RobotSpec) -> "LegLengths":
        return cls(
            thigh=design.thigh_scale * spec.thigh_length,
            shank=design.shank_scale * spec.shank_length,
            foot=design.foot_scale * spec.foot_length,
        )

    @classmethod
    def of_vectors(cls, designs: np.ndarray, spec: RobotSpec) -> "LegLengths":
        d = np.asarray(designs, dtype=np.float64)
        return cls(d[..., 0] * spec.thigh_length, d[..., 1] * spec.shank_length,
                   d[..., 2] * spec.foot_length)


def direction(angle):
    """u(φ) in the leg plane, shape (..., 2) as (x, z)."""
    angle = np.asarray(angle, dtype=np.float64)
    return np.stack([-np.sin(angle), -np.cos(angle)], axis=-1)


def standing_hip_pitch(lengths: LegLengths, knee_flexion: float):
    """The thigh angle that puts the foot contact straight below the hip axis at flexion q."""
    q = knee_flexion
    return np.arctan2(lengths.shank * np.sin(q), lengths.thigh + lengths.foot + lengths.shank * np.cos(q))


@dataclasses.dataclass(frozen=True)
class StandingPose:
    hip_pitch: np.ndarray | float
    knee_motor: np.ndarray | float
    knee_flexion: float
    hip_height: np.ndarray | float  # hip axis above the ground, foot sphere touching it


def standing_pose(lengths: LegLengths, spec: RobotSpec) -> StandingPose:
    q = spec.standing_knee_flexion
    th1 = standing_hip_pitch(lengths, q)
    points = leg_points(lengths, th1, th1 - q, spec)
    height = -points["foot"][..., 1] + spec.foot_radius
    return StandingPose(hip_pitch=th1, knee_motor=th1 - q, knee_flexion=q, hip_height=height)


def leg_points(lengths: LegLengths, hip_pitch, knee_motor, spec: RobotSpec) -> dict[str, np.ndarray]:
    """Joint centres in the leg plane relative to the hip pitch axis, each (..., 2) as (x, z)."""
    u1 = direction(hip_pitch)
    u2 = direction(knee_motor)
    uc = direction(np.asarray(knee_motor) + spec.lever_angle)
    L1 = np.asarray(lengths.thigh)[..., None]
    L2 = np.asarray(lengths.shank)[..., None]
    L3 = np.asarray(lengths.foot)[..., None]
    s, c = spec.bar_offset, spec.crank_radius
    hip = np.zeros_like(u1)
    knee = hip + L1 * u1
    ankle = knee + L2 * u2
    return {
        "hip": hip,
        "knee": knee,
        "ankle": ankle,
        "foot": ankle + L3 * u1,
        "bar_thigh": knee - s * u1,
        "bar_foot": ankle - s * u1,
        "crank_pin": hip + c * uc,
        "lever_pin": knee + c * uc,
    }


def transmission_angle(knee_flexion, spec: RobotSpec):
    """Angle between crank and rod of the knee drive; 0 or π is a dead point of the parallelogram."""
    return np.abs(np.asarray(knee_flexion) - spec.lever_angle) % np.pi


# Where the wire ends on the shank, below the knee axis: clear of the knee boss, the same for all
# designs so the spring set-up is one part list.
WIRE_ANCHOR_DEPTH = 0.025


def frame_points(lengths: LegLengths, spec: RobotSpec) -> dict[str, dict[str, np.ndarray]]:
    """Named joint frames of every link in its own part frame (metres, (..., 3) as x, y, z).

    A part frame has its origin at the part's proximal joint, y along the hinge axes and the link
    pointing down (-z) in the straight-leg reference pose: the same frames the MJCF bodies use.
    """
    L1, L2, L3 = (np.asarray(v, dtype=np.float64) for v in (lengths.thigh, lengths.shank, lengths.foot))
    zero = np.zeros_like(L1)
    s = spec.bar_offset + zero
    c = spec.crank_radius
    lever = np.array([-np.sin(spec.lever_angle), 0.0, -np.cos(spec.lever_angle)]) * c
    p = lambda z, x=zero: np.stack([x + zero, zero, z + zero], axis=-1)  # noqa: E731
    return {
        "thigh": {"hip": p(zero), "knee": p(-L1), "bar_pivot": p(-L1 + s), "spring_anchor": p(-L1 + s)},
        "shank": {"knee": p(zero), "ankle": p(-L2), "lever_pin": zero[..., None] + lever,
                  "wheel_centre": p(zero), "wire_anchor": p(zero - WIRE_ANCHOR_DEPTH)},
        "foot": {"ankle": p(zero), "heel_pivot": p(s), "foot_contact": p(-L3)},
        "parallel_bar": {"thigh_pivot": p(zero), "heel_pivot": p(-L2)},
        "knee_rod": {"crank_pin": p(zero), "lever_pin": p(-L1)},
        "knee_crank": {"hip": p(zero), "crank_pin": zero[..., None] + lever},
        "spring_wheel": {"wheel_centre": p(zero)},
        "wire_clamp": {"wire_anchor": p(zero)},
        "foot_pad": {"foot_contact": p(zero)},
    }
