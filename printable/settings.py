"""Print settings: the user's `--print-settings` file, each part's settings, and the slicer's names.

The print-aware mass of a part (`geometry.massprops.printed_moments`) assumes how a slicer fills it:
walls of `perimeters × line_width`, `top_bottom_layers × layer_height` solid skins, the rest at the
infill fraction, or solid. A slicer matches that mass only at those settings and at a few more that
the model takes as given (gyroid infill with no infill anchors, no solid infill for small areas, no
minimum shell thickness, one line width everywhere). Every part carries all of them: in the manifest,
as per-object settings in its 3MF and in the plates, and as a PrusaSlicer config per material.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

from geometry.errors import SpecError
from geometry.spec import PrintSettings, RobotSpec, default_spec, validate_print_settings

# The settings file's keys: name -> (PrintSettings field, integer?, low, high, unit).
KEYS: dict[str, tuple[str, bool, float, float, str]] = {
    "layer_height": ("layer_height_mm", False, 0.05, 0.6, "mm"),
    "line_width": ("line_width_mm", False, 0.2, 1.2, "mm"),
    "perimeters": ("perimeters", True, 1, 10, ""),
    "top_bottom_layers": ("top_bottom_layers", True, 1, 20, ""),
    "infill": ("infill", False, 0.0, 1.0, "(fraction)"),
    "nozzle": ("nozzle_mm", False, 0.1, 1.2, "mm"),
}
FILAMENT_DIAMETER_MM = 1.75
# What the mass model takes as given (PrusaSlicer option names and values).
MODEL_ASSUMES = {"fill_pattern": "gyroid", "infill_anchor": "0",
                 "solid_infill_below_area": "0", "top_solid_min_thickness": "0",
                 "bottom_solid_min_thickness": "0"}
WIDTH_KEYS = ("extrusion_width", "perimeter_extrusion_width", "external_perimeter_extrusion_width",
              "infill_extrusion_width", "solid_infill_extrusion_width", "top_infill_extrusion_width")
# TPU is printed slowly (a Bowden or direct drive pushing a flexible filament); mm/s.
MATERIAL_SPEEDS = {"TPU": {"perimeter_speed": "20", "external_perimeter_speed": "15", "infill_speed": "25",
                           "solid_infill_speed": "20", "top_solid_infill_speed": "15", "gap_fill_speed": "15"}}


def _expected(key: str) -> str:
    _, integer, lo, hi, unit = KEYS[key]
    kind = "an integer" if integer else "a number"
    return f"{kind} from {lo:g} to {hi:g}{(' ' + unit) if unit else ''}"


def load_print_settings(path: Path, base: PrintSettings | None = None) -> PrintSettings:
    """A user's print-settings TOML: a `[print]` table (or bare keys) with the robot spec's keys.
    Every refusal is one SpecError line naming the file, the key and what it expects."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise SpecError(f"cannot read print settings {path}: {exc.strerror}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"{path}: not UTF-8 text (byte 0x{data[exc.start]:02x} at offset {exc.start}); "
                        "expected a TOML file with a [print] table") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: malformed TOML: {exc}") from None
    if "print" in raw:
        table, where = raw["print"], "print."
        if not isinstance(table, dict):
            got = "an array of tables [[print]]" if isinstance(table, list) and table and all(
                isinstance(t, dict) for t in table) else f"{table!r}"
            raise SpecError(f"{path}: key print must be a table [print] with keys {', '.join(KEYS)}; got {got}")
        others = sorted(set(raw) - {"print"})
        if others:
            raise SpecError(f"{path}: unknown key(s) {', '.join(others)} beside [print]; "
                            f"put {', '.join(KEYS)} in the [print] table")
    else:
        table, where = raw, ""
    unknown = sorted(set(table) - set(KEYS))
    if unknown:
        raise SpecError(f"{path}: unknown key(s) {', '.join(where + k for k in unknown)}; keys: {', '.join(KEYS)}")
    values = dataclasses.asdict(base or default_spec().print_settings)
    for key, value in table.items():
        field, integer, lo, hi, _ = KEYS[key]
        ok = isinstance(value, int) if integer else isinstance(value, (int, float))
        if isinstance(value, bool) or not ok:
            raise SpecError(f"{path}: {where}{key} = {value!r} must be {_expected(key)}")
        if not lo <= value <= hi:
            raise SpecError(f"{path}: {where}{key} = {value!r} is out of range; expected {_expected(key)}")
        values[field] = float(value) if not integer else value
    settings = PrintSettings(**values)
    validate_print_settings(settings, str(path))
    return settings


@dataclasses.dataclass(frozen=True)
class PartSettings:
    """What a part's printed mass assumes."""

    material: str
    density_g_cm3: float
    solid: bool
    layer_height_mm: float
    line_width_mm: float
    perimeters: int
    top_bottom_layers: int
    infill: float  # 1.0 when solid

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def part_settings(kind: str, spec: RobotSpec, settings: PrintSettings) -> PartSettings:
    material = str(spec.parts_mm[kind]["material"])
    solid = bool(spec.parts_mm[kind].get("solid", False))
    return PartSettings(material, spec.materials[material] / 1000.0, solid, settings.layer_height_mm,
                        settings.line_width_mm, settings.perimeters, settings.top_bottom_layers,
                        1.0 if solid else settings.infill)


