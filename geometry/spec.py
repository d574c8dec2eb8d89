"""The robot spec: the package data file `data/robot_spec.toml`, loaded and validated once.

The file is written in CAD units (mm, g). This module is the one mm-to-SI boundary for the spec:
`RobotSpec` holds metres, kilograms and radians; the raw part dimensions for CAD stay in mm under
`RobotSpec.parts_mm` because the solids are built in mm.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from geometry.errors import SpecError

MM = 1e-3
G = 1e-3
# Bodies a bought part can sit on (robot_spec.toml, [[masses]]).
MASS_BODIES = ("torso", "torso_at_hips", "hip", "thigh")


@dataclasses.dataclass(frozen=True)
class MassItem:
    """A bought (non-printed) part: its mass is weighed or from a datasheet, its inertia a box."""

    name: str
    body: str  # one of MASS_BODIES
    mass_kg: float
    count: int
    pos_m: tuple[float, float, float]
    size_m: tuple[float, float, float]


@dataclasses.dataclass(frozen=True)
class PrintSettings:
    layer_height_mm: float
    line_width_mm: float
    perimeters: int
    top_bottom_layers: int
    infill: float
    nozzle_mm: float

    @property
    def wall_mm(self) -> float:
        return self.perimeters * self.line_width_mm

    @property
    def top_bottom_mm(self) -> float:
        return self.top_bottom_layers * self.layer_height_mm

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    sha256: str
    hip_x: float
    hip_y: float
    leg_plane_y: float
    hip_z: float
    torso_size: tuple[float, float, float]
    imu_pos: tuple[float, float, float]
    thigh_length: float
    shank_length: float
    foot_length: float
    foot_radius: float
    bar_offset: float
    crank_radius: float
    lever_angle: float
    min_transmission_angle: float
    hip_axis_boss_radius: float
    bar_pivot_boss_radius: float
    min_linkage_clearance: float
    leg_clearance: float
    standing_knee_flexion: float
    joint_ranges: dict[str, tuple[float, float]]
    working_hip_pitch: float
    working_knee_flexion: float
    actuator: dict[str, object]
    spring_stiffness: float
    spring_mass: float
    system_power: float
    masses: tuple[MassItem, ...]
    materials: dict[str, float]  # density, kg/m³
    print_settings: PrintSettings
    printer_name: str
    printer_bed_mm: tuple[float, float, float]
    holes_mm: dict[str, float]
    parts_mm: dict[str, dict[str, object]]
    # `section.key` numbers a design's space set over the file's (sorted; empty for the file itself):
    # `sha256` stays the file's, and the mass table is not used for the parts these change.
    overrides: tuple[tuple[str, float], ...] = ()
    # `section.key` numbers held per design (a batch spec, `batched_spec`): the attributes behind them
    # are (N,) arrays, one value per design of the batch; empty for the spec of one design.
    per_design: tuple[str, ...] = ()

    @property
    def armature(self) -> float:
        a = self.actuator
        return float(a["rotor_inertia"]) * float(a["gear_ratio"]) ** 2

    def kp(self) -> np.ndarray:
        return np.array(self.actuator["kp"], dtype=np.float64)

    def kd(self) -> np.ndarray:
        return np.array(self.actuator["kd"], dtype=np.float64)


def _get(table: dict, key: str, kind: type | tuple, where: str):
    if key not in table:
        raise SpecError(f"robot spec: missing key {where}.{key}")
    value = table[key]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or isinstance(value, bool):
        raise SpecError(f"robot spec: {where}.{key} = {value!r} has the wrong type")
    return value


def _vec(table: dict, key: str, n: int, where: str, scale: float = 1.0) -> tuple[float, ...]:
    value = _get(table, key, list, where)
    if len(value) != n or not all(isinstance(v, (int, float)) for v in value):
        raise SpecError(f"robot spec: {where}.{key} must be {n} numbers, got {value!r}")
    return tuple(float(v) * scale for v in value)


def _positive(name: str, value: float) -> float:
    if not value > 0:
        raise SpecError(f"robot spec: {name} = {value!r} must be positive")
    return value


def _numeric_leaves(table: dict, prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    for key, value in table.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_numeric_leaves(value, path + "."))
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            out[path] = float(value)
    return out


def _apply_overrides(raw: dict, overrides: dict[str, float], source: str) -> None:
    """Set `section.key` numbers of the raw spec (a design space's `set` and `scale` drives)."""
    known = _numeric_leaves(raw)
    for path, value in overrides.items():
        if path not in known:
            raise SpecError(f"{source}: no number {path} to set (a design-space drive)")
        *tables, key = path.split(".")
        node = raw
        for t in tables:
            node = node[t]
        node[key] = float(value)


def parse_spec(text: str, *, source: str = "robot_spec.toml",
               overrides: dict[str, float] | None = None) -> RobotSpec:
    """The validated spec of `text`; `overrides` (`section.key` -> value in the file's units) set
    numbers before validation, as a design of a space that drives them needs (`sha256` stays the
    file's: the design's values are recorded beside it)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{source}: malformed TOML: {exc}") from None
    if overrides:
        _apply_overrides(raw, dict(overrides), source)
    for section in ("body", "legs", "linkage", "joints", "actuator", "spring", "system", "masses",
                    "materials", "print", "printer", "holes", "parts"):
        if section not in raw:
            raise SpecError(f"{source}: missing section [{section}]")
    body, legs, link, joints = raw["body"], raw["legs"], raw["linkage"], raw["joints"]
    f = lambda t, k, w: _get(t, k, float, w)  # noqa: E731
    ranges = {}
    for key in ("hip_abduction_range", "hip_pitch_range", "knee_motor_range", "knee_flexion_range"):
        lo, hi = _vec(joints, key, 2, "joints")
        if not lo < hi:
            raise SpecError(f"{source}: joints.{key} = [{lo}, {hi}] must be increasing")
        ranges[key.removesuffix("_range")] = (lo, hi)
    masses = []
    for i, item in enumerate(raw["masses"]):
        where = f"masses[{i}]"
        body_name = _get(item, "body", str, where)
        if body_name not in MASS_BODIES:
            raise SpecError(f"{source}: {where}.body = {body_name!r}; allowed: {', '.join(MASS_BODIES)}")
        if body_name in ("torso_at_hips", "hip", "thigh") and _get(item, "count", int, where) != 4:
            raise SpecError(f"{source}: {where}.count must be 4 for body {body_name!r} (one per leg)")
        masses.append(MassItem(
            name=_get(item, "name", str, where),
            body=body_name,
            mass_kg=_positive(f"{where}.mass", f(item, "mass", where) * G),
            count=_get(item, "count", int, where),
            pos_m=_vec(item, "pos", 3, where, MM),
            size_m=_vec(item, "size", 3, where, MM),
        ))
    materials = {k: _positive(f"materials.{k}", float(v)) * 1000.0 for k, v in raw["materials"].items()}
    pr = raw["print"]
    settings = PrintSettings(
        layer_height_mm=f(pr, "layer_height", "print"),
        line_width_mm=f(pr, "line_width", "print"),
        perimeters=_get(pr, "perimeters", int, "print"),
        top_bottom_layers=_get(pr, "top_bottom_layers", int, "print"),
        infill=f(pr, "infill", "print"),
        nozzle_mm=f(pr, "nozzle", "print"),
    )
    validate_print_settings(settings, source)
    parts = raw["parts"]
    for name, dims in parts.items():
        if dims.get("material") not in materials:
            raise SpecError(
                f"{source}: parts.{name}.material = {dims.get('material')!r}; known: {', '.join(materials)}"
            )
    spec = RobotSpec(
        sha256=hashlib.sha256(text.encode()).hexdigest(),
        hip_x=f(body, "hip_x", "body") * MM,
        hip_y=f(body, "hip_y", "body") * MM,
        leg_plane_y=f(body, "leg_plane_y", "body") * MM,
        hip_z=f(body, "hip_z", "body") * MM,
        torso_size=_vec(body, "torso_size", 3, "body", MM),
        imu_pos=_vec(body, "imu_pos", 3, "body", MM),
        thigh_length=_positive("legs.thigh_length", f(legs, "thigh_length", "legs") * MM),
        shank_length=_positive("legs.shank_length", f(legs, "shank_length", "legs") * MM),
        foot_length=_positive("legs.foot_length", f(legs, "foot_length", "legs") * MM),
        foot_radius=_positive("legs.foot_radius", f(legs, "foot_radius", "legs") * MM),
        bar_offset=_positive("linkage.bar_offset", f(link, "bar_offset", "linkage") * MM),
        crank_radius=_positive("linkage.crank_radius", f(link, "crank_radius", "linkage") * MM),
        lever_angle=f(link, "lever_angle", "linkage"),
        min_transmission_angle=f(link, "min_transmission_angle", "linkage"),
        hip_axis_boss_radius=f(link, "hip_axis_boss_radius", "linkage") * MM,
        bar_pivot_boss_radius=f(link, "bar_pivot_boss_radius", "linkage") * MM,
        min_linkage_clearance=f(link, "min_linkage_clearance", "linkage") * MM,
        leg_clearance=f(link, "leg_clearance", "linkage") * MM,
        standing_knee_flexion=f(joints, "standing_knee_flexion", "joints"),
        joint_ranges=ranges,
        working_hip_pitch=f(joints, "working_hip_pitch", "joints"),
        working_knee_flexion=f(joints, "working_knee_flexion", "joints"),
        actuator=dict(raw["actuator"]),
        spring_stiffness=_positive("spring.stiffness", f(raw["spring"], "stiffness", "spring")),
        spring_mass=f(raw["spring"], "mass", "spring") * G,
        system_power=f(raw["system"], "power", "system"),
        masses=tuple(masses),
        materials=materials,
        print_settings=settings,
        printer_name=_get(raw["printer"], "name", str, "printer"),
        printer_bed_mm=_vec(raw["printer"], "bed", 3, "printer"),
        holes_mm={k: float(v) for k, v in raw["holes"].items()},
        parts_mm={k: dict(v) for k, v in parts.items()},
        overrides=tuple(sorted((k, float(v)) for k, v in (overrides or {}).items())),
    )
    lo, hi = spec.joint_ranges["knee_flexion"]
    if not lo < spec.standing_knee_flexion < hi:
        raise SpecError(f"{source}: joints.standing_knee_flexion must lie inside knee_flexion_range")
    for key in ("kp", "kd", "action_scale"):
        _vec(spec.actuator, key, 3, "actuator")
    return spec


def validate_print_settings(s: PrintSettings, source: str = "print settings") -> None:
    checks = {
        "layer_height": (s.layer_height_mm, 0.05, 0.6, "mm"),
        "line_width": (s.line_width_mm, 0.2, 1.2, "mm"),
        "perimeters": (s.perimeters, 1, 10, ""),
        "top_bottom_layers": (s.top_bottom_layers, 1, 20, ""),
        "infill": (s.infill, 0.0, 1.0, "(fraction)"),
        "nozzle": (s.nozzle_mm, 0.1, 1.2, "mm"),
    }
    for key, (value, lo, hi, unit) in checks.items():
        if not lo <= value <= hi:
            raise SpecError(f"{source}: {key} = {value!r} is out of range; allowed: {lo} to {hi} {unit}")


def load_print_settings(path: Path) -> PrintSettings:
    """A user's print-settings TOML ([print] table, keys as in the robot spec)."""
    try:
        raw = tomllib.loads(Path(path).read_text())
    except OSError as exc:
        raise SpecError(f"cannot read print settings {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: malformed TOML: {exc}") from None
    table = raw.get("print", raw)
    base = dataclasses.asdict(default_spec().print_settings)
    keymap = {"layer_height": "layer_height_mm", "line_width": "line_width_mm", "nozzle": "nozzle_mm",
              "perimeters": "perimeters", "top_bottom_layers": "top_bottom_layers", "infill": "infill"}
    unknown = sorted(set(table) - set(keymap))
    if unknown:
        raise SpecError(f"{path}: unknown key(s) {', '.join(unknown)}; keys: {', '.join(keymap)}")
    for key, value in table.items():
        want = int if key in ("perimeters", "top_bottom_layers") else (int, float)
        if isinstance(value, bool) or not isinstance(value, want):
            raise SpecError(f"{path}: {key} = {value!r} must be a number")
        base[keymap[key]] = value
    settings = PrintSettings(**base)
    validate_print_settings(settings, str(path))
    return settings


def _default_text() -> str:
    return resources.files("geometry").joinpath("data/robot_spec.toml").read_text()


@functools.cache
def default_spec() -> RobotSpec:
    return parse_spec(_default_text())


@functools.cache
def spec_fields() -> dict[str, float]:
    """Every number of the packaged robot spec as `section.key` -> value (file units: mm, g, rad):
    what a design space may drive. Arrays and the [[masses]] list are not addressable."""
    return _numeric_leaves(tomllib.loads(_default_text()))


@functools.cache
def _spec_with(overrides: tuple[tuple[str, float], ...]) -> RobotSpec:
    return parse_spec(_default_text(), overrides=dict(overrides))


# Spec numbers a batch of designs may hold one value each of (`batched_spec`): `section.key` -> the
# RobotSpec attribute (SI: the file's mm times MM) or, for a part dimension, its key under `parts_mm`
# (mm, as the file). `mjcf_builder.params.model_params` reads them per design; every other number is
# one for the whole batch.
PER_DESIGN_FIELDS: dict[str, tuple[str, ...]] = {
    "body.hip_x": ("hip_x",),
    "body.hip_y": ("hip_y",),
    "legs.foot_radius": ("foot_radius",),
    "parts.foot_pad.radius": ("parts_mm", "foot_pad", "radius"),
}
_PER_DESIGN_POSITIVE = ("legs.foot_radius", "parts.foot_pad.radius")  # parse_spec's _positive, and the pad


def batched_spec(values: dict[str, np.ndarray]) -> RobotSpec:
    """The packaged spec with some numbers held per design: `values` maps `section.key` (one of
    PER_DESIGN_FIELDS) to one value per design (N,), in the file's units. Each design's numbers are
    what `spec_with({path: value})` gives it, computed the same way (the file's mm times MM)."""
    base = default_spec()
    if not values:
        return base
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in values.items()}
    sizes = {a.shape for a in arrays.values()}
    if len(sizes) != 1 or len(next(iter(sizes))) != 1:
        raise SpecError(f"per-design spec numbers must be (N,) arrays of one N, got shapes "
                        f"{ {k: a.shape for k, a in arrays.items()} }")
    changes: dict[str, object] = {}
    parts = {k: dict(v) for k, v in base.parts_mm.items()}
    for path, a in sorted(arrays.items()):
        if path not in PER_DESIGN_FIELDS:
            raise SpecError(f"robot spec: {path} cannot be held per design; per-design numbers: "
                            f"{', '.join(PER_DESIGN_FIELDS)}")
        if not np.all(np.isfinite(a)):
            raise SpecError(f"robot spec: {path} per design must be finite numbers")
        if path in _PER_DESIGN_POSITIVE and not np.all(a > 0):
            raise SpecError(f"robot spec: {path} = {float(a.min())!r} must be positive")
        where = PER_DESIGN_FIELDS[path]
        if where[0] == "parts_mm":
            parts[where[1]][where[2]] = a
        else:
            changes[where[0]] = a * MM
    return dataclasses.replace(base, parts_mm=parts, per_design=tuple(sorted(arrays)), **changes)


def spec_with(overrides: dict[str, float]) -> RobotSpec:
    """The packaged spec with `section.key` numbers set (cached); no overrides: `default_spec()`."""
    if not overrides:
        return default_spec()
    return _spec_with(tuple(sorted((k, float(v)) for k, v in overrides.items())))
