"""`dogger urdf`: the URDF loads in yourdfpy and MuJoCo, carries the MJCF's inertials and joints, and its
mimic joints pose the closed chains exactly as the MJCF (home keyframe, loops closed at any motor angle)."""

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
import yourdfpy
from typer.testing import CliRunner

from codesign.cli import app
from geometry import Design
from mjcf_builder import names
from mjcf_builder.build import build
from mjcf_builder.urdf import (
    DEPENDENT, FRAME_INERTIA, FRAME_MASS, URDF_FILE, check_dependent_joints, dependent_value, frame_link_name, inertia_tensor,
    mimic_joint_name, write_urdf_dir,
)

D1STAR = Design.named("d1star")
runner = CliRunner()
# yourdfpy's scene building calls a trimesh API that trimesh deprecates; not ours to fix.
pytestmark = pytest.mark.filterwarnings("ignore:.*Scene.dump.*:DeprecationWarning")


def has(output: str, text: str) -> bool:
    """`text` in `output` ignoring whitespace (rich wraps long lines)."""
    return "".join(text.split()) in "".join(output.split())


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    out = tmp_path_factory.mktemp("urdf") / "d1star"
    summary = write_urdf_dir(D1STAR, out)
    return out, summary


@pytest.fixture(scope="module")
def mjcf():
    return build(D1STAR).compile()


@pytest.fixture(scope="module")
def robot(written):
    out, _ = written
    return yourdfpy.URDF.load(str(out / URDF_FILE), load_meshes=True, build_collision_scene_graph=True,
                              load_collision_meshes=True)


def rel(a, b) -> float:
    return float(np.abs(np.asarray(a) - np.asarray(b)).max() / max(np.abs(np.asarray(b)).max(), 1e-300))


def test_folder_has_urdf_meshes_and_readme(written):
    out, s = written
    assert (out / URDF_FILE).is_file() and (out / "README.md").is_file()
    meshes = sorted(p.name for p in (out / "meshes").iterdir())
    parts = ("thigh", "shank", "foot", "foot_pad", "parallel_bar", "knee_rod", "knee_crank", "spring_wheel",
             "wire_clamp")
    assert meshes == sorted(f"{k}.stl" for k in parts)
    assert s["meshes"] == [f"meshes/{m}" for m in meshes]
    assert len(s["actuated_joints"]) == 12 and len(s["mimic_joints"]) == 32
    readme = (out / "README.md").read_text()
    assert "<mimic>" in readme and "FL_knee_drive" in readme and "FL_pantograph" in readme
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".")]  # no temp dir left behind


def test_loads_in_yourdfpy_with_meshes(robot, written):
    assert robot.validate(), robot.errors
    assert sorted(robot.actuated_joint_names) == sorted(
        names.joint(leg, j) for leg in names.LEGS for j in names.MOTOR_JOINTS)
    assert robot.base_link == names.TORSO
    assert len(robot.scene.geometry) > 0  # the STL meshes were found and read
    contacts = [c for link in robot.link_map.values() for c in link.collisions]
    spheres = [c.geometry.sphere.radius for c in contacts if c.geometry.sphere is not None]
    boxes = [c.name for c in contacts if c.geometry.box is not None]
    cylinders = [c.name for c in contacts if c.geometry.cylinder is not None]
    # as the MJCF: 4 foot spheres, the torso box, 4 hip housings, 5 link capsules (as cylinders) per leg
    assert spheres == pytest.approx([0.02] * 4) and boxes == [f"{names.TORSO_GEOM}_collision"] and len(cylinders) == 4 + 20


def test_links_carry_the_mjcf_inertials(robot, mjcf):
    total = 0.0
    for b in range(1, mjcf.nbody):
        inertial = robot.link_map[mjcf.body(b).name].inertial
        r = inertial.origin[:3, :3]
        assert rel(inertial.mass, mjcf.body_mass[b]) < 1e-6
        assert np.abs(inertial.origin[:3, 3] - mjcf.body_ipos[b]).max() < 1e-9
        assert rel(r @ inertial.inertia @ r.T, inertia_tensor(mjcf, b)) < 1e-6
        total += inertial.mass
    assert abs(total - mjcf.body_mass.sum()) < 1e-6
    frames = [link for name, link in robot.link_map.items() if name.endswith("_frame")]
    assert len(frames) == 16 and all(link.inertial.mass == FRAME_MASS for link in frames)  # for Gazebo


def test_loads_in_mujoco_with_the_same_masses(written, mjcf):
    out, _ = written
    m = mujoco.MjModel.from_xml_path(str(out / URDF_FILE))
    assert abs(m.body_mass.sum() - 16 * FRAME_MASS - mjcf.body_mass.sum()) < 1e-6  # + the 16 frame links
    for b in range(1, mjcf.nbody):
        u = m.body(mjcf.body(b).name).id
        assert rel(m.body_mass[u], mjcf.body_mass[b]) < 1e-6
        assert np.abs(m.body_ipos[u] - mjcf.body_ipos[b]).max() < 1e-9
        assert rel(inertia_tensor(m, u), inertia_tensor(mjcf, b)) < 1e-6
    assert m.neq == 32  # MuJoCo 3.x+ turns each <mimic> into a joint equality


