"""The one function that turns designs into model quantities: `model_params(designs)`.

It reads the parts IR (`geometry.parts.batch_parts`) for N designs at once and returns, per named
MJCF element, every design-dependent value: body positions and inertials, geom and site positions,
loop-closure anchors, spring parameters and the home pose. `build` uses it with N = 1 to write the
MjSpec; `design_fields` uses it with N designs to fill batched MjModel fields. Both therefore agree by
construction, and `tests/mjcf_builder` checks the compiled models field by field.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping

import numpy as np

from geometry.kinematics import LegLengths, direction, standing_pose
from geometry.parts import BatchParts, batch_parts
from geometry.spec import RobotSpec, default_spec
from mjcf_builder import names
from robot.spring import spring_feedforward

# Leg-local lateral offsets (m, positive = outward) of the bodies that run beside the thigh/shank plane.
BAR_Y = 0.008
ROD_Y = -0.008
CRANK_Y = -0.015


@dataclasses.dataclass(frozen=True)
class Inertial:
    mass: np.ndarray  # (N,)
    ipos: np.ndarray  # (N, 3)
    iquat: np.ndarray  # (N, 4) wxyz, principal axes
    inertia: np.ndarray  # (N, 3) principal moments


@dataclasses.dataclass(frozen=True)
class ModelParams:
    n: int
    body_pos: dict[str, np.ndarray]
    inertial: dict[str, Inertial]
    geom_pos: dict[str, np.ndarray]
    geom_size: dict[str, np.ndarray]
    site_pos: dict[str, np.ndarray]
    connect: dict[str, tuple[np.ndarray, np.ndarray]]  # anchor in body1, anchor in body2
    spring: dict[str, tuple[np.ndarray, np.ndarray]]  # stiffness (N,), springlength (N, 2)
    home_joint: dict[str, np.ndarray]  # joint name -> (N,); also each hinge's ref (qpos0)
    home_height: np.ndarray  # torso z (N,)
    standing_motor: np.ndarray  # (N, 12) standing targets, actuator order
    static_torque: np.ndarray  # (N, 12) motor torques that hold the standing pose (feet loaded equally)
    spring_torque: np.ndarray  # (N, 12) the knee springs' feed-forward at the standing pose (robot.spring)
    body_quat: dict[str, np.ndarray]  # leg body -> (N, 4): its frame in the home pose (hinge turned by ref)

    home_ctrl: np.ndarray  # (N, 12) the `home` keyframe's controls (build and design_fields both write these)
    sphere_size: dict[str, np.ndarray]  # sphere geom -> (N,) radius: the feet's contact spheres

    @property
    def home_torque(self) -> np.ndarray:
        """(N, 12) motor torques of the `home` keyframe: the static load plus the spring feed-forward
        the robot adds to its PD torque (so the spring does not lift a standing spring design)."""
        return self.static_torque + self.spring_torque


# ----- raw-moment arithmetic over a batch ----------------------------------------------------------

def _moments(mass, first, second):
    return (np.asarray(mass, dtype=np.float64), np.asarray(first, dtype=np.float64),
            np.asarray(second, dtype=np.float64))


def _add(*ms):
    return tuple(sum(m[i] for m in ms) for i in range(3))


def _moved(m, offset):
    mass, first, second = m
    o = np.broadcast_to(offset, first.shape)
    f2 = first + mass[:, None] * o
    s2 = (second + first[:, :, None] * o[:, None, :] + o[:, :, None] * first[:, None, :]
          + mass[:, None, None] * o[:, :, None] * o[:, None, :])
    return mass, f2, s2


def _mirror_y(m, sy: float):
    if sy > 0:
        return m
    flip = np.array([1.0, -1.0, 1.0])
    mass, first, second = m
    return mass, first * flip, second * flip[:, None] * flip[None, :]


def _box(mass: float, size, centre, n: int):
    sigma = np.diag(np.asarray(size, dtype=np.float64) ** 2 / 12.0) * mass
    m = (np.full(n, mass), np.zeros((n, 3)), np.broadcast_to(sigma, (n, 3, 3)).copy())
    return _moved(m, np.broadcast_to(np.asarray(centre, dtype=np.float64), (n, 3)))


def _quat_from_matrix(r: np.ndarray) -> np.ndarray:
    """Rotation matrices (N, 3, 3) to unit quaternions (N, 4) wxyz with w >= 0 (Shepperd's method,
    vectorised: each row uses the largest of the four candidate pivots)."""
    t = np.trace(r, axis1=1, axis2=2)
    d0, d1, d2 = r[:, 0, 0], r[:, 1, 1], r[:, 2, 2]
    cands = np.stack([1 + t, 1 + d0 - d1 - d2, 1 + d1 - d0 - d2, 1 + d2 - d0 - d1], axis=1)
    k = np.argmax(cands, axis=1)
    s = 2.0 * np.sqrt(np.maximum(cands[np.arange(len(r)), k], 1e-300))
    a21, a12, a02, a20, a10, a01 = r[:, 2, 1], r[:, 1, 2], r[:, 0, 2], r[:, 2, 0], r[:, 1, 0], r[:, 0, 1]
    rows = {
        0: (0.25 * s, (a21 - a12) / s, (a02 - a20) / s, (a10 - a01) / s),
        1: ((a21 - a12) / s, 0.25 * s, (a01 + a10) / s, (a02 + a20) / s),
        2: ((a02 - a20) / s, (a01 + a10) / s, 0.25 * s, (a12 + a21) / s),
        3: ((a10 - a01) / s, (a02 + a20) / s, (a12 + a21) / s, 0.25 * s),
    }
    q = np.zeros((len(r), 4))
    for case, comps in rows.items():
        sel = k == case
        q[sel] = np.stack(comps, axis=1)[sel]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def inertial_of(m, what: str) -> Inertial:
    """Raw moments (about the body origin) to MuJoCo's inertial: CoM, principal frame and moments."""
    mass, first, second = m
    if np.any(~(mass > 0)):
        raise ValueError(f"{what}: non-positive mass in the batch")
    com = first / mass[:, None]
    sigma_c = second - mass[:, None, None] * com[:, :, None] * com[:, None, :]
    inertia = np.trace(sigma_c, axis1=1, axis2=2)[:, None, None] * np.eye(3) - sigma_c
    evals, evecs = np.linalg.eigh(0.5 * (inertia + np.swapaxes(inertia, 1, 2)))
    evecs[np.linalg.det(evecs) < 0, :, 0] *= -1
    if np.any(evals[:, 0] <= 1e-12 * evals[:, 2]):
        raise ValueError(f"{what}: degenerate inertia in the batch")
    return Inertial(mass, com, _quat_from_matrix(evecs), evals)


