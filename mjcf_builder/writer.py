"""`write_model_dir`: a Menagerie-style folder for one design.

    dogger.xml            robot (MjSpec.to_xml), visual meshes of the printed parts in assets/
    dogger_payload.xml    the same robot carrying the task-2 payload
    scene.xml             includes dogger.xml: floor, light, camera
    scene_payload.xml     includes dogger_payload.xml
    assets/*.stl          visual meshes from geometry (mm, scaled at load)
    README.md             design, spec hash, masses per body

Written into a temporary sibling directory and renamed at the end: a failure leaves nothing.
"""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np

from geometry.design import Design
from geometry.parts import PLACEMENT
from geometry.spec import default_spec
from mjcf_builder import names
from mjcf_builder.build import build
from mjcf_builder.scene import scene_xml

PAYLOAD_KG = 2.0
# Which MJCF body of a leg shows which part mesh (parts placed on another body via PLACEMENT).
_MESH_BODY = {"thigh": "thigh", "shank": "shank", "foot": "foot", "parallel_bar": "parallel_bar",
              "knee_rod": "knee_rod", "knee_crank": "knee_crank"}


def _add_meshes(spec: mujoco.MjSpec, design: Design, meshes: dict[str, str], frames) -> None:
    for part, file in meshes.items():
        spec.add_mesh(name=f"{part}_mesh", file=file, scale=[1e-3] * 3)
    for leg in names.LEGS:
        for part in meshes:
            body_part, at = PLACEMENT.get(part, (_MESH_BODY.get(part), None))
            pos = np.zeros(3) if at is None else np.asarray(frames[body_part][at])
            body = spec.body(names.body(leg, body_part))
            body.add_geom(name=f"{leg}_{part}_mesh", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"{part}_mesh",
                          pos=pos.tolist(), contype=0, conaffinity=0, group=1,
                          rgba=[0.9, 0.55, 0.2, 1] if part in ("thigh", "shank", "foot") else [0.75, 0.75, 0.78, 1])


def write_model_dir(design: Design, out: Path, *, force: bool = False, meshes: bool = True,
                    weighed: Path | None = None) -> dict:
    """Write the model folder; returns a summary (files, masses). `weighed`: a CSV of the printed
    parts' scale masses (`inertia-check --weighed` format): the model of the parts as printed."""
    from mjcf_builder.inertia_check import printed_parts
    from printable.staging import check_output_dir, staged_dir

    spec_r = design.robot_spec()
    out = Path(out)
    printed = printed_parts(design, weighed) if weighed is not None else None  # refuse before writing
    check_output_dir(out, force)
    with staged_dir(out) as tmp:
        mesh_files = _write_meshes(design, tmp / "assets") if meshes else {}
        from geometry.kinematics import LegLengths, frame_points

        frames = {k: {n: v for n, v in f.items()} for k, f in frame_points(LegLengths.of(design, spec_r), spec_r).items()}
        for name, payload in (("dogger.xml", 0.0), ("dogger_payload.xml", PAYLOAD_KG)):
            m = build(design, payload_kg=payload, weighed_kg=printed.kg if printed else None)
            m.meshdir = "."
            m.modelfiledir = str(tmp)
            _add_meshes(m, design, mesh_files, frames)
            m.compile()  # refuse to write a model MuJoCo cannot load
            (tmp / name).write_text(m.to_xml())
        (tmp / "scene.xml").write_text(scene_xml("dogger.xml"))
        (tmp / "scene_payload.xml").write_text(scene_xml("dogger_payload.xml", "dogger scene with payload"))
        summary = _summary(design, tmp / "scene.xml") | {"weighed": printed.to_dict() if printed else None}
        (tmp / "README.md").write_text(_readme(design, summary, printed))
    return summary


def _write_meshes(design: Design, folder: Path) -> dict[str, str]:
    from geometry.parts import leg_parts
    from printable.export import mesh_of

    folder.mkdir()
    files = {}
    for name, part in leg_parts(design, with_solids=True).items():
        path = folder / f"{name}.stl"
        mesh_of(part).export(path)
        files[name] = f"assets/{path.name}"
    return files


def _summary(design: Design, scene: Path) -> dict:
    m = mujoco.MjModel.from_xml_path(str(scene))
    bodies = {m.body(i).name: float(m.body_mass[i]) for i in range(1, m.nbody)}
    return {"design": design.as_dict(), "label": design.label(), "design_space": design.space.record(),
            "robot_spec_sha256": default_spec().sha256,
            "total_mass_kg": float(m.body_mass.sum()), "body_mass_kg": bodies, "nq": m.nq, "nv": m.nv,
            "nu": m.nu, "neq": m.neq}


def _readme(design: Design, s: dict, printed=None) -> str:
    rows = "\n".join(f"| {name} | {mass * 1e3:.1f} |" for name, mass in s["body_mass_kg"].items())
    weighed = "" if printed is None else f"""
## Printed parts as weighed

Built from the scale masses in `{printed.source}` (`--weighed`): each listed part has its weighed mass,
its inertia scaled by the same ratio and its centre of mass kept; unlisted parts keep the nominal
print-aware mass.

{printed.markdown()}
"""
    return f"""# Dogger, design {s['label']}

Generated by `dogger mjcf` from the design
`{json.dumps(s['design'], ensure_ascii=False)}` and robot spec `{s['robot_spec_sha256'][:16]}`.
Design space `{s['design_space']['name']}` (`{s['design_space']['file']}`, sha256
`{s['design_space']['sha256']}`).

Open it with `python -m mujoco.viewer --mjcf scene.xml` (or `scene_payload.xml` for task 2's 2 kg load).

- Closed chains: `<connect>` equalities close the pantograph (foot parallel to thigh) and the knee
  drive (knee motor at the hip, a rod to the shank); the PEA spring of Eq. 1 is the tendon
  `*_knee_spring` (one-sided via its spring length).
- 12 position servos (CyberGear: ±12 N·m), IMU site with framequat, gyro and accelerometer, foot
  sites, and a `home` keyframe: the robot stands at this design's height with its controls alone
  (static load, knee-spring feed-forward and the feet's ~2 mm sink in the targets).
- It opens in the home pose (the default configuration is the standing pose: feet on the floor,
  joints in range). The viewer starts with zero controls, which ask for straight legs: press
  *Load key* (`home`) for the standing controls.
- Knee stops as hard as the loops (also on the knee drive's rod): the motors' 12 N·m cannot push the
  knee past [0.45, 2.55] rad. Torso box, hip housings, links and feet touch the floor.
- Total mass {s['total_mass_kg']:.3f} kg; nq {s['nq']}, nv {s['nv']}, {s['nu']} actuators, {s['neq']} loop closures.

| body | mass (g) |
|---|---|
{rows}
{weighed}
License: Apache-2.0, as the Dogger toolkit.
"""