def test_motor_joints_have_the_mjcf_axes_limits_and_damping(robot, mjcf):
    for leg in names.LEGS:
        for j in names.MOTOR_JOINTS:
            name = names.joint(leg, j)
            uj, mj = robot.joint_map[name], mjcf.joint(name).id
            assert uj.type == "revolute" and uj.mimic is None
            assert np.allclose(uj.axis, mjcf.jnt_axis[mj])
            assert (uj.limit.lower, uj.limit.upper) == tuple(mjcf.jnt_range[mj])
            assert (uj.limit.effort, uj.limit.velocity) == (12.0, 30.0)
            # yourdfpy keeps <dynamics> attributes as text
            assert float(uj.dynamics.damping) == mjcf.dof_damping[mjcf.jnt_dofadr[mj]]
            assert float(uj.dynamics.friction) == mjcf.dof_frictionloss[mjcf.jnt_dofadr[mj]]
        for passive in DEPENDENT:
            mj = mjcf.joint(names.joint(leg, passive)).id
            for master in ("hip_pitch", "knee_motor"):
                uj = robot.joint_map[mimic_joint_name(leg, passive, master)]
                assert uj.mimic.joint == names.joint(leg, master) and uj.mimic.offset == 0
                assert np.allclose(uj.axis, mjcf.jnt_axis[mj])
            assert float(robot.joint_map[mimic_joint_name(leg, passive, "knee_motor")].dynamics.damping) == \
                mjcf.dof_damping[mjcf.jnt_dofadr[mj]]


def _mimic_sum(robot, leg: str, passive: str, cfg: dict[str, float]) -> float:
    total = 0.0
    for master in ("hip_pitch", "knee_motor"):
        mimic = robot.joint_map[mimic_joint_name(leg, passive, master)].mimic
        total += mimic.multiplier * cfg[mimic.joint] + mimic.offset
    return total


def _home(mjcf):
    d = mujoco.MjData(mjcf)
    mujoco.mj_resetDataKeyframe(mjcf, d, mjcf.key(names.HOME_KEY).id)
    d.qpos[:7] = [0, 0, 0, 1, 0, 0, 0]  # torso at the origin: world = torso frame
    mujoco.mj_kinematics(mjcf, d)
    return d


def test_mimic_joints_reproduce_the_mjcf_home_pose(robot, mjcf):
    d = _home(mjcf)
    q = lambda name: float(d.qpos[mjcf.jnt_qposadr[mjcf.joint(name).id]])  # noqa: E731
    cfg = {name: q(name) for name in robot.actuated_joint_names}
    for leg in names.LEGS:
        for passive in DEPENDENT:
            assert abs(_mimic_sum(robot, leg, passive, cfg) - q(names.joint(leg, passive))) < 1e-12
    robot.update_cfg(cfg)  # yourdfpy's own mimic handling poses every link as MuJoCo does
    for b in range(1, mjcf.nbody):
        t = robot.get_transform(mjcf.body(b).name, names.TORSO)
        assert np.abs(t[:3, 3] - d.xpos[b]).max() < 1e-12
        assert np.abs(t[:3, :3] - d.xmat[b].reshape(3, 3)).max() < 1e-12
    assert check_dependent_joints(mjcf) < 1e-12


def test_cut_loops_stay_closed_at_any_motor_angles(robot, mjcf):
    """The connects the URDF drops coincide under the mimic relations, away from home too."""
    rng = np.random.default_rng(0)
    for _ in range(5):
        cfg = {}
        for leg in names.LEGS:
            th1 = rng.uniform(-0.4, 1.5)
            cfg |= {names.joint(leg, "hip_abduction"): rng.uniform(-0.5, 0.5),
                    names.joint(leg, "hip_pitch"): th1,
                    names.joint(leg, "knee_motor"): th1 - rng.uniform(0.5, 2.4)}
        robot.update_cfg(cfg)
        for e in range(mjcf.neq):
            b1, b2 = (mjcf.body(i).name for i in (mjcf.eq_obj1id[e], mjcf.eq_obj2id[e]))
            p = [robot.get_transform(b, names.TORSO) @ np.append(mjcf.eq_data[e, k:k + 3], 1.0)
                 for b, k in ((b1, 0), (b2, 3))]
            assert np.linalg.norm(p[0][:3] - p[1][:3]) < 1e-12, mjcf.equality(e).name


