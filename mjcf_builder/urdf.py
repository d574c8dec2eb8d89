"""`write_urdf_dir(design, out)`: the same robot as URDF, for ROS and simulators that read URDF.

    dogger.urdf      links = the MJCF bodies (same names, frames and inertials), joints = its hinges
    meshes/*.stl     visual meshes of the printed parts from geometry (mm, scale 0.001)
    README.md        the closed loops and their mimic equivalent, masses, what URDF cannot carry

Everything is read from the compiled MJCF of `mjcf_builder.build` (bodies, joint axes and ranges,
damping, inertials, the foot contact spheres), so the two files describe one robot. The XML is
built with xml.etree.ElementTree.

Closed loops. URDF is a tree. The MJCF tree already is the spanning tree of each leg's two loops,
which MuJoCo closes with `<connect>` (knee_rod→shank lever, parallel_bar→foot heel); the URDF drops
those two connects and instead makes every passive joint follow the two motors of its leg. In the
leg plane every body turns with either the thigh (θ1 = hip_pitch: thigh, foot, knee_rod) or the shank
(θ2 = knee_motor: shank, parallel_bar, knee_crank), so each passive hinge is ±(θ2 − θ1)
(`DEPENDENT`, from the kinematics in `geometry.kinematics`; `check_dependent_joints` checks it
against the MJCF home keyframe every time a URDF is written). A URDF `<mimic>` follows ONE joint, so
each passive hinge is written as two coaxial hinges through a massless frame link: the first mimics
hip_pitch, the second knee_motor, and their sum is the MJCF hinge. The actuated joints stay ordinary
revolute joints that a ROS controller (or `joint_state_publisher`) drives.
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from geometry.catalogue import KINDS
from geometry.design import Design
from geometry.parts import PLACEMENT
from geometry.spec import RobotSpec, default_spec
from mjcf_builder import names

ROBOT_NAME = "dogger"
URDF_FILE = "dogger.urdf"
MESH_DIR = "meshes"
MESH_SCALE = 1e-3  # the STLs are in mm, as geometry writes them

# Passive hinge of a leg = a * knee_motor + b * hip_pitch (same leg), radians.
DEPENDENT: dict[str, tuple[float, float]] = {
    "knee": (1.0, -1.0),  # shank turns with the knee motor, relative to the thigh
    "ankle": (-1.0, 1.0),  # foot parallel to the thigh (pantograph), relative to the shank
    "parallel_bar": (1.0, -1.0),  # bar parallel to the shank, relative to the thigh
    "knee_rod": (-1.0, 1.0),  # rod parallel to the thigh, relative to the crank
}
MASTERS = ("hip_pitch", "knee_motor")  # the order of the two coaxial parts, parent side first
# MuJoCo reads this extension (other URDF readers ignore it): keep the root link (it has no joint),
# keep the visuals, and give the massless frame links MuJoCo's minimum mass and inertia.
MUJOCO_COMPILER = {"fusestatic": "false", "discardvisual": "false",
                   "boundmass": "1e-10", "boundinertia": "1e-14"}
# The massless frame links of the mimic variant carry this tiny inertial (10 mg; 0.16 g in all, 0.003 % of
# the robot): Gazebo's URDF reader drops a link without one, and its child joints with it.
FRAME_MASS = 1e-5  # kg
FRAME_INERTIA = 1e-9  # kg m², each principal moment
# "mimic": the passive hinges follow the motors through <mimic> joints (one tree, the 12 motor joints
# drive it); "open-loop": the MJCF's spanning tree with every hinge a plain joint and the loop cuts
# listed in the README (pinocchio, which refuses these mimics, loads it; close the loops yourself).
VARIANTS = ("mimic", "open-loop")
PACKAGE_NAME = re.compile(r"[a-z][a-z0-9_]*")  # a ROS package name (REP 144)
LINK_RGBA = (0.9, 0.55, 0.2, 1.0)
DRIVE_RGBA = (0.75, 0.75, 0.78, 1.0)


def link_name(body: str) -> str:
    """The URDF link of an MJCF body: the same name (the default name map of inertia-check)."""
    return body


def mimic_joint_name(leg: str, passive: str, master: str) -> str:
    """`FL_knee__hip_pitch`: the part of passive hinge FL_knee that follows FL_hip_pitch."""
    return f"{names.joint(leg, passive)}__{master}"


def frame_link_name(leg: str, passive: str) -> str:
    """The massless link between the two coaxial parts of a passive hinge."""
    return f"{names.joint(leg, passive)}_frame"


def dependent_value(passive: str, hip_pitch, knee_motor):
    a, b = DEPENDENT[passive]
    return a * np.asarray(knee_motor) + b * np.asarray(hip_pitch)


def check_dependent_joints(model) -> float:
    """Largest error of `DEPENDENT` on the MJCF home keyframe; raises if it is not exact."""
    key = model.key(names.HOME_KEY).id
    q = lambda j: model.key_qpos[key, model.jnt_qposadr[model.joint(j).id]]  # noqa: E731
    worst = 0.0
    for leg in names.LEGS:
        th1, th2 = q(names.joint(leg, "hip_pitch")), q(names.joint(leg, "knee_motor"))
        for passive in DEPENDENT:
            err = abs(q(names.joint(leg, passive)) - dependent_value(passive, th1, th2))
            worst = max(worst, float(err))
    if worst > 1e-9:
        raise RuntimeError(f"the mimic relations do not reproduce the MJCF home pose (error {worst:.3g} rad)")
    return worst


# ----- numbers and small elements ------------------------------------------------------------------

def _num(x: float) -> str:
    x = float(x)
    return "0" if x == 0 else repr(x)


def _vec(values, snap: float = 0.0) -> str:
    """Space-separated exact floats; entries below `snap` in magnitude (rounding noise) become 0."""
    return " ".join(_num(0.0 if abs(v) < snap else v) for v in np.asarray(values, dtype=np.float64))


def quat_to_matrix(q) -> np.ndarray:
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def rpy_from_matrix(r: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll)) of a rotation matrix."""
    pitch = np.arcsin(np.clip(-r[2, 0], -1.0, 1.0))
    if abs(r[2, 0]) < 1 - 1e-12:
        roll, yaw = np.arctan2(r[2, 1], r[2, 2]), np.arctan2(r[1, 0], r[0, 0])
    else:  # gimbal lock: put all of it in yaw
        roll, yaw = 0.0, np.arctan2(-r[0, 1], r[1, 1])
    return np.array([roll, pitch, yaw])


