"""Parametric solids of every printed leg part, built with cadquery (OCC B-rep).

Why cadquery: the user needs STEP files (B-rep, exact arcs) besides STL/3MF, and OCC gives exact
volume and inertia integrals. Every part is a 2D profile in its part's (x, z) plane, extruded along
the hinge axis y (or revolved about it), and prints lying on a side face (hinge axis vertical). Its
print-aware core (the infill region inside the perimeters and top/bottom layers) is the profile inset
by the walls over the thickness less the skins; for a solid of revolution, its (radius, y) section
less the walls along the radius and the skins along y. That is how a slicer fills it.

Units: millimetres (CAD convention). The conversion to SI happens in `geometry.parts`.
Every builder is a pure function of a length (or diameter) and the spec's dimensions: no globals.
"""

from __future__ import annotations

import dataclasses
import math

import cadquery as cq

from geometry.errors import SolidError
from geometry.spec import PrintSettings, RobotSpec

# Sketch in the part's x-z plane; sketch y maps to +z, extrusion is along -y (symmetric: both sides).
_PLANE = cq.Plane(origin=(0, 0, 0), xDir=(1, 0, 0), normal=(0, -1, 0))


@dataclasses.dataclass(frozen=True)
class Circle:
    x: float
    z: float
    r: float


@dataclasses.dataclass(frozen=True)
class Profile:
    """A planar part: material discs and bars, minus holes; extruded `thickness` along y."""

    discs: tuple[Circle, ...]
    bars: tuple[tuple[Circle, Circle, float], ...]  # (from, to, width)
    holes: tuple[Circle, ...]
    thickness: float


@dataclasses.dataclass(frozen=True)
class PartSolid:
    """The solid of a part and its infill core (None: too thin to have one, printed solid)."""

    solid: cq.Solid
    core: cq.Solid | None


def _disc(x: float, z: float, r: float) -> cq.Face:
    return cq.Face.makeFromWires(cq.Wire.makeCircle(r, cq.Vector(), cq.Vector(0, 0, 1))).located(
        cq.Location(cq.Vector(x, z, 0)))


def _bar_rect(a: Circle, b: Circle, width: float) -> cq.Face:
    length = math.hypot(b.x - a.x, b.z - a.z)
    angle = math.degrees(math.atan2(b.z - a.z, b.x - a.x))
    return cq.Face.makePlane(width, length).rotate(cq.Vector(), cq.Vector(0, 0, 1), angle).located(
        cq.Location(cq.Vector((a.x + b.x) / 2, (a.z + b.z) / 2, 0)))


def _outline(profile: Profile) -> cq.Shape:
    """The profile's face(s): discs and bars fused in one boolean, the holes cut in another (one
    operation each rather than one per circle: the same face, several times faster)."""
    solid = [_disc(c.x, c.z, c.r) for c in profile.discs] + [_bar_rect(a, b, w) for a, b, w in profile.bars]
    shape = solid[0].fuse(*solid[1:]) if len(solid) > 1 else solid[0]
    if profile.holes:
        shape = shape.cut(*[_disc(h.x, h.z, h.r) for h in profile.holes])
    return shape.clean()


def _single_face(shape: cq.Shape, what: str) -> cq.Face:
    faces = shape.Faces()
    if len(faces) != 1:
        raise SolidError(f"{what}: the profile falls apart into {len(faces)} pieces")
    return faces[0]


def _inset(face: cq.Face, wall: float) -> cq.Face | None:
    """The outer outline offset inward by the walls (None: the outline collapses or OCC's offset
    comes back turned inside out, as it does when the walls are wider than the part)."""
    try:
        outer = face.outerWire().offset2D(-wall)
        inset = cq.Face.makeFromWires(outer[0]) if len(outer) == 1 else None
    except Exception:  # OCC refuses an offset that collapses the outline  # noqa: BLE001
        return None
    if inset is None or not inset.isValid() or not 0 < inset.Area() < cq.Face.makeFromWires(face.outerWire()).Area():
        return None
    return inset


def _walls(settings: PrintSettings) -> str:
    return (f"perimeters = {settings.perimeters} of line_width = {settings.line_width_mm} mm "
            f"({settings.wall_mm:.2f} mm walls)")