# ----- the model quantities -------------------------------------------------------------------------

def _leg_bodies(bp: BatchParts, spec: RobotSpec, leg: str, L: LegLengths) -> dict[str, tuple]:
    """Raw moments of each body of one leg, in its body frame."""
    n = len(bp.designs)
    sx, sy = names.LEG_SIGNS[leg]
    part = lambda k: _moments(bp.mass[k], bp.first[k], bp.second[k])  # noqa: E731
    z = lambda v: np.stack([np.zeros(n), np.zeros(n), np.asarray(v) + np.zeros(n)], axis=1)  # noqa: E731
    spring_mass = spec.spring_mass * bp.present["spring_wheel"].astype(np.float64)
    extras = [_box(item.mass_kg, item.size_m, (0.0, 0.0, 0.0), n) for item in spec.masses if item.body == "thigh"]
    thigh = _add(part("thigh"), *[_moved(e, z(-L.thigh / 2)) for e in extras],
                 _moved(_moments(spring_mass, np.zeros((n, 3)), np.zeros((n, 3, 3))),
                        z(-L.thigh + spec.bar_offset / 2)))
    shank = _add(part("shank"), part("spring_wheel"),
                 _moved(part("wire_clamp"), bp.frames["shank"]["wire_anchor"]))
    foot = _add(part("foot"), _moved(part("foot_pad"), bp.frames["foot"]["foot_contact"]))
    hip_items = [_box(i.mass_kg, i.size_m, (0.0, spec.leg_plane_y / 2, 0.0), n)
                 for i in spec.masses if i.body == "hip"]
    bodies = {"hip": _add(*hip_items), "thigh": thigh, "shank": shank, "foot": foot,
              "parallel_bar": part("parallel_bar"), "knee_rod": part("knee_rod"),
              "knee_crank": part("knee_crank")}
    return {k: _mirror_y(v, sy) for k, v in bodies.items()}