def _origin(parent: ET.Element, xyz, rot: np.ndarray | None = None) -> None:
    rpy = np.zeros(3) if rot is None else rpy_from_matrix(rot)
    ET.SubElement(parent, "origin", xyz=_vec(xyz, 1e-12), rpy=_vec(rpy, 1e-12))


def inertia_tensor(model, body: int) -> np.ndarray:
    """The body's inertia about its CoM in body axes: body_inertia rotated by body_iquat."""
    r = quat_to_matrix(model.body_iquat[body])
    return r @ np.diag(model.body_inertia[body]) @ r.T


def _inertial(link: ET.Element, model, body: int) -> None:
    el = ET.SubElement(link, "inertial")
    _origin(el, model.body_ipos[body])
    ET.SubElement(el, "mass", value=_num(model.body_mass[body]))
    i = inertia_tensor(model, body)
    snap = 1e-12 * float(np.abs(i).max())
    comps = {"ixx": i[0, 0], "ixy": i[0, 1], "ixz": i[0, 2], "iyy": i[1, 1], "iyz": i[1, 2], "izz": i[2, 2]}
    ET.SubElement(el, "inertia", {k: _num(0.0 if abs(v) < snap else v) for k, v in comps.items()})


def _geometry(parent: ET.Element, model, g: int) -> None:
    import mujoco

    geo = ET.SubElement(parent, "geometry")
    t, size = int(model.geom_type[g]), model.geom_size[g]
    G = mujoco.mjtGeom
    if t == int(G.mjGEOM_SPHERE):
        ET.SubElement(geo, "sphere", radius=_num(size[0]))
    elif t == int(G.mjGEOM_BOX):
        ET.SubElement(geo, "box", size=_vec(2 * size))
    elif t in (int(G.mjGEOM_CYLINDER), int(G.mjGEOM_CAPSULE)):  # URDF has no capsule: its cylinder part
        ET.SubElement(geo, "cylinder", radius=_num(size[0]), length=_num(2 * size[1]))
    else:
        raise ValueError(f"geom {model.geom(g).name!r}: type {t} has no URDF equivalent")


