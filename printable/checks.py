"""Printability and assembly checks, run before any file is written.

Each failed check raises `PrintabilityError` naming the part and the check; `printable.export`
writes nothing then. The kinematic checks are those of thesis Sec. III-A1: at λ = 1.30 front and rear
legs must not collide over the working range, at λ = 0.70 the pantograph's thigh pivot must clear
the hip motor's output axis.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from geometry.design import Design
from geometry.errors import GeometryError
from geometry.kinematics import LegLengths, leg_points, standing_pose, transmission_angle
from geometry.spec import RobotSpec


class PrintabilityError(GeometryError):
    def __init__(self, part: str, check: str, detail: str):
        super().__init__(f"{part}: {check} failed: {detail}")
        self.part, self.check = part, check


@dataclasses.dataclass(frozen=True)
class CheckResult:
    part: str
    check: str
    value: float
    limit: float
    unit: str

    @property
    def ok(self) -> bool:
        return self.value >= self.limit


def mesh_ok(part: str, mesh) -> None:
    """Watertight, consistently wound, a positive volume: what a slicer needs."""
    if not mesh.is_watertight:
        raise PrintabilityError(part, "watertight", "the mesh has open edges")
    if not mesh.is_winding_consistent:
        raise PrintabilityError(part, "manifold", "inconsistent face winding")
    if not mesh.is_volume or mesh.volume <= 0:
        raise PrintabilityError(part, "manifold", "the mesh does not enclose a positive volume")


def fits_bed(part: str, extents_mm: np.ndarray, spec: RobotSpec) -> CheckResult:
    """The part in its print pose (`printable.orient`: x, y on the bed, z up) inside the printer's volume."""
    bed = np.asarray(spec.printer_bed_mm, dtype=np.float64)
    margin = float(np.min(bed - np.asarray(extents_mm, dtype=np.float64)))
    if margin < 0:
        raise PrintabilityError(part, "printer bed",
                                f"{' × '.join(f'{e:.1f}' for e in extents_mm)} mm lying on its largest face "
                                f"does not fit {spec.printer_name} {' × '.join(f'{b:g}' for b in bed)} mm")
    return CheckResult(part, "printer bed", margin, 0.0, "mm")


def boss_walls(part: str, profile, spec: RobotSpec) -> list[CheckResult]:
    """Radial wall left around each bearing seat and shaft hole of a planar part."""
    results = []
    limit = spec.holes_mm["min_boss_wall"]
    for hole in profile.holes:
        around = [d.r for d in profile.discs if abs(d.x - hole.x) < 1e-9 and abs(d.z - hole.z) < 1e-9]
        if not around:
            around = [w / 2 for a, b, w in profile.bars if _on_segment(hole, a, b)]
        if not around:
            continue
        wall = max(around) - hole.r
        if wall < limit:
            raise PrintabilityError(part, "minimum wall at a boss",
                                    f"{wall:.2f} mm around the hole at ({hole.x:.1f}, {hole.z:.1f}) mm; "
                                    f"needs ≥ {limit} mm")
        results.append(CheckResult(part, "boss wall", wall, limit, "mm"))
    return results


def _on_segment(p, a, b) -> bool:
    ab = np.array([b.x - a.x, b.z - a.z])
    ap = np.array([p.x - a.x, p.z - a.z])
    t = float(ap @ ab / max(ab @ ab, 1e-12))
    return 0 <= t <= 1 and np.linalg.norm(ap - t * ab) < 1e-6


def motor_axis_clearance(design: Design, spec: RobotSpec) -> CheckResult:
    """The pantograph's thigh pivot must clear the hip motor's output hub (binding at λ1 = 0.70)."""
    distance = design.thigh_scale * spec.thigh_length - spec.bar_offset
    need = spec.hip_axis_boss_radius + spec.bar_pivot_boss_radius + spec.min_linkage_clearance
    if distance < need:
        raise PrintabilityError("thigh", "linkage clear of the motor axis",
                                f"bar pivot {distance * 1000:.1f} mm from the hip axis; needs ≥ {need * 1000:.1f} mm")
    return CheckResult("thigh", "linkage clear of the motor axis", distance * 1000, need * 1000, "mm")