def _leg_positions(spec: RobotSpec, leg: str, L: LegLengths, n: int) -> dict[str, np.ndarray]:
    sx, sy = names.LEG_SIGNS[leg]
    lever = direction(spec.lever_angle) * spec.crank_radius  # (x, z)
    row = lambda x, y, zz: np.stack(np.broadcast_arrays(  # noqa: E731
        np.asarray(x, float) + np.zeros(n), np.asarray(y, float) + np.zeros(n), np.asarray(zz, float) + np.zeros(n)), 1)
    return {
        "hip": row(sx * spec.hip_x, sy * spec.hip_y, spec.hip_z),
        "thigh": row(0.0, sy * spec.leg_plane_y, 0.0),
        "shank": row(0.0, 0.0, -L.thigh),
        "foot": row(0.0, 0.0, -L.shank),
        "parallel_bar": row(0.0, sy * BAR_Y, -L.thigh + spec.bar_offset),
        "knee_crank": row(0.0, sy * (spec.leg_plane_y + CRANK_Y), 0.0),
        "knee_rod": row(lever[0], sy * (ROD_Y - CRANK_Y), lever[1]),
    }


@dataclasses.dataclass(frozen=True)
class TorsoRandomisation:
    """Per-design torso randomisation (thesis Tab. V): mass and inertia factors, CoM offset (m).

    It changes the derived constants MuJoCo computes at qpos0, so it is applied here, with the
    design, and not as a per-step field change."""

    mass_scale: np.ndarray  # (N,)
    inertia_scale: np.ndarray  # (N,)
    com_offset: np.ndarray  # (N, 3)

    def apply(self, i: Inertial) -> Inertial:
        return Inertial(i.mass * self.mass_scale, i.ipos + self.com_offset, i.iquat,
                        i.inertia * self.inertia_scale[:, None])


def body_moments(bp: BatchParts, spec: RobotSpec | None = None, payload_kg: float = 0.0) -> dict[str, tuple]:
    """Raw moments (mass (N,), first (N, 3), second (N, 3, 3)) of every body about its body frame.

    This is the one composition of parts and bought items into bodies: `model_params` turns it into
    MuJoCo inertials; `mjcf_builder.inertia_check` feeds it parts built from the CAD solids or their
    meshes instead of the mass table. Keys in model order: torso, each leg's bodies, payload.
    """
    spec = spec or default_spec()
    n = len(bp.designs)
    L = LegLengths.of_vectors(bp.designs, spec)
    torso_items = [_box(i.mass_kg, i.size_m, i.pos_m, n) for i in spec.masses if i.body == "torso"]
    for leg in names.LEGS:  # items on the torso at each hip axis (the abduction motors)
        sx, sy = names.LEG_SIGNS[leg]
        # (3,), or (N, 3) for a batch spec holding the hip spacing per design (geometry.spec.batched_spec)
        axis = np.stack(np.broadcast_arrays(sx * spec.hip_x, sy * spec.hip_y, spec.hip_z), axis=-1)
        torso_items += [_box(i.mass_kg, i.size_m, axis + np.array([sx, sy, 1.0]) * i.pos_m, n)
                        for i in spec.masses if i.body == "torso_at_hips"]
    out = {names.TORSO: _add(*torso_items)}
    for leg in names.LEGS:
        for part, m in _leg_bodies(bp, spec, leg, L).items():
            out[names.body(leg, part)] = m
    if payload_kg > 0:
        out[names.PAYLOAD] = _box(payload_kg, PAYLOAD_SIZE, (0.0, 0.0, 0.0), n)
    return out


def weighed_parts(bp: BatchParts, weighed_kg: Mapping[str, float]) -> BatchParts:
    """The parts as printed: each part in `weighed_kg` (part name -> the scale's mass of one piece,
    kg) gets that mass, its inertia scaled with it and its CoM kept (every raw moment times
    weighed / modelled). A part the design does not have is refused."""
    mass, first, second = dict(bp.mass), dict(bp.first), dict(bp.second)
    for part, kg in weighed_kg.items():
        if part not in mass:
            raise ValueError(f"weighed part {part!r} is not a printed part; known: {', '.join(mass)}")
        if not np.all(bp.present[part]):
            raise ValueError(f"weighed part {part!r}: this design has none (no spring fitted)")
        if not (np.isfinite(kg) and kg > 0):
            raise ValueError(f"weighed part {part!r}: mass {kg!r} kg must be positive")
        ratio = kg / mass[part]
        mass[part], first[part] = mass[part] * ratio, first[part] * ratio[:, None]
        second[part] = second[part] * ratio[:, None, None]
    return dataclasses.replace(bp, mass=mass, first=first, second=second)