def _primitive(link: ET.Element, model, g: int, tag: str, material: str | None = None) -> None:
    name = model.geom(g).name or f"{link.get('name')}_{tag}_{g}"
    # a geom that is both writes two elements: the collision one named apart (pinocchio warns on twins)
    el = ET.SubElement(link, tag, name=f"{name}_collision" if tag == "collision" and model.geom(g).name else name)
    _origin(el, model.geom_pos[g], quat_to_matrix(model.geom_quat[g]))
    _geometry(el, model, g)
    if material:
        ET.SubElement(el, "material", name=material)


def _mesh_visual(link: ET.Element, leg: str, part: str, file: str, frames) -> None:
    at = PLACEMENT.get(part, (None, None))[1]
    pos = np.zeros(3) if at is None else np.asarray(frames[KINDS[part].body][at], dtype=np.float64)
    el = ET.SubElement(link, "visual", name=f"{leg}_{part}_mesh")
    _origin(el, pos)
    geo = ET.SubElement(el, "geometry")
    ET.SubElement(geo, "mesh", filename=file, scale=_vec([MESH_SCALE] * 3))
    ET.SubElement(el, "material", name="printed" if part in ("thigh", "shank", "foot") else "drive")


def _joint(robot: ET.Element, name: str, jtype: str, parent: str, child: str, xyz, rot, axis,
           limit: dict[str, float], damping: float, friction: float,
           mimic: tuple[str, float] | None = None) -> ET.Element:
    j = ET.SubElement(robot, "joint", name=name, type=jtype)
    ET.SubElement(j, "parent", link=parent)
    ET.SubElement(j, "child", link=child)
    _origin(j, xyz, rot)
    ET.SubElement(j, "axis", xyz=_vec(axis))
    ET.SubElement(j, "limit", {k: _num(v) for k, v in limit.items()})
    ET.SubElement(j, "dynamics", damping=_num(damping), friction=_num(friction))
    if mimic is not None:
        ET.SubElement(j, "mimic", joint=mimic[0], multiplier=_num(mimic[1]), offset="0")
    return j


# ----- the robot ----------------------------------------------------------------------------------

def _motor(joint_name: str) -> bool:
    leg, _, rest = joint_name.partition("_")
    return leg in names.LEGS and rest in names.MOTOR_JOINTS


def _passive_of(joint_name: str) -> tuple[str, str] | None:
    leg, _, rest = joint_name.partition("_")
    return (leg, rest) if leg in names.LEGS and rest in DEPENDENT else None