def _skins(settings: PrintSettings) -> str:
    return (f"top_bottom_layers = {settings.top_bottom_layers} of layer_height = {settings.layer_height_mm} mm "
            f"({settings.top_bottom_mm:.2f} mm skins)")


def unrealisable(what: str, setting: str, detail: str) -> SolidError:
    """A print setting the part's geometry cannot take: name the part and the setting."""
    return SolidError(f"{what}: print settings {setting} cannot be realised: {detail}; "
                      "use fewer or thinner walls/layers")


def _extrude(face: cq.Face, thickness: float) -> cq.Solid:
    """Place a sketch face (local x, y) in the part's x-z plane and extrude it symmetrically in y."""
    placed = face.moved(_PLANE.location).translate(cq.Vector(0, thickness / 2, 0))
    return cq.Solid.extrudeLinear(placed, cq.Vector(0, -thickness, 0))


def extruded(profile: Profile, settings: PrintSettings, what: str, with_core: bool = True) -> PartSolid:
    """The extruded part and, unless it is printed solid, its infill core. Walls or skins that leave
    no core are refused (a slicer would print such a part solid, which is not the settings' mass)."""
    face = _single_face(_outline(profile), what)
    solid = _extrude(face, profile.thickness)
    if not solid.isValid():
        raise SolidError(f"{what}: extruded solid is not valid")
    if not with_core:
        return PartSolid(solid, None)
    core_thickness = profile.thickness - 2 * settings.top_bottom_mm
    if core_thickness <= 0:
        raise unrealisable(what, _skins(settings), f"the part is {profile.thickness:g} mm thick")
    outer = _inset(face, settings.wall_mm)
    if outer is None:
        raise unrealisable(what, _walls(settings), "the outline has no room inside them")
    try:
        # Perimeters also run around every hole: the inset outline less every hole grown by the walls
        # (a 2D cut, then one extrusion). (Circles are grown directly: OCC's offset2D misplaces a lone
        # circular wire.)
        if profile.holes:
            area = outer.cut(*[_disc(h.x, h.z, h.r + settings.wall_mm) for h in profile.holes])
            faces = area.Faces()
            pieces = [_extrude(f, core_thickness) for f in faces]
            core = pieces[0] if len(pieces) == 1 else cq.Compound.makeCompound(pieces)
        else:
            core = _extrude(outer, core_thickness)
        volume = core.Volume()
        ok = core.isValid() and 0 < volume < solid.Volume()
    except Exception:  # OCC: an empty or null result of the cuts  # noqa: BLE001
        ok = False
    if not ok:
        raise unrealisable(what, _walls(settings), "the walls round the holes leave no infill core")
    return PartSolid(solid, core)


def _convex(points: list[tuple[float, float]]) -> bool:
    turns = [(b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])
             for a, b, c in zip(points, points[1:] + points[:1], points[2:] + points[:2])]
    return all(t >= -1e-12 for t in turns) or all(t <= 1e-12 for t in turns)


def _revolved_core(points: list[tuple[float, float]], settings: PrintSettings, what: str) -> cq.Solid | None:
    """The infill core of a part revolved about y and printed with y vertical, as a slicer fills it:
    on every layer the perimeters take the walls off the section's radial extent (round the bore and
    the rim), and a point is solid skin unless the section also holds it the top/bottom layers above
    and below. So the (radius, y) section is eroded by the walls along the radius, intersected with
    the section eroded by the top/bottom layers along y. For a convex section each erosion by a
    segment is the intersection of the section moved to the segment's two ends."""
    if not _convex(points):
        raise SolidError(f"{what}: the infill core of a non-convex revolved section is not modelled; "
                         "print it solid")
    w, tb = settings.wall_mm, settings.top_bottom_mm
    core = None
    for dx, dy in ((w, 0.0), (-w, 0.0), (0.0, tb), (0.0, -tb)):
        moved = [(x - dx, y - dy) for x, y in points]
        face = cq.Face.makeFromWires(cq.Wire.makePolygon([cq.Vector(x, y, 0) for x, y in moved], close=True))
        core = face if core is None else core.intersect(face)
    faces = core.Faces() if core is not None else []
    if len(faces) != 1 or faces[0].Area() <= 1e-6:
        raise unrealisable(what, f"{_walls(settings)} and {_skins(settings)}",
                           "they fill the whole section, leaving no infill core")
    return cq.Solid.revolve(faces[0], 360.0, cq.Vector(0, 0, 0), cq.Vector(0, 1, 0))