def model_params(designs: np.ndarray, spec: RobotSpec | None = None, payload_kg: float = 0.0,
                 torso: TorsoRandomisation | None = None,
                 weighed_kg: Mapping[str, float] | None = None) -> ModelParams:
    """Every design-dependent model quantity for designs of shape (N, 5); `weighed_kg` puts the
    scale's masses of the printed parts in (`weighed_parts`). `spec` may be a batch spec
    (`geometry.spec.batched_spec`) holding the hip spacing and foot radius per design: each row is then
    what that design's own spec gives."""
    spec = spec or default_spec()
    bp = batch_parts(designs, spec)
    if weighed_kg:
        bp = weighed_parts(bp, weighed_kg)
    n = len(bp.designs)
    L = LegLengths.of_vectors(bp.designs, spec)
    pose = standing_pose(L, spec)
    body_pos, geom_pos, geom_size, site_pos, connect, spring, home = {}, {}, {}, {}, {}, {}, {}
    inertial = {name: inertial_of(m, name) for name, m in body_moments(bp, spec, payload_kg).items()}
    if torso is not None:
        inertial[names.TORSO] = torso.apply(inertial[names.TORSO])
    lever = direction(spec.lever_angle) * spec.crank_radius
    r = bp.designs[:, 3] / 2000.0
    o = bp.designs[:, 4] / 1000.0
    standing = np.zeros((n, 12))
    for li, leg in enumerate(names.LEGS):
        sx, sy = names.LEG_SIGNS[leg]
        for part, p in _leg_positions(spec, leg, L, n).items():
            body_pos[names.body(leg, part)] = p
        zeros = np.zeros(n)
        col = lambda x, y, zz: np.stack([x + zeros, y + zeros, zz + zeros], axis=1)  # noqa: E731
        geom_pos[names.foot_geom(leg)] = col(0.0, 0.0, -L.foot)
        site_pos[names.foot_site(leg)] = col(0.0, 0.0, -L.foot)
        for part, length in (("thigh", L.thigh), ("shank", L.shank), ("foot", L.foot),
                             ("parallel_bar", L.shank), ("knee_rod", L.thigh)):
            geom_pos[f"{leg}_{part}_visual"] = col(0.0, 0.0, -length / 2)
            geom_size[f"{leg}_{part}_visual"] = col(0.008, length / 2, 0.0)
        connect[names.equality(leg, "knee_drive")] = (col(0.0, 0.0, -L.thigh),
                                                      col(lever[0], sy * ROD_Y, lever[1]))
        connect[names.equality(leg, "pantograph")] = (col(0.0, 0.0, -L.shank),
                                                      col(0.0, sy * BAR_Y, spec.bar_offset))
        # Eq. 1 as a one-sided tendon spring on the knee flexion q = -knee hinge:
        # stiffness c_s r², force only while q > -o/r.
        with np.errstate(divide="ignore", invalid="ignore"):
            onset = np.where(r > 0, -o / np.where(r > 0, r, 1.0), 0.0)
        spring[names.spring_tendon(leg)] = (spec.spring_stiffness * r**2,
                                            np.stack([np.full(n, -10.0), onset], axis=1))
        q = pose.knee_flexion
        for jname, value in (("hip_abduction", 0.0), ("hip_pitch", pose.hip_pitch), ("knee_motor", pose.knee_motor),
                             ("knee", -q), ("ankle", q), ("parallel_bar", -q), ("knee_rod", q)):
            home[names.joint(leg, jname)] = np.asarray(value, dtype=np.float64) + zeros
        standing[:, 3 * li + 1] = pose.hip_pitch
        standing[:, 3 * li + 2] = pose.knee_motor
    body_quat = {}
    for leg in names.LEGS:
        for jname, part in JOINT_BODY.items():
            half = home[names.joint(leg, jname)] / 2.0  # every leg hinge but abduction (0 at home) is about y
            body_quat[names.body(leg, part)] = np.stack([np.cos(half), zeros, np.sin(half), zeros], axis=1)
    total_mass = sum(i.mass for i in inertial.values())
    static = static_motor_torque(L, pose, spec, total_mass * GRAVITY / 4.0)
    feedforward = spring_feedforward(np, standing, bp.designs[:, 3], bp.designs[:, 4], c_s=spec.spring_stiffness)
    d1, d2 = extension(L, pose, HOME_SINK_M)
    lift = np.zeros((n, 12))
    lift[:, 1::3], lift[:, 2::3] = d1[:, None], d2[:, None]
    home_ctrl = standing + lift + (static + feedforward) / np.tile(spec.kp(), 4)
    radius = np.asarray(spec.foot_radius, dtype=np.float64) + np.zeros(n)
    spheres = {names.foot_geom(leg): radius for leg in names.LEGS}
    return ModelParams(n, body_pos, inertial, geom_pos, geom_size, site_pos, connect, spring, home,
                       pose.hip_height - spec.hip_z, standing, static, feedforward, body_quat, home_ctrl, spheres)