def _num(x: float) -> str:
    return f"{x:.6g}"


def prusa_object_settings(ps: PartSettings) -> dict[str, str]:
    """PrusaSlicer per-object options that give the part the mass the manifest states."""
    out = {"layer_height": _num(ps.layer_height_mm), "perimeters": str(ps.perimeters),
           "top_solid_layers": str(ps.top_bottom_layers), "bottom_solid_layers": str(ps.top_bottom_layers),
           "fill_density": f"{_num(ps.infill * 100)}%"}
    out |= {k: _num(ps.line_width_mm) for k in WIDTH_KEYS}
    out |= MODEL_ASSUMES
    if ps.solid:
        # Gyroid cannot fill solid (PrusaSlicer's 100 % gyroid is ~58 % of the volume). Solid infill
        # fills the part to its perimeters exactly, so the extra overlap PrusaSlicer adds by default
        # (25 %, "theoretically this shouldn't be needed") would be extruded on top of a full volume:
        # +3.8 % on the 0.8 g wire clamp. (Sparse parts keep it: it makes up for perimeters spaced
        # narrower than their line width, which the wall model counts at full width.)
        out |= {"fill_pattern": "rectilinear", "infill_overlap": "0%"}
    return out | MATERIAL_SPEEDS.get(ps.material, {})


# Temperatures of each material's filament (°C): first layer, other layers; bed first layer, other layers.
# PrusaSlicer's generic filament profiles' values (Generic PLA, Generic PETG, Generic FLEX).
FILAMENT_TEMPERATURES = {"PLA": (215, 210, 60, 60), "PETG": (240, 250, 85, 90), "TPU": (240, 240, 50, 50)}
TPU_FIRST_LAYER_SPEED = "15"
# PrusaSlicer's automatic supports, as `printable.orient.support_need` reproduces them.
SUPPORT_ON = {"support_material": "1", "support_material_auto": "1", "support_material_threshold": "0",
              "dont_support_bridges": "1"}
SUPPORT_OFF = {"support_material": "0"}
# Options PrusaSlicer applies per object (the rest of a part's options are per region: per volume).
OBJECT_KEYS = ("layer_height", "extrusion_width", "support_material", "support_material_auto",
               "support_material_threshold", "dont_support_bridges")


def profile_name(ps: PartSettings, support: bool) -> str:
    """The profile (setting group) of a part: its material, `_solid` when printed solid, `_support`
    when it needs support: `PETG`, `PLA_solid`, `PLA_solid_support`, ..."""
    return ps.material + ("_solid" if ps.solid else "") + ("_support" if support else "")


def part_options(ps: PartSettings, support: bool) -> dict[str, str]:
    """Every option that is the part's own: its object settings and its support."""
    return prusa_object_settings(ps) | (SUPPORT_ON if support else SUPPORT_OFF)


def filament_options(material: str, spec: RobotSpec) -> dict[str, str]:
    first, other, bed_first, bed = FILAMENT_TEMPERATURES.get(material, FILAMENT_TEMPERATURES["PLA"])
    return {"filament_type": material, "filament_diameter": _num(FILAMENT_DIAMETER_MM),
            "filament_density": _num(spec.materials[material] / 1000.0),
            "first_layer_temperature": str(first), "temperature": str(other),
            "first_layer_bed_temperature": str(bed_first), "bed_temperature": str(bed)}


def printer_options(spec: RobotSpec, settings: PrintSettings) -> dict[str, str]:
    bx, by, bz = spec.printer_bed_mm
    return {"printer_technology": "FFF", "printer_notes": f"Dogger export: {spec.printer_name}",
            "bed_shape": f"0x0,{_num(bx)}x0,{_num(bx)}x{_num(by)},0x{_num(by)}", "max_print_height": _num(bz),
            "nozzle_diameter": _num(settings.nozzle_mm), "use_relative_e_distances": "1"}


def prusa_profile(ps: PartSettings, support: bool, spec: RobotSpec, settings: PrintSettings) -> dict[str, str]:
    """The whole config one setting group slices with: printer (bed shape, nozzle), filament (density,
    temperatures) and print settings, the part's own options included; no skirt or brim (the
    manifest's masses count the parts only)."""
    out = printer_options(spec, settings) | filament_options(ps.material, spec)
    out |= {"first_layer_height": _num(settings.layer_height_mm),
            "first_layer_extrusion_width": _num(settings.line_width_mm), "skirts": "0", "brim_width": "0"}
    if ps.material == "TPU":
        out["first_layer_speed"] = TPU_FIRST_LAYER_SPEED
    return out | part_options(ps, support)


def ini_text(config: dict[str, str], title: str) -> str:
    """A PrusaSlicer config file (File > Import Config, or `--load`)."""
    head = (f"# {title}\n# Written by the Dogger export: the printer, filament and print settings the manifest's "
            "printed masses assume.\n")
    return head + "".join(f"{k} = {config[k]}\n" for k in sorted(config))
