"""`export_design`: print files (STL, 3MF, STEP), build plates and `manifest.json` for one design.

Frames: every STL and 3MF is written in its print frame (`printable.orient`: lying on its largest
flat face, z = 0 on the bed, centred on the configured bed); the manifest gives each part's
print-frame -> joint-frame transform. STEP files stay in the part's joint frame (the design frame a
CAD user assembles in). The simulation model meshes the solids itself (`mjcf_builder`), in joint
frames, and never reads these files.

Each part belongs to a setting group (`printable.settings.profile_name`: its material, solid or not,
with support or not) whose PrusaSlicer profile `prusaslicer_<group>.ini` the manifest names per part.
Every 3MF (a part's own, and the plates of `printable.plates`, every part of the whole robot per
material) carries that profile as its project config, so PrusaSlicer slices it with nothing else, and
each part's own options per object or volume (`printable.threemf`).

Everything is built, oriented, arranged and checked in memory first; files are written through
`printable.staging`, so a failure leaves nothing behind.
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
from geometry.spec import PrintSettings, RobotSpec
from printable.checks import CheckResult, boss_walls, design_checks, fits_bed, mesh_ok
from printable.orient import PrintPose, SupportNeed, in_print_frame, print_pose, support_need
from printable.plates import Plate, arrange, check_plate
from printable.settings import (OBJECT_KEYS, PartSettings, ini_text, part_options, part_settings, profile_name,
                                prusa_profile)
from printable.threemf import project_config_text
from printable.staging import check_output_dir, staged_dir

FORMATS = ("stl", "3mf", "step")
LINEAR_TOLERANCE_MM = 0.02
ANGULAR_TOLERANCE_RAD = 0.2


@dataclasses.dataclass(frozen=True)
class PrintedPart:
    part: Part
    mesh: object  # trimesh.Trimesh, mm, joint frame
    pose: PrintPose
    settings: PartSettings
    support: SupportNeed
    checks: tuple[CheckResult, ...]
    print_mesh: object  # the mesh in its print frame (on the bed, centred)

    @property
    def profile(self) -> str:
        return profile_name(self.settings, self.support.needs_support)

    @property
    def options(self) -> dict[str, str]:
        return part_options(self.settings, self.support.needs_support)


def mesh_of(part: Part):
    """Tessellate the part's solid into a watertight trimesh (mm): OCC's incremental mesher at the
    tolerances above (as cadquery's `Shape.tessellate` calls it), read face by face into arrays."""
    import trimesh
    from OCP.BRep import BRep_Tool
    from OCP.BRepMesh import BRepMesh_IncrementalMesh
    from OCP.BRepTools import BRepTools
    from OCP.TopAbs import TopAbs_REVERSED
    from OCP.TopLoc import TopLoc_Location

    shape = part.solid.solid
    if not BRepTools.Triangulation_s(shape.wrapped, LINEAR_TOLERANCE_MM):
        BRepMesh_IncrementalMesh(shape.wrapped, LINEAR_TOLERANCE_MM, True, ANGULAR_TOLERANCE_RAD)
    verts, tris, offset = [], [], 0
    for face in shape.Faces():
        loc = TopLoc_Location()
        poly = BRep_Tool.Triangulation_s(face.wrapped, loc)
        if poly is None:
            continue
        trsf = loc.Transformation()
        n = poly.NbNodes()
        verts += [(p.X(), p.Y(), p.Z()) for p in (poly.Node(i).Transformed(trsf) for i in range(1, n + 1))]
        t = np.array([poly.Triangle(i).Get() for i in range(1, poly.NbTriangles() + 1)], dtype=np.int64) - 1
        if face.wrapped.Orientation() == TopAbs_REVERSED:
            t = t[:, [0, 2, 1]]
        tris.append(t + offset)
        offset += n
    return trimesh.Trimesh(np.array(verts, dtype=np.float64), np.concatenate(tris), process=True)


def prepare(design: Design, spec: RobotSpec, settings: PrintSettings
            ) -> tuple[list[PrintedPart], list[CheckResult], list[Plate]]:
    """Build, mesh, orient, check and arrange every part; raises before anything is written."""
    from geometry.solids import profile_of

    global_checks = design_checks(design, spec)
    printed = []
    for name, part in leg_parts(design, spec, with_solids=True, settings=settings).items():
        mesh = mesh_of(part)
        mesh_ok(name, mesh)
        pose = print_pose(name, mesh, spec.printer_bed_mm)
        checks = [fits_bed(name, pose.extents_mm, spec)]
        profile = profile_of(name, cad_value(part.kind, part.parameter, spec), spec)
        if profile is not None:
            checks += boss_walls(name, profile, spec)
        laid = in_print_frame(mesh, pose)
        support = support_need(laid, settings.layer_height_mm, settings.layer_height_mm, settings.line_width_mm)
        printed.append(PrintedPart(part, mesh, pose, part_settings(name, spec, settings), support, tuple(checks),
                                   laid))
    plates = arrange(_footprints(printed), spec.printer_bed_mm, spec.printer_name)
    for plate in plates:
        check_plate(plate, _footprints(printed), spec.printer_bed_mm)
    return printed, global_checks, plates


def _footprints(printed: list[PrintedPart]) -> dict[str, tuple[str, int, tuple[float, float]]]:
    return {pp.part.name: (pp.part.material, pp.part.count, tuple(float(e) for e in pp.pose.extents_mm[:2]))
            for pp in printed}


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def profiles(printed: list[PrintedPart], spec: RobotSpec, settings: PrintSettings) -> dict[str, dict[str, str]]:
    """Setting group -> its whole PrusaSlicer config; every part of a group has the same options."""
    out: dict[str, dict[str, str]] = {}
    for pp in printed:
        config = prusa_profile(pp.settings, pp.support.needs_support, spec, settings)
        if pp.profile in out and out[pp.profile] != config:  # pragma: no cover - a group is its options
            raise RuntimeError(f"{pp.part.name}: profile {pp.profile} has other options than its group's")
        out[pp.profile] = config
    return out


def _project(config: dict[str, str], what: str) -> str:
    return project_config_text(config, f"Dogger export: PrusaSlicer project config of {what}")


def _write_part(pp: PrintedPart, folder: Path, formats: tuple[str, ...],
                configs: dict[str, dict[str, str]]) -> dict[str, dict[str, str]]:
    import cadquery as cq

    from printable.threemf import Object3MF, Volume3MF, write_3mf

    files = {}
    stem = pp.part.name
    for fmt in formats:
        path = folder / f"{stem}.{fmt}"
        if fmt == "step":  # the design (joint) frame, for CAD
            cq.exporters.export(cq.Workplane().add(pp.part.solid.solid), str(path), exportType="STEP")
        elif fmt == "3mf":
            obj = Object3MF(stem, (Volume3MF.of(stem, pp.print_mesh),), pp.options)
            write_3mf(path, [obj], _project(configs[pp.profile], f"{stem} ({pp.profile})"))
        else:
            pp.print_mesh.export(path, file_type=fmt)
        files[fmt] = {"path": path.name, "sha256": _sha256(path), "frame": "joint" if fmt == "step" else "print"}
    return files


def _write_plates(printed: list[PrintedPart], plates: list[Plate], folder: Path, spec: RobotSpec,
                  configs: dict[str, dict[str, str]]) -> list[dict]:
    """One 3MF per plate: one object holding a volume per copy, each the part's print-pose mesh moved to
    its place on the plate (so PrusaSlicer's command line, which arranges objects, keeps the layout),
    with the part's region options; the object carries the options PrusaSlicer takes per object
    (support on where any of its parts needs it); the project config is the profile of the plate's
    first part by name."""
    from printable.threemf import Object3MF, Volume3MF, write_3mf

    by_name = {pp.part.name: pp for pp in printed}
    centre = np.eye(4)
    centre[:2, 3] = [-spec.printer_bed_mm[0] / 2, -spec.printer_bed_mm[1] / 2]
    (folder / "plates").mkdir()
    out = []
    for plate in plates:
        parts = [by_name[p.part] for p in plate.placements]
        volumes = tuple(Volume3MF.of(p.name, pp.print_mesh, {k: v for k, v in pp.options.items() if k not in OBJECT_KEYS},
                                     p.transform() @ centre)
                        for p, pp in zip(plate.placements, parts))
        support = any(pp.support.needs_support for pp in parts)
        base = min(parts, key=lambda pp: (pp.support.needs_support != support, pp.part.name))
        config = dict(configs[base.profile])
        obj_options = {k: v for k, v in base.options.items() if k in OBJECT_KEYS}
        name = Path(plate.file).stem
        path = folder / plate.file
        write_3mf(path, [Object3MF(name, volumes, obj_options)], _project(config, f"plate {name}"))
        out.append({"file": plate.file, "sha256": _sha256(path), "material": plate.material,
                    "profile": base.profile, "support": support,
                    "printed_mass_g": sum(pp.part.moments.mass * 1e3 for pp in parts),
                    "objects": [{"name": p.name, "part": p.part, "leg": p.leg,
                                 "centre_mm": list(p.centre_mm), "turned_90deg": p.turned}
                                for p in plate.placements]})
    return out


def _write_configs(configs: dict[str, dict[str, str]], folder: Path) -> dict[str, str]:
    out = {}
    for group, config in sorted(configs.items()):
        path = folder / f"prusaslicer_{group}.ini"
        path.write_text(ini_text(config, f"PrusaSlicer profile {group}: the parts whose manifest entry names it"))
        out[group] = path.name
    return out


def robot_mass(parts: list[Part], design: Design, spec: RobotSpec) -> dict[str, float]:
    printed = sum(p.moments.mass * p.count for p in parts)
    bought = sum(m.mass_kg * m.count for m in spec.masses) + (4 * spec.spring_mass if design.has_spring else 0.0)
    return {"printed_kg": printed, "non_printed_kg": bought, "total_kg": printed + bought}


def _print_entry(pp: PrintedPart, plates: list[dict]) -> dict:
    pose = pp.pose
    return {
        "orientation": pose.describe(),
        "bed_face_normal_joint_frame": (pose.bed_face_normal.round(9) + 0.0).tolist(),
        "bed_face_area_mm2": pose.bed_face_area_mm2,
        "print_to_joint_frame_mm": (pose.part_from_print.round(9) + 0.0).tolist(),
        "bbox_mm": pose.extents_mm.tolist(),
        "needs_support": pp.support.needs_support, "support": pp.support.reason(),
        "support_detail": pp.support.as_dict(),
        "settings": pp.settings.as_dict(),
        "slicer_profile": f"prusaslicer_{pp.profile}.ini",
        "slicer_object_settings": pp.options,
        "plates": [{"file": p["file"], "object": o["name"]} for p in plates for o in p["objects"]
                   if o["part"] == pp.part.name],
    }


def manifest(design: Design, spec: RobotSpec, settings: PrintSettings, printed: list[PrintedPart],
             files: dict[str, dict], global_checks: list[CheckResult], plates: list[dict],
             configs: dict[str, str]) -> dict:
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
            "bbox_mm": pp.pose.extents_mm.tolist(), "bbox_joint_frame_mm": pp.mesh.extents.tolist(),
            "joint_frames_mm": {k: (np.asarray(v) * 1e3).tolist() for k, v in p.frames.items()},
            "print": _print_entry(pp, plates),
            "checks": [dataclasses.asdict(c) for c in pp.checks],
        })
    # Format 3 (issue 30): slicer_configs per setting group, parts[].print.slicer_profile and support_detail,
    # plates[].profile, support and printed_mass_g.
    return {
        "format": "dogger-print-manifest/3",
        "design": design.as_dict(), "design_label": design.label(),
        "design_space": design.space.record(),  # name, sha256, file (added without a format change)
        "robot_spec_sha256": spec.sha256,
        "frames": {"stl": "print", "3mf": "print", "step": "joint",
                   "note": "print frame: z = 0 on the bed, centred on the bed; "
                           "parts[].print.print_to_joint_frame_mm maps it to the joint frame (mm)"},
        "print_settings": settings.as_dict(), "printer": {"name": spec.printer_name, "bed_mm": spec.printer_bed_mm},
        "slicer_configs": configs,
        "plates": plates,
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
    """Write the design's print files, plates and manifest into `out`; returns the manifest."""
    spec = spec or design.robot_spec()
    settings = settings or spec.print_settings
    unknown = sorted(set(formats) - set(FORMATS))
    if unknown or not formats:
        raise ValueError(f"--format {','.join(formats)!s}: allowed formats are {', '.join(FORMATS)}")
    out = Path(out)
    check_output_dir(out, force)
    printed, global_checks, plates = prepare(design, spec, settings)
    groups = profiles(printed, spec, settings)
    with staged_dir(out) as tmp:
        files = {pp.part.name: _write_part(pp, tmp, formats, groups) for pp in printed}
        plate_entries = _write_plates(printed, plates, tmp, spec, groups)
        configs = _write_configs(groups, tmp)
        data = manifest(design, spec, settings, printed, files, global_checks, plate_entries, configs)
        (tmp / "manifest.json").write_text(json.dumps(data, indent=2) + "\n")
    return data