def _revolved(points: list[tuple[float, float]], settings: PrintSettings, what: str,
              with_core: bool = True) -> PartSolid:
    """Revolve a closed (radius, y) outline about the part's y axis (the hinge axis)."""
    wire = cq.Wire.makePolygon([cq.Vector(x, y, 0) for x, y in points], close=True)
    face = cq.Face.makeFromWires(wire)
    solid = cq.Solid.revolve(face, 360.0, cq.Vector(0, 0, 0), cq.Vector(0, 1, 0))
    if not solid.isValid():
        raise SolidError(f"{what}: revolved solid is not valid")
    return PartSolid(solid, _revolved_core(points, settings, what) if with_core else None)


# ----- part profiles ------------------------------------------------------------------------------

def _hub(spec: RobotSpec, radius: float) -> tuple[tuple[Circle, ...], tuple[Circle, ...]]:
    h = spec.holes_mm
    discs = (Circle(0, 0, radius),)
    holes = [Circle(0, 0, h["hub_bore_diameter"] / 2)]
    n = int(h["hub_bolt_count"])
    for i in range(n):
        a = 2 * math.pi * i / n
        holes.append(Circle(h["hub_bolt_circle"] / 2 * math.cos(a), h["hub_bolt_circle"] / 2 * math.sin(a),
                            h["hub_bolt_diameter"] / 2))
    return discs, tuple(holes)


def _lever_xz(spec: RobotSpec) -> tuple[float, float]:
    c = spec.crank_radius * 1000.0
    return -c * math.sin(spec.lever_angle), -c * math.cos(spec.lever_angle)


def thigh_profile(length: float, spec: RobotSpec) -> Profile:
    d, h = spec.parts_mm["thigh"], spec.holes_mm
    s = spec.bar_offset * 1000.0
    hub_discs, hub_holes = _hub(spec, d["hub_radius"])
    hip, knee, bar = Circle(0, 0, d["hub_radius"]), Circle(0, -length, d["knee_boss_radius"]), \
        Circle(0, -length + s, spec.bar_pivot_boss_radius * 1000.0)
    return Profile(
        discs=hub_discs + (knee, bar),
        bars=((hip, knee, d["width"]),),
        holes=hub_holes + (
            Circle(0, -length, h["pivot_bearing_diameter"] / 2),
            Circle(0, -length + s, h["pivot_shaft_diameter"] / 2),  # also hooks the spring
        ),
        thickness=d["thickness"],
    )


def shank_profile(length: float, spec: RobotSpec) -> Profile:
    d, h = spec.parts_mm["shank"], spec.holes_mm
    lx, lz = _lever_xz(spec)
    knee, ankle = Circle(0, 0, d["knee_boss_radius"]), Circle(0, -length, d["ankle_boss_radius"])
    lever = Circle(lx, lz, spec.bar_pivot_boss_radius * 1000.0)
    return Profile(
        discs=(knee, ankle, lever),
        bars=((knee, ankle, d["width"]), (knee, lever, 2 * lever.r)),
        holes=(
            Circle(0, 0, h["pivot_shaft_diameter"] / 2),
            Circle(0, -length, h["pivot_bearing_diameter"] / 2),
            Circle(lx, lz, h["pivot_shaft_diameter"] / 2),
        ),
        thickness=d["thickness"],
    )


def foot_profile(length: float, spec: RobotSpec) -> Profile:
    d, h = spec.parts_mm["foot"], spec.holes_mm
    s = spec.bar_offset * 1000.0
    pad_bore = spec.parts_mm["foot_pad"]["bore"]
    heel, ankle, toe = Circle(0, s, d["boss_radius"]), Circle(0, 0, d["boss_radius"]), \
        Circle(0, -length, pad_bore / 2)
    return Profile(
        discs=(heel, ankle, toe),
        bars=((heel, toe, d["width"]),),
        holes=(Circle(0, s, h["pivot_shaft_diameter"] / 2), Circle(0, 0, h["pivot_shaft_diameter"] / 2)),
        thickness=d["thickness"],
    )