def knee_drive_transmission(spec: RobotSpec) -> CheckResult:
    """The knee-drive parallelogram stays away from its dead points over the knee range."""
    q = np.linspace(*spec.joint_ranges["knee_flexion"], 101)
    gamma = transmission_angle(q, spec)
    worst = float(np.min(np.minimum(gamma, np.pi - gamma)))
    if worst < spec.min_transmission_angle:
        raise PrintabilityError("knee_rod", "transmission angle",
                                f"{np.degrees(worst):.1f}° at the worst knee angle; needs ≥ "
                                f"{np.degrees(spec.min_transmission_angle):.1f}°")
    return CheckResult("knee_rod", "transmission angle", float(np.degrees(worst)),
                       float(np.degrees(spec.min_transmission_angle)), "°")


def _segments(lengths: LegLengths, hip_pitch, knee_motor, spec: RobotSpec, hip_x: float):
    pts = leg_points(lengths, hip_pitch, knee_motor, spec)
    shift = np.array([hip_x, 0.0])
    chain = [("hip", "knee"), ("knee", "ankle"), ("bar_foot", "foot"), ("bar_thigh", "bar_foot")]
    return [(pts[a] + shift, pts[b] + shift) for a, b in chain]


def _point_segment(p, a, b) -> np.ndarray:
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _cross(u, v):
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Exact minimum distance between 2D segments p1-q1 and p2-q2, batched over leading axes."""
    d = np.minimum.reduce([_point_segment(p1, p2, q2), _point_segment(q1, p2, q2),
                           _point_segment(p2, p1, q1), _point_segment(q2, p1, q1)])
    r, s_ = q1 - p1, q2 - p2
    denom = _cross(r, s_)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = _cross(p2 - p1, s_) / denom
        u = _cross(p2 - p1, r) / denom
    crossing = (np.abs(denom) > 1e-18) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    return np.where(crossing, 0.0, d)


def front_rear_clearance(design: Design, spec: RobotSpec, samples: int = 7) -> CheckResult:
    """Front and rear leg of one side, each anywhere in its working range: links must not touch."""
    L = LegLengths.of(design, spec)
    pose = standing_pose(L, spec)
    hp = pose.hip_pitch + np.linspace(-spec.working_hip_pitch, spec.working_hip_pitch, samples)
    kf = spec.standing_knee_flexion + np.linspace(-spec.working_knee_flexion, spec.working_knee_flexion, samples)
    th1, qf = np.meshgrid(hp, kf, indexing="ij")
    th1, th2 = th1.ravel(), (th1 - qf).ravel()
    front = _segments(L, th1[:, None], th2[:, None], spec, spec.hip_x)
    rear = _segments(L, th1[None, :], th2[None, :], spec, -spec.hip_x)
    envelope = max(spec.parts_mm[k]["width"] for k in ("thigh", "shank", "foot")) / 1000.0
    worst = np.inf
    for fa, fb in front:
        for ra, rb in rear:
            fa_, fb_ = np.broadcast_arrays(fa, fb)
            ra_, rb_ = np.broadcast_arrays(ra, rb)
            fa_, fb_, ra_, rb_ = np.broadcast_arrays(fa_, fb_, ra_, rb_)
            worst = min(worst, float(_segment_distance(fa_, fb_, ra_, rb_).min()))
    gap = worst - envelope  # two half-widths
    if gap < spec.leg_clearance:
        raise PrintabilityError("legs", "front/rear leg collision",
                                f"front and rear legs come {gap * 1000:.1f} mm apart in the working range; "
                                f"needs ≥ {spec.leg_clearance * 1000:.1f} mm")
    return CheckResult("legs", "front/rear leg clearance", gap * 1000, spec.leg_clearance * 1000, "mm")


def design_checks(design: Design, spec: RobotSpec) -> list[CheckResult]:
    return [motor_axis_clearance(design, spec), knee_drive_transmission(spec),
            front_rear_clearance(design, spec)]