def robot_element(design: Design, model, meshes: dict[str, str] | None,
                  spec: RobotSpec | None = None, variant: str = "mimic") -> ET.Element:
    """The <robot> element of `design` from its compiled MJCF `model` (robot only, no scene).

    meshes: part name -> mesh file name relative to the URDF (None: the MJCF's primitive visuals).
    variant: one of VARIANTS.
    """
    if variant not in VARIANTS:
        raise ValueError(f"variant = {variant!r}; allowed: {', '.join(VARIANTS)}")
    import mujoco

    from geometry.kinematics import LegLengths, frame_points

    spec = spec or design.robot_spec()
    check_dependent_joints(model)
    frames = frame_points(LegLengths.of(design, spec), spec)
    effort, velocity = float(spec.actuator["peak_torque"]), float(spec.actuator["max_velocity"])
    robot = ET.Element("robot", name=ROBOT_NAME)
    ext = ET.SubElement(robot, "mujoco")
    ET.SubElement(ext, "compiler", MUJOCO_COMPILER)
    for name, rgba in (("printed", LINK_RGBA), ("drive", DRIVE_RGBA), ("body", (0.2, 0.25, 0.3, 1.0)),
                       ("motor", (0.15, 0.15, 0.15, 1.0))):
        ET.SubElement(ET.SubElement(robot, "material", name=name), "color", rgba=_vec(rgba))
    mesh_parts: dict[str, list[str]] = {}
    for part in meshes or {}:
        mesh_parts.setdefault(KINDS[part].body, []).append(part)

    for b in range(1, model.nbody):
        body = model.body(b).name
        link = ET.SubElement(robot, "link", name=link_name(body))
        _inertial(link, model, b)
        leg, _, part = body.partition("_")
        for g in range(model.geom_bodyid.size):
            if model.geom_bodyid[g] != b:
                continue
            collides = model.geom_contype[g] or model.geom_conaffinity[g]
            if collides:  # torso box, hip housings, link capsules and foot spheres, as in the MJCF
                _primitive(link, model, g, "collision")
            if int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_SPHERE):
                continue  # the foot contact spheres: collision only (hidden group in the MJCF)
            if int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_CAPSULE):
                if not meshes:
                    _primitive(link, model, g, "visual", "printed")
            else:
                _primitive(link, model, g, "visual", "body" if body == names.TORSO else "motor")
        for p in mesh_parts.get(part, []) if leg in names.LEGS else []:
            _mesh_visual(link, leg, p, meshes[p], frames)

    for b in range(1, model.nbody):
        parent = model.body_parentid[b]
        if parent == 0:  # the torso: a free-floating root link
            continue
        hinge = int(mujoco.mjtJoint.mjJNT_HINGE)
        if model.body_jntnum[b] != 1 or int(model.jnt_type[model.body_jntadr[b]]) != hinge:
            raise ValueError(f"body {model.body(b).name!r}: expected one hinge joint")
        j = model.body_jntadr[b]
        dof = model.jnt_dofadr[j]
        jname = model.joint(j).name
        # URDF joint zero = MJCF q = 0 (straight leg): undo the hinge's ref, by which the MJCF body is
        # written turned so that its qpos0 is the standing pose.
        unturn = np.zeros(4)
        mujoco.mju_axisAngle2Quat(unturn, model.jnt_axis[j], -float(model.qpos0[model.jnt_qposadr[j]]))
        frame = np.zeros(4)
        mujoco.mju_mulQuat(frame, model.body_quat[b], unturn)
        args = dict(xyz=model.body_pos[b], rot=quat_to_matrix(frame), axis=model.jnt_axis[j],
                    damping=float(model.dof_damping[dof]), friction=float(model.dof_frictionloss[dof]))
        parent_link, child_link = link_name(model.body(parent).name), link_name(model.body(b).name)
        passive = _passive_of(jname)
        if passive is None:
            if not model.jnt_limited[j]:
                raise ValueError(f"joint {jname!r}: an actuated joint without a range")
            lo, hi = model.jnt_range[j]
            _joint(robot, jname, "revolute", parent_link, child_link,
                   limit={"lower": lo, "upper": hi, "effort": effort, "velocity": velocity}, **args)
            continue
        if variant == "open-loop":  # a plain hinge, its range where the MJCF has one (knee, knee_rod)
            limit = {"effort": 0.0, "velocity": velocity}
            if model.jnt_limited[j]:
                limit |= dict(zip(("lower", "upper"), model.jnt_range[j]))
            _joint(robot, jname, "revolute" if model.jnt_limited[j] else "continuous", parent_link, child_link,
                   limit=limit, **args)
            continue
        leg, name = passive
        frame = frame_link_name(leg, name)
        frame_link = ET.SubElement(robot, "link", name=frame)  # it only carries the coaxial split
        inertial = ET.SubElement(frame_link, "inertial")
        _origin(inertial, np.zeros(3))
        ET.SubElement(inertial, "mass", value=_num(FRAME_MASS))
        ET.SubElement(inertial, "inertia", {k: _num(FRAME_INERTIA if k in ("ixx", "iyy", "izz") else 0.0)
                                            for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")})
        coef = dict(zip(("knee_motor", "hip_pitch"), DEPENDENT[name]))
        first, second = MASTERS
        limit = {"effort": effort, "velocity": velocity}
        _joint(robot, mimic_joint_name(leg, name, first), "continuous", parent_link, frame,
               limit=limit, **{**args, "damping": 0.0, "friction": 0.0},
               mimic=(names.joint(leg, first), coef[first]))
        _joint(robot, mimic_joint_name(leg, name, second), "continuous", frame, child_link,
               limit=limit, **{**args, "xyz": np.zeros(3), "rot": None},
               mimic=(names.joint(leg, second), coef[second]))
    ET.indent(robot, space="  ")
    return robot


# ----- the folder ---------------------------------------------------------------------------------

def _write_meshes(design: Design, folder: Path) -> dict[str, str]:
    from mjcf_builder.inertia_check import cad_meshes

    folder.mkdir()
    files = {}
    for name, (solid, _core) in cad_meshes(design).items():
        solid.export(folder / f"{name}.stl")
        files[name] = f"{MESH_DIR}/{name}.stl"
    return files


def write_urdf_dir(design: Design, out: Path, *, force: bool = False, meshes: bool = True,
                   weighed: Path | None = None, package: str | None = None, variant: str = "mimic") -> dict:
    """Write dogger.urdf, meshes/ and README.md into `out` (temp dir, renamed when complete).
    `weighed`: the printed parts' scale masses (CSV), as `write_model_dir`; `package`: write the mesh
    paths as package://<package>/meshes/...; `variant`: one of VARIANTS."""
    import mujoco

    from mjcf_builder.build import build
    from mjcf_builder.inertia_check import printed_parts
    from printable.staging import check_output_dir, staged_dir

    out = Path(out)
    if variant not in VARIANTS:
        raise ValueError(f"--variant {variant!r}: allowed: {', '.join(VARIANTS)}")
    if package is not None and not PACKAGE_NAME.fullmatch(package):
        raise ValueError(f"--package {package!r}: a ROS package name is lower case letters, digits and _, "
                         "starting with a letter")
    printed = printed_parts(design, weighed) if weighed is not None else None  # refuse before writing
    check_output_dir(out, force)
    with staged_dir(out) as tmp:
        mesh_files = _write_meshes(design, tmp / MESH_DIR) if meshes else None
        model = build(design, weighed_kg=printed.kg if printed else None).compile()
        root = robot_element(design, model, mesh_files, variant=variant)
        ET.ElementTree(root).write(tmp / URDF_FILE, encoding="utf-8", xml_declaration=True)
        summary = _summary(design, model, root, tmp / URDF_FILE) | {
            "weighed": printed.to_dict() if printed else None, "variant": variant, "package": package}
        loaded = mujoco.MjModel.from_xml_path(str(tmp / URDF_FILE))  # refuse a URDF MuJoCo cannot load
        frames = summary["frame_links"] * FRAME_MASS
        if abs(float(loaded.body_mass.sum()) - summary["total_mass_kg"] - frames) > 1e-6:
            raise RuntimeError("MuJoCo reads another total mass from the URDF than the MJCF has")
        if package is not None:  # checked with relative paths above; ROS resolves package:// itself
            text = (tmp / URDF_FILE).read_text()
            (tmp / URDF_FILE).write_text(text.replace(f'filename="{MESH_DIR}/', f'filename="package://{package}/{MESH_DIR}/'))
            summary["meshes"] = [f"package://{package}/{m}" for m in summary["meshes"]]
            (tmp / "package.xml").write_text(package_xml(package, design))
            (tmp / "CMakeLists.txt").write_text(cmake_lists(package, meshes))
        (tmp / "README.md").write_text(_readme(design, model, summary, printed))
    return summary | {"path": str(out / URDF_FILE)}


def package_xml(package: str, design: Design) -> str:
    """A ROS 2 package manifest (REP 149, format 3) for the folder: an ament_cmake package that only
    installs its URDF and meshes, so colcon finds it and package://<package>/ resolves to its share/."""
    return f"""<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>{package}</name>
  <version>0.1.0</version>
  <description>URDF and meshes of the Dogger quadruped, design {design.label()} (written by dogger urdf --package).</description>
  <maintainer email="maintainer@example.com">the builder of this robot (put your name and e-mail here)</maintainer>
  <license>Apache-2.0</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
"""


def cmake_lists(package: str, meshes: bool) -> str:
    install = "install(FILES dogger.urdf README.md DESTINATION share/${PROJECT_NAME})\n"
    if meshes:
        install += "install(DIRECTORY meshes DESTINATION share/${PROJECT_NAME})\n"
    return (f"cmake_minimum_required(VERSION 3.8)\nproject({package})\nfind_package(ament_cmake REQUIRED)\n"
            f"{install}ament_package()\n")


def _summary(design: Design, model, root: ET.Element, path: Path) -> dict:
    joints = root.findall("joint")
    mimic = [j.get("name") for j in joints if j.find("mimic") is not None]
    return {
        "design": design.as_dict(), "label": design.label(), "design_space": design.space.record(),
        "robot_spec_sha256": default_spec().sha256,
        "total_mass_kg": float(model.body_mass.sum()),
        "body_mass_kg": {model.body(b).name: float(model.body_mass[b]) for b in range(1, model.nbody)},
        "links": len(root.findall("link")), "frame_links": len(mimic) // 2, "joints": len(joints),
        "actuated_joints": [j.get("name") for j in joints if _motor(j.get("name"))], "mimic_joints": mimic,
        "passive_joints": [j.get("name") for j in joints if j.find("mimic") is None and not _motor(j.get("name"))],
        "meshes": sorted({m.get("filename") for m in root.iter("mesh")}), "file": path.name,
    }


def _loading(s: dict) -> str:
    """The README's "Loading it" section, true for the folder as written (relative mesh paths, or a ROS
    package with package:// paths)."""
    common = f"""- Gazebo drops a link without an inertial (and the joints below it): the mimic variant's frame links
  carry 10 mg each ({FRAME_INERTIA:g} kg·m²), 0.16 g in all, which is not in the MJCF.
- pinocchio refuses this file's mimic form (a continuous joint mimicking a revolute one, and mimics
  across branches); `--variant open-loop` writes the MJCF's spanning tree with plain joints, which it
  loads: close the loops at the cut points above with its constraint models."""
    if s["package"] is None:
        return f"""- yourdfpy: `yourdfpy.URDF.load("{s['file']}")` (mesh paths are relative to this folder).
- ROS: `dogger urdf --package NAME` writes this folder as a ROS 2 package (package.xml, CMakeLists.txt,
  mesh paths package://NAME/meshes/...).
- MuJoCo: `mujoco.MjModel.from_xml_path("{s['file']}")` reads the `<mujoco>` extension at the top
  (keep the root link and the visuals, minimum mass of the frame links) and turns each `<mimic>` into a joint
  equality; its torso is fixed to the world. Simulate `dogger.xml` from `dogger mjcf` instead: it has
  the loops, spring and actuators.
{common}"""
    p = s["package"]
    return f"""This folder is the ROS 2 package `{p}` (`package.xml`, format 3; `CMakeLists.txt`, ament_cmake):
it installs `{s['file']}`, this README and `meshes/` to `share/{p}/`, where the URDF's mesh paths
`package://{p}/meshes/...` point.

- ROS 2: put the folder in a workspace's `src/` and build it: `colcon build --packages-select {p}`,
  then `source install/setup.bash`; `ros2 pkg prefix {p}` finds it, and e.g.
  `ros2 run robot_state_publisher robot_state_publisher --ros-args -p robot_description:="$(cat
  $(ros2 pkg prefix {p})/share/{p}/{s['file']})"` publishes it (give the 12 motor joints' states).
  Edit `package.xml`'s maintainer before you publish the package.
- yourdfpy: `yourdfpy.URDF.load("{s['file']}")` finds the meshes (its default file-name handler
  tries `package://` paths against the folders above the file).
- MuJoCo does not load this file: it cannot resolve `package://` mesh paths. Write the folder without
  `--package` for MuJoCo (relative mesh paths), or simulate `dogger.xml` from `dogger mjcf`, which has
  the loops, spring and actuators.
{common}"""


def _readme(design: Design, model, s: dict, printed=None) -> str:
    weighed = "" if printed is None else f"""
## Printed parts as weighed

Built from the scale masses in `{printed.source}` (`--weighed`): each listed part has its weighed mass,
its inertia scaled by the same ratio and its centre of mass kept; unlisted parts keep the nominal mass.

{printed.markdown()}
"""
    rows = "\n".join(f"| {name} | {mass * 1e3:.1f} |" for name, mass in s["body_mass_kg"].items())
    rel = "\n".join(
        f"| `<leg>_{p}` | {a:+g}·knee_motor {b:+g}·hip_pitch | `<leg>_{p}__hip_pitch` ({b:+g}) "
        f"→ `<leg>_{p}_frame` → `<leg>_{p}__knee_motor` ({a:+g}) |" for p, (a, b) in DEPENDENT.items())
    loops = []
    for e in range(model.neq):
        b1, b2 = model.body(model.eq_obj1id[e]).name, model.body(model.eq_obj2id[e]).name
        a1, a2 = (np.asarray(model.eq_data[e, k:k + 3]) * 1e3 for k in (0, 3))
        loops.append(f"| {model.equality(e).name} | {b1} ({', '.join(f'{v:.1f}' for v in a1)}) | "
                     f"{b2} ({', '.join(f'{v:.1f}' for v in a2)}) |")
    lo, hi = default_spec().joint_ranges["knee_flexion"]
    armature = model.dof_armature[model.jnt_dofadr[model.joint(names.joint("FL", "hip_pitch")).id]]
    if s["variant"] == "mimic":
        variant_text = f"""A URDF `<mimic>` follows one joint, so each passive hinge is split into two coaxial continuous joints
through a frame link; their sum is the MJCF hinge. With these relations the cut points above
coincide for every motor angle. Give a URDF tool (`joint_state_publisher`, `robot_state_publisher`,
MoveIt, yourdfpy) the 12 motor angles and it poses every link as MuJoCo does. The knee flexion limit
{lo:g} ≤ hip_pitch − knee_motor ≤ {hi:g} rad (the MJCF range of `<leg>_knee`) lies between two motors
and cannot be written on one joint of this variant: keep it in the controller, or use the open-loop
variant, whose `<leg>_knee` and `<leg>_knee_rod` carry it."""
    else:
        variant_text = f"""This is the open-loop variant: the MJCF's tree with every hinge a plain joint (no `<mimic>`, no
frame links). The 12 motor joints are as above; the 16 passive hinges are joints of their own
(effort 0), `<leg>_knee` revolute in [{-hi:g}, {-lo:g}] rad and `<leg>_knee_rod` in [{lo:g}, {hi:g}] rad
(the knee flexion stop), the others continuous. A tool that poses it from the 12 motor angles alone
leaves the loops open: set each passive hinge to the value in the table above, or close the loops at
the cut points (pinocchio: a 3-D contact constraint per cut)."""
    return f"""# Dogger, design {s['label']}: URDF

Generated by `dogger urdf` from the design `{json.dumps(s['design'])}` and robot spec
`{s['robot_spec_sha256'][:16]}`: the same robot as `dogger mjcf` writes, for ROS and simulators that
read URDF. Total mass {s['total_mass_kg']:.4f} kg.

- Links are the MJCF bodies, with the same names, frames (origin on the joint axis, x forward, z up in
  the straight-leg pose) and inertials (`<inertial>` origin = CoM, the full inertia tensor about the
  CoM in link axes). The root link `torso` floats (no joint to a world link).
- The 12 motor joints (`<leg>_hip_abduction`, `<leg>_hip_pitch`, `<leg>_knee_motor`) are revolute with
  the MJCF ranges, effort 12 N·m and velocity 30 rad/s (CyberGear), damping and friction as in the MJCF.
- Visuals: `meshes/*.stl` (mm, scale 0.001) of the printed parts; the torso box and hip motor
  cylinders. Collision, as in the MJCF: the torso box, the four hip housings, the link capsules
  (URDF has no capsule: their cylinder part) and the four foot contact spheres (r = 20 mm).
- Variant `{s['variant']}` (`dogger urdf --variant mimic|open-loop`); mesh paths
  {'`package://' + s['package'] + '/meshes/...` (`--package`)' if s['package'] else 'relative to this folder (`--package NAME` writes package://NAME/meshes/...)'}.

## Closed loops

Each leg has two loops that MuJoCo closes with `<connect>` equalities; URDF is a tree, so the URDF cuts
each loop at that connect (the points below, mm in link frames) and keeps them closed kinematically:

| loop | point on | coincides with |
|---|---|---|
{chr(10).join(loops)}

In the leg plane every body turns either with the thigh (hip_pitch θ1: thigh, foot, knee_rod) or with
the shank (knee_motor θ2: shank, parallel_bar, knee_crank): the pantograph keeps the foot parallel to
the thigh, the knee-drive parallelogram makes the knee motor angle the shank angle. Each passive hinge
of the MJCF is therefore fixed by the two motors of its leg:

| MJCF hinge | value | URDF: two coaxial `<mimic>` joints (multiplier) |
|---|---|---|
{rel}

{variant_text}

## Not in the URDF (in `dogger.xml` only)

- the PEA knee spring of Eq. 1 (tendon `<leg>_knee_spring`) and the spring feed-forward;
- rotor armature ({armature:.3g} kg·m² on each motor joint) and the PD servo gains;
- the stiff contact and loop solver settings, sensors and the `home` keyframe.

## Loading it

{_loading(s)}
| link | mass (g) |
|---|---|
{rows}
{weighed}
License: Apache-2.0, as the Dogger toolkit.
"""