def link_profile(kind: str, length: float, spec: RobotSpec) -> Profile:
    """Parallel bar and knee rod: a bar with a bearing seat at each end."""
    d, h = spec.parts_mm[kind], spec.holes_mm
    a, b = Circle(0, 0, d["boss_radius"]), Circle(0, -length, d["boss_radius"])
    seat = h["pivot_bearing_diameter"] / 2
    return Profile(discs=(a, b), bars=((a, b, d["width"]),),
                   holes=(Circle(0, 0, seat), Circle(0, -length, seat)), thickness=d["thickness"])


def crank_profile(spec: RobotSpec) -> Profile:
    d, h = spec.parts_mm["knee_crank"], spec.holes_mm
    lx, lz = _lever_xz(spec)
    hub_discs, hub_holes = _hub(spec, d["hub_radius"])
    pin = Circle(lx, lz, d["boss_radius"])
    return Profile(discs=hub_discs + (pin,), bars=((Circle(0, 0, 0), pin, 2 * d["boss_radius"]),),
                   holes=hub_holes + (Circle(lx, lz, h["pivot_shaft_diameter"] / 2),),
                   thickness=d["thickness"])


def clamp_profile(offset: float, spec: RobotSpec) -> Profile:
    """Wire clamp: the wire hole and the clamp screw are `6 + o` mm apart, so printing it sets o."""
    length, height, thickness = spec.parts_mm["wire_clamp"]["size"]
    wire = spec.parts_mm["wire_clamp"]["wire_hole"]
    pitch = 6.0 + offset
    a, b = Circle(0, 0, height / 2), Circle(pitch, 0, height / 2)
    return Profile(discs=(a, b), bars=((a, b, height),),
                   holes=(Circle(0, 0, wire / 2), Circle(pitch, 0, 1.1)), thickness=thickness)


def wheel_outline(diameter: float, spec: RobotSpec) -> list[tuple[float, float]]:
    d = spec.parts_mm["spring_wheel"]
    r_in, r_groove, r_out = d["bore"] / 2, diameter / 2, diameter / 2 + d["flange"]
    t, g = d["thickness"] / 2, 1.0  # groove half width 1 mm for a 0.8 mm steel wire
    return [(r_in, -t), (r_out, -t), (r_out, -g), (r_groove, -g), (r_groove, g), (r_out, g),
            (r_out, t), (r_in, t)]


def pad_outline(spec: RobotSpec) -> list[tuple[float, float]]:
    """Foot pad: a TPU tyre of the contact radius around the toe boss, rounded outer edge."""
    d = spec.parts_mm["foot_pad"]
    r, bore, t = d["radius"], d["bore"] / 2, spec.parts_mm["foot"]["thickness"] / 2 + 3.0
    e = 3.0  # edge chamfer
    return [(bore, -t), (r - e, -t), (r, -t + e), (r, t - e), (r - e, t), (bore, t)]


def build_part_solid(kind: str, value: float, spec: RobotSpec, settings: PrintSettings) -> PartSolid:
    """The solid of part `kind` for its design parameter `value` (a length in mm, or ø / o in mm)."""
    part = _build(kind, value, spec, settings)
    if spec.parts_mm[kind].get("solid", False):
        return PartSolid(part.solid, None)
    return part


def _build(kind: str, value: float, spec: RobotSpec, settings: PrintSettings) -> PartSolid:
    if kind not in spec.parts_mm:
        raise SolidError(f"unknown part kind {kind!r}")
    core = not spec.parts_mm[kind].get("solid", False)
    if kind == "spring_wheel":
        return _revolved(wheel_outline(value, spec), settings, kind, with_core=core)
    if kind == "foot_pad":
        return _revolved(pad_outline(spec), settings, kind, with_core=core)
    profile = profile_of(kind, value, spec)
    if profile is None:
        raise SolidError(f"unknown part kind {kind!r}")
    return extruded(profile, settings, kind, with_core=core)


def profile_of(kind: str, value: float, spec: RobotSpec) -> Profile | None:
    """The planar profile of an extruded part (None for the revolved wheel and pad)."""
    planar = {"thigh": thigh_profile, "shank": shank_profile, "foot": foot_profile,
              "wire_clamp": clamp_profile}
    if kind in planar:
        return planar[kind](value, spec)
    if kind in ("parallel_bar", "knee_rod"):
        return link_profile(kind, value, spec)
    if kind == "knee_crank":
        return crank_profile(spec)
    return None
