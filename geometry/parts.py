"""The intermediate representation between geometry and the later stages: the parts of a design.

`LegParts` holds, for one design or a batch of N designs (leading axis), every printed part of a leg:
its parameter, named joint frames (metres, part frame) and printed mass moments. The model builder
reads only this; the print exporter reads it with solids attached (`with_solids=True`).

Mass moments come from the shipped polynomial table (exact, cheap, no CAD kernel) or, with solids,
straight from the OCC solids of this design; `tests/geometry` checks the two agree.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from geometry.catalogue import CATALOGUE, KINDS, PartKind, cad_value, parameter_of, parts_for
from geometry.design import Design
from geometry.kinematics import LegLengths, frame_points
from geometry.mass_table import MassTable, changed_raw, default_table, parts_changed, printed_of
from geometry.massprops import Moments, occ_moments, printed_moments
from geometry.spec import PrintSettings, RobotSpec, default_spec

# Parts that ride on another part's body, and the frame of that body they sit at.
PLACEMENT: dict[str, tuple[str, str]] = {
    "spring_wheel": ("shank", "wheel_centre"),
    "wire_clamp": ("shank", "wire_anchor"),
    "foot_pad": ("foot", "foot_contact"),
}


@dataclasses.dataclass(frozen=True)
class Part:
    """One printed part of one design: frames in metres in the part frame, SI mass moments."""

    kind: PartKind
    parameter: float
    count: int
    material: str
    frames: dict[str, np.ndarray]
    moments: Moments  # printed (print-aware density), part frame
    solid_mass: float  # the same solid at full material density
    volume: float  # m³
    solid: object | None = None  # geometry.solids.PartSolid when built with solids

    @property
    def name(self) -> str:
        return self.kind.name


@dataclasses.dataclass(frozen=True)
class BatchParts:
    """The same for N designs: arrays with a leading design axis, for the model builder."""

    designs: np.ndarray  # (N, 5)
    frames: dict[str, dict[str, np.ndarray]]  # part -> frame -> (N, 3)
    mass: dict[str, np.ndarray]  # part -> (N,)
    first: dict[str, np.ndarray]  # part -> (N, 3)
    second: dict[str, np.ndarray]  # part -> (N, 3, 3)
    present: dict[str, np.ndarray]  # part -> (N,) bool (wheel and clamp only with a spring)


def batch_parts(designs: np.ndarray, spec: RobotSpec | None = None,
                table: MassTable | None = None) -> BatchParts:
    """Parts of N designs from the mass table; designs is (N, 5) in Design.as_vector order. A part the
    spec's overrides (or a batch spec's per-design numbers) change comes from the driven table or CAD
    (`geometry.mass_table.changed_raw`)."""
    spec = spec or default_spec()
    table = table or default_table()
    d = np.atleast_2d(np.asarray(designs, dtype=np.float64))
    frames = frame_points(LegLengths.of_vectors(d, spec), spec)
    columns = {"thigh_scale": 0, "shank_scale": 1, "foot_scale": 2, "wheel_diameter_mm": 3,
               "spring_offset_mm": 4}
    mass, first, second, present = {}, {}, {}, {}
    changed = parts_changed(spec)  # parts a design space's spec overrides change: from CAD, not the table
    for kind in CATALOGUE:
        x = d[:, columns[kind.parameter]] if kind.parameter else np.zeros(len(d))
        has = d[:, 3] > 0 if kind.needs_spring else np.ones(len(d), dtype=bool)
        # The table is only valid inside the parameter's domain: absent parts are evaluated at the
        # domain's low end and then zeroed, so no extrapolated number leaks out.
        lo, _ = table.domains[kind.name]
        if kind.name in changed:
            m, f, s = printed_of(kind.name, *changed_raw(kind.name, np.where(has, x, lo), spec, table), spec)
        else:
            m, f, s = table.printed(kind.name, np.where(has, x, lo), spec)
        w = has.astype(np.float64)
        mass[kind.name], first[kind.name] = m * w, f * w[:, None]
        second[kind.name], present[kind.name] = s * w[:, None, None], has
    return BatchParts(d, frames, mass, first, second, present)


def _cad_part(kind: PartKind, design: Design, spec: RobotSpec, settings: PrintSettings, frames) -> Part:
    from geometry.solids import build_part_solid

    x = parameter_of(kind, design)
    solid = build_part_solid(kind.name, cad_value(kind, x, spec), spec, settings)
    density = spec.materials[spec.parts_mm[kind.name]["material"]]
    unit = occ_moments(solid.solid)
    core = occ_moments(solid.core) if solid.core is not None else None
    moments = printed_moments(unit, core, density, settings.infill)
    return Part(kind, x, 4 * kind.per_leg, spec.parts_mm[kind.name]["material"], frames, moments,
                unit.mass * density, unit.mass, solid)


def leg_parts(design: Design, spec: RobotSpec | None = None, *, with_solids: bool = False,
              settings: PrintSettings | None = None) -> dict[str, Part]:
    """The parts this design needs, by name. With solids, mass moments come from this design's CAD."""
    spec = spec or design.robot_spec()
    settings = settings or spec.print_settings
    frames = frame_points(LegLengths.of(design, spec), spec)
    if with_solids:
        return {k.name: _cad_part(k, design, spec, settings, frames[k.name]) for k in parts_for(design)}
    batch = batch_parts(design.as_vector()[None], spec)
    table = default_table()
    changed = parts_changed(spec)
    out = {}
    for kind in parts_for(design):
        x = parameter_of(kind, design)
        moments = Moments(float(batch.mass[kind.name][0]), batch.first[kind.name][0],
                          batch.second[kind.name][0])
        solid_unit = (changed_raw(kind.name, x, spec) if kind.name in changed else table.raw(kind.name, x))[0]
        density = spec.materials[spec.parts_mm[kind.name]["material"]]
        out[kind.name] = Part(kind, x, 4 * kind.per_leg, spec.parts_mm[kind.name]["material"],
                              {n: v for n, v in frames[kind.name].items()}, moments,
                              float(solid_unit[0] * density), float(solid_unit[0]))
    return out


def part_kind(name: str) -> PartKind:
    return KINDS[name]