# The feet's static sink into the floor (soft contact of the TPU pad plus loop compliance) that the
# `home` keyframe's targets make up for, so the robot stands at its design height (measured, C MuJoCo:
# without it the named designs stood 0.5-2.3 mm low).
HOME_SINK_M = 0.0015


def extension(L: LegLengths, pose, dh: float) -> tuple[np.ndarray, np.ndarray]:
    """Changes (Δθ1, Δθ2) of hip pitch and knee motor that move the foot dh further below the hip axis
    with no fore-aft motion: foot F = (L1 + L3)·u(θ1) + L2·u(θ2), u(φ) = (−sin φ, −cos φ); solve J Δθ = (0, −dh)."""
    a, b = L.thigh + L.foot, L.shank
    t1, t2 = pose.hip_pitch, pose.knee_motor
    j11, j12 = -a * np.cos(t1), -b * np.cos(t2)
    j21, j22 = a * np.sin(t1), b * np.sin(t2)
    det = j11 * j22 - j12 * j21
    rhs_x, rhs_z = 0.0, -dh
    return (rhs_x * j22 - j12 * rhs_z) / det, (j11 * rhs_z - j21 * rhs_x) / det


GRAVITY = 9.81
# The hinge that moves each leg body (its parent is the body above it in build's tree).
JOINT_BODY = {"hip_abduction": "hip", "hip_pitch": "thigh", "knee": "shank", "ankle": "foot",
              "parallel_bar": "parallel_bar", "knee_motor": "knee_crank", "knee_rod": "knee_rod"}


def static_motor_torque(L: LegLengths, pose, spec: RobotSpec, foot_force: np.ndarray) -> np.ndarray:
    """Motor torques (N, 12) that hold the standing pose with `foot_force` (N) up on every foot.

    τ = -Jᵀf with the analytic Jacobian of the foot contact in the motor angles (abduction about x
    at the leg plane's offset; in the plane F = (L1 + L3)·u(θ1) + L2·u(θ2)). Leg masses are neglected.
    """
    n = len(np.atleast_1d(foot_force))
    out = np.zeros((n, 12))
    for li, leg in enumerate(names.LEGS):
        sy = names.LEG_SIGNS[leg][1]
        out[:, 3 * li + 0] = -foot_force * sy * spec.leg_plane_y
        out[:, 3 * li + 1] = -foot_force * (L.thigh + L.foot) * np.sin(pose.hip_pitch)
        out[:, 3 * li + 2] = -foot_force * L.shank * np.sin(pose.knee_motor)
    return out


PAYLOAD_SIZE = (0.16, 0.10, 0.06)  # 2 kg of steel plates strapped on the torso
MAX_PAYLOAD_KG = 10.0


def check_payload(payload_kg: float) -> float:
    x = float(payload_kg)
    if not np.isfinite(x) or x < 0 or x > MAX_PAYLOAD_KG:
        raise ValueError(f"payload_kg = {payload_kg!r} is out of range; allowed: 0 to {MAX_PAYLOAD_KG:g} kg")
    return x
