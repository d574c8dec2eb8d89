"""The printed parts of one leg: what each depends on, which body carries it, how many to print.

All leg parts are planar extrusions symmetric about their mid-plane (or solids of revolution), so one
part serves left and right legs: the assembly flips it. No mirrored variants have to be printed.
"""

from __future__ import annotations

import dataclasses

from geometry.design import THESIS, Design
from geometry.spec import RobotSpec


@dataclasses.dataclass(frozen=True)
class PartKind:
    name: str
    parameter: str | None  # the design field it depends on (None: the same part for every design)
    body: str  # the MJCF body that carries it
    per_leg: int
    needs_spring: bool = False
    description: str = ""


CATALOGUE: tuple[PartKind, ...] = (
    PartKind("thigh", "thigh_scale", "thigh", 1, description="hip flange to knee, carries the bar pivot"),
    PartKind("shank", "shank_scale", "shank", 1, description="knee to ankle, with the knee-drive lever"),
    PartKind("foot", "foot_scale", "foot", 1, description="heel pivot, ankle and toe; parallel to the thigh"),
    PartKind("foot_pad", None, "foot", 1, description="TPU tyre on the toe: the contact"),
    PartKind("parallel_bar", "shank_scale", "parallel_bar", 1, description="pantograph bar, thigh to heel"),
    PartKind("knee_rod", "thigh_scale", "knee_rod", 1, description="knee drive rod, crank to shank lever"),
    PartKind("knee_crank", None, "knee_crank", 1, description="on the knee motor flange at the hip"),
    PartKind("spring_wheel", "wheel_diameter_mm", "shank", 1, needs_spring=True,
             description="wire wheel of diameter ø on the knee axis"),
    PartKind("wire_clamp", "spring_offset_mm", "shank", 1, needs_spring=True,
             description="wire clamp; its hole pitch sets the offset o"),
)
KINDS = {k.name: k for k in CATALOGUE}
LEGS = ("FL", "FR", "RL", "RR")


def parameter_range(kind: PartKind) -> tuple[float, float]:
    """The range of the part's parameter as it enters `parameter_value` (scales or mm): its bounds in
    the thesis's design space (geometry/spaces/thesis.toml), over which the mass table is fitted."""
    if kind.parameter is None:
        return (0.0, 0.0)
    p = THESIS[kind.parameter]
    return (p.low, p.high)


def parameter_of(kind: PartKind, design: Design) -> float:
    return 0.0 if kind.parameter is None else float(getattr(design, kind.parameter))


def cad_value(kind: PartKind, parameter: float, spec: RobotSpec) -> float:
    """The dimension the CAD builder takes (mm): a joint-to-joint length, ø or o."""
    nominal = {"thigh": spec.thigh_length, "knee_rod": spec.thigh_length, "shank": spec.shank_length,
               "parallel_bar": spec.shank_length, "foot": spec.foot_length}
    if kind.name in nominal:
        return parameter * nominal[kind.name] * 1000.0
    return parameter


def parts_for(design: Design) -> tuple[PartKind, ...]:
    """The parts this design needs: no wheel and no clamp when no spring is fitted (ø = 0), nor any
    part a parameter of the design's space switches off at its off value (`removes`)."""
    absent = design.absent_parts()
    return tuple(k for k in CATALOGUE if (design.has_spring or not k.needs_spring) and k.name not in absent)