@pytest.mark.parametrize("name", ["d1n", "d2n", "d2star"])
def test_relations_hold_for_other_designs(name):
    m = build(Design.named(name)).compile()
    assert check_dependent_joints(m) < 1e-12
    key = m.key(names.HOME_KEY).id
    q = lambda j: m.key_qpos[key, m.jnt_qposadr[m.joint(j).id]]  # noqa: E731
    assert dependent_value("knee", q("RR_hip_pitch"), q("RR_knee_motor")) == pytest.approx(q("RR_knee"))


def test_xml_is_plain_urdf_with_a_mujoco_extension(written):
    out, _ = written
    root = ET.parse(out / URDF_FILE).getroot()
    assert root.tag == "robot" and root.find("mujoco/compiler") is not None
    assert {j.get("type") for j in root.findall("joint")} == {"revolute", "continuous"}
    frame = root.find(f"link[@name='{frame_link_name('FL', 'knee')}']")
    # Gazebo drops a link without an inertial, and its child joints with it
    assert float(frame.find("inertial/mass").get("value")) == FRAME_MASS
    assert float(frame.find("inertial/inertia").get("izz")) == FRAME_INERTIA
    assert all(link.find("inertial/mass") is not None for link in root.findall("link"))


@pytest.fixture(scope="module")
def open_loop(tmp_path_factory):
    out = tmp_path_factory.mktemp("urdf_open") / "d1star"
    result = runner.invoke(app, ["urdf", "--design", "d1star", "--out", str(out), "--variant", "open-loop",
                                 "--package", "dogger_description"])
    assert result.exit_code == 0, result.output
    return out


def test_open_loop_variant_is_the_mjcf_tree_with_the_knee_stops(open_loop, mjcf):
    root = ET.parse(open_loop / URDF_FILE).getroot()
    assert root.find(".//mimic") is None and len(root.findall("link")) == mjcf.nbody - 1
    meshes = [m.get("filename") for m in root.iter("mesh")]
    assert meshes and all(f.startswith("package://dogger_description/meshes/") for f in meshes)
    robot = yourdfpy.URDF.load(str(open_loop / URDF_FILE), build_scene_graph=True, load_meshes=False)
    lo, hi = 0.45, 2.55
    for leg in names.LEGS:
        knee, rod = robot.joint_map[names.joint(leg, "knee")], robot.joint_map[names.joint(leg, "knee_rod")]
        assert knee.type == rod.type == "revolute"
        assert (knee.limit.lower, knee.limit.upper) == pytest.approx((-hi, -lo))
        assert (rod.limit.lower, rod.limit.upper) == pytest.approx((lo, hi))
        assert robot.joint_map[names.joint(leg, "ankle")].type == "continuous"
    d = _home(mjcf)  # every joint at the MJCF's home value poses every link as MuJoCo does
    robot.update_cfg({j: float(d.qpos[mjcf.jnt_qposadr[mjcf.joint(j).id]]) for j in robot.actuated_joint_names})
    for b in range(1, mjcf.nbody):
        t = robot.get_transform(mjcf.body(b).name, names.TORSO)
        assert np.abs(t[:3, 3] - d.xpos[b]).max() < 1e-12
    readme = (open_loop / "README.md").read_text()
    assert "open-loop variant" in readme and "package://dogger_description/meshes/" in readme


def test_cli_writes_and_refuses(tmp_path):
    out = tmp_path / "u"
    result = runner.invoke(app, ["urdf", "--design", "d1n", "--out", str(out), "--no-meshes"])
    assert result.exit_code == 0, result.output
    assert has(result.output, "12 motor joints") and (out / URDF_FILE).is_file()
    again = runner.invoke(app, ["urdf", "--design", "d1n", "--out", str(out), "--no-meshes"])
    assert again.exit_code == 2 and has(again.output, "is not empty; pass --force")
    forced = runner.invoke(app, ["urdf", "--design", "d2n", "--out", str(out), "--no-meshes", "--force"])
    assert forced.exit_code == 0, forced.output
    assert yourdfpy.URDF.load(str(out / URDF_FILE), load_meshes=False).validate()
    bad = runner.invoke(app, ["urdf", "--design", "1,1,1.4,0,0", "--out", str(tmp_path / "v")])
    assert bad.exit_code == 2 and has(bad.output, "foot_scale (λ3) = 1.4 is out of range")
    assert not (tmp_path / "v").exists()
    for opt, value, message in (("--variant", "closed", "--variant 'closed': allowed: mimic, open-loop"),
                                ("--package", "Dogger-Desc", "--package 'Dogger-Desc': a ROS package name")):
        refused = runner.invoke(app, ["urdf", "--design", "d1n", "--out", str(tmp_path / "p"), opt, value])
        assert refused.exit_code == 2 and has(refused.output, message) and not (tmp_path / "p").exists()
    nan = runner.invoke(app, ["urdf", "--design", "1,1,nan,0,0", "--out", str(tmp_path / "w")])
    assert nan.exit_code == 2 and has(nan.output, "is not finite")
