"""`export_design`: print files (STL, 3MF, STEP) and `manifest.json` for one design.

Everything is built and checked in memory first; files are written into a temporary sibling
directory that is renamed onto the output only when complete, so a failure leaves nothing behind.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from pathlib import Path

import numpy as np

from geometry.catalogue import cad_value
from geometry.design import Design
from geometry.parts import Part, leg_parts
from geometry.spec import PrintSettings, RobotSpec, default_spec
from printable.staging import check_output_dir, staged_dir
from printable.checks import CheckResult, boss_walls, design_checks, fits_bed, mesh_ok

FORMATS = ("stl", "3mf", "step")
LINEAR_TOLERANCE_MM = 0.02
ANGULAR_TOLERANCE_RAD = 0.2


@dataclasses.dataclass(frozen=True)
class PrintedPart:
    part: Part
    mesh: object  # trimesh.Trimesh, mm
    checks: tuple[CheckResult, ...]


def mesh_of(part: Part):
    """Tessellate the part's solid into a watertight trimesh (mm)."""
    import trimesh

    verts, tris = part.solid.solid.tessellate(LINEAR_TOLERANCE_MM, ANGULAR_TOLERANCE_RAD)
    return trimesh.Trimesh(np.array([v.toTuple() for v in verts]), np.array(tris), process=True)


def prepare(design: Design, spec: RobotSpec, settings: PrintSettings) -> tuple[list[PrintedPart], list[CheckResult]]:
    """Build, mesh and check every part; raises PrintabilityError before anything is written."""
    from geometry.solids import profile_of

    global_checks = design_checks(design, spec)
    printed = []
    for name, part in leg_parts(design, spec, with_solids=True, settings=settings).items():
        mesh = mesh_of(part)
        mesh_ok(name, mesh)
        checks = [fits_bed(name, mesh.extents, spec)]
        profile = profile_of(name, cad_value(part.kind, part.parameter, spec), spec)
        if profile is not None:
            checks += boss_walls(name, profile, spec)
        printed.append(PrintedPart(part, mesh, tuple(checks)))
    return printed, global_checks


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _write_part(pp: PrintedPart, folder: Path, formats: tuple[str, ...]) -> dict[str, dict[str, str]]:
    import cadquery as cq

    files = {}
    stem = pp.part.name
    for fmt in formats:
        path = folder / f"{stem}.{fmt}"
        if fmt == "step":
            cq.exporters.export(cq.Workplane().add(pp.part.solid.solid), str(path), exportType="STEP")
        else:
            pp.mesh.export(path, file_type=fmt)
        files[fmt] = {"path": path.name, "sha256": _sha256(path)}
    return files


def robot_mass(parts: list[Part], design: Design, spec: RobotSpec) -> dict[str, float]:
    printed = sum(p.moments.mass * p.count for p in parts)
    bought = sum(m.mass_kg * m.count for m in spec.masses) + (4 * spec.spring_mass if design.has_spring else 0.0)
    return {"printed_kg": printed, "non_printed_kg": bought, "total_kg": printed + bought}


def manifest(design: Design, spec: RobotSpec, settings: PrintSettings, printed: list[PrintedPart],
             files: dict[str, dict], global_checks: list[CheckResult]) -> dict:
    parts = []
    for pp in printed:
        p = pp.part
        props = p.moments.props(p.name)
        parts.append({
            "name": p.name, "description": p.kind.description, "count": p.count, "material": p.material,
            "depends_on": p.kind.parameter, "parameter": p.parameter,
            "files": files[p.name],
            "volume_mm3": p.volume * 1e9, "printed_mass_g": p.moments.mass * 1e3,
            "solid_mass_g": p.solid_mass * 1e3,
            "com_mm": (props.com * 1e3).tolist(), "inertia_kg_m2": props.fullinertia().tolist(),
            "bbox_mm": pp.mesh.extents.tolist(),
            "joint_frames_mm": {k: (np.asarray(v) * 1e3).tolist() for k, v in p.frames.items()},
            "checks": [dataclasses.asdict(c) for c in pp.checks],
        })
    return {
        "format": "dogger-print-manifest/1",
        "design": design.as_dict(), "design_label": design.label(),
        "robot_spec_sha256": spec.sha256,
        "print_settings": settings.as_dict(), "printer": {"name": spec.printer_name, "bed_mm": spec.printer_bed_mm},
        "parts": parts,
        "non_printed": [{"name": m.name, "mass_g": m.mass_kg * 1e3, "count": m.count} for m in spec.masses]
        + ([{"name": "extension spring and wire", "mass_g": spec.spring_mass * 1e3, "count": 4}]
           if design.has_spring else []),
        "mass": robot_mass([pp.part for pp in printed], design, spec),
        "design_checks": [dataclasses.asdict(c) for c in global_checks],
        "created_unix": int(time.time()),
    }


def export_design(design: Design, out: Path, *, formats: tuple[str, ...] = FORMATS, force: bool = False,
                  settings: PrintSettings | None = None, spec: RobotSpec | None = None) -> dict:
    """Write the design's print files and manifest into `out`; returns the manifest."""
    spec = spec or default_spec()
    settings = settings or spec.print_settings
    unknown = sorted(set(formats) - set(FORMATS))
    if unknown or not formats:
        raise ValueError(f"--format {','.join(formats)!s}: allowed formats are {', '.join(FORMATS)}")
    out = Path(out)
    check_output_dir(out, force)
    printed, global_checks = prepare(design, spec, settings)
    with staged_dir(out) as tmp:
        files = {pp.part.name: _write_part(pp, tmp, formats) for pp in printed}
        data = manifest(design, spec, settings, printed, files, global_checks)
        (tmp / "manifest.json").write_text(json.dumps(data, indent=2) + "\n")
    return data
