"""`dogger mjcf|urdf|bundle --weighed parts.csv`: the model of the parts as printed, and what
`robot sim` (the MuJoCo plant on the bundle's model) does with the written model."""

import json
import sys
import types
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from codesign.cli import app
from geometry import Design, default_spec
from geometry.parts import batch_parts
from mjcf_builder import names
from mjcf_builder.build import build
from mjcf_builder.params import body_moments, weighed_parts
from mjcf_builder.urdf import FRAME_MASS
from mjcf_builder.writer import write_model_dir

D1STAR = Design.named("d1star")
runner = CliRunner()
SPEC = default_spec()


def nominal_g(part: str) -> float:
    return float(batch_parts(D1STAR.as_vector()[None]).mass[part][0]) * 1e3


@pytest.fixture(scope="module")
def csv(tmp_path_factory):
    path = tmp_path_factory.mktemp("scale") / "parts.csv"
    # four thighs weighed together, 6 % heavier than modelled; one foot 4 % lighter
    path.write_text(f"part,mass_g,count\nthigh,{4 * 1.06 * nominal_g('thigh'):.4f},4\n"
                    f"foot,{0.96 * nominal_g('foot'):.4f}\n")
    return path


def test_weighed_parts_keep_their_com_and_scale_their_inertia():
    bp = batch_parts(D1STAR.as_vector()[None])
    w = weighed_parts(bp, {"thigh": 1.06 * bp.mass["thigh"][0]})
    assert w.mass["thigh"][0] == pytest.approx(1.06 * bp.mass["thigh"][0], rel=1e-12)
    assert np.allclose(w.first["thigh"] / w.mass["thigh"][:, None], bp.first["thigh"] / bp.mass["thigh"][:, None])
    assert np.allclose(w.second["thigh"], 1.06 * bp.second["thigh"], rtol=1e-12)
    assert np.array_equal(w.mass["shank"], bp.mass["shank"])
    before, after = body_moments(bp)["FL_thigh"], body_moments(w)["FL_thigh"]
    assert after[0][0] - before[0][0] == pytest.approx(0.06 * bp.mass["thigh"][0], rel=1e-9)
    with pytest.raises(ValueError, match="'toe' is not a printed part"):
        weighed_parts(bp, {"toe": 0.01})


def test_mjcf_folder_is_the_robot_as_weighed(csv, tmp_path):
    nominal = build(D1STAR).compile()
    s = write_model_dir(D1STAR, tmp_path / "m", meshes=False, weighed=csv)
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "m" / "scene.xml"))
    dthigh, dfoot = 0.06 * nominal_g("thigh") * 1e-3, -0.04 * nominal_g("foot") * 1e-3
    for leg in names.LEGS:
        for part, delta in (("thigh", dthigh), ("foot", dfoot), ("shank", 0.0)):
            b = m.body(names.body(leg, part)).id
            assert m.body_mass[b] - nominal.body_mass[b] == pytest.approx(delta, abs=1e-7)  # the CSV holds 0.1 mg
    assert m.body_mass.sum() - nominal.body_mass.sum() == pytest.approx(4 * (dthigh + dfoot), abs=1e-6)
    assert s["weighed"]["parts"][0]["part"] == "thigh" and s["weighed"]["parts"][0]["ratio"] == pytest.approx(1.06)
    readme = (tmp_path / "m" / "README.md").read_text()
    assert "Printed parts as weighed" in readme and "| thigh | 4 |" in readme and "1.060" in readme


def test_urdf_and_bundle_take_the_same_csv(csv, tmp_path, monkeypatch):
    result = runner.invoke(app, ["urdf", "--design", "d1star", "--out", str(tmp_path / "u"), "--no-meshes",
                                 "--weighed", str(csv)])
    assert result.exit_code == 0, result.output
    root = ET.parse(tmp_path / "u" / "dogger.urdf").getroot()
    thigh = float(root.find("link[@name='RR_thigh']/inertial/mass").get("value"))
    m = mujoco.MjModel.from_xml_path(str(tmp_path / "u" / "dogger.urdf"))
    nominal = build(D1STAR).compile()
    assert thigh - nominal.body_mass[nominal.body("RR_thigh").id] == pytest.approx(
        0.06 * nominal_g("thigh") * 1e-3, abs=1e-7)
    assert m.body_mass.sum() - 16 * FRAME_MASS == pytest.approx(  # the URDF's mimic frame links weigh 10 mg each
        nominal.body_mass.sum() + 4 * (0.06 * nominal_g("thigh") - 0.04 * nominal_g("foot")) * 1e-3, abs=1e-6)
    assert "Printed parts as weighed" in (tmp_path / "u" / "README.md").read_text()

    # `dogger bundle`: the model and manifest are tested here, not the policy export (stand-ins for the
    # checkpoint reader keep jax out of this test)
    arrays = {"obs_mean": np.zeros(540), "obs_std": np.ones(540), "activation": "silu",
              "layers": [{"w": np.zeros((540, 24)), "b": np.zeros(24)}]}
    monkeypatch.setitem(sys.modules, "codesign.ppo.export", types.SimpleNamespace(policy_arrays=lambda _c: arrays))
    monkeypatch.setitem(sys.modules, "codesign.evaluation", types.SimpleNamespace(checkpoint_file=lambda p: p))
    bundle = tmp_path / "b"
    result = runner.invoke(app, ["bundle", "--policy", str(tmp_path), "--design", "d1star", "--out", str(bundle),
                                 "--no-meshes", "--weighed", str(csv)])
    assert result.exit_code == 0, result.output
    manifest = json.loads((bundle / "manifest.json").read_text())
    assert [p["part"] for p in manifest["weighed"]["parts"]] == ["thigh", "foot"]
    from robot.mujoco_plant import MujocoPlant
    from robot.observation import ACTUATOR_NAMES

    plant = MujocoPlant(bundle / "model" / "scene.xml", ACTUATOR_NAMES)  # what `robot sim` loads
    assert plant.model.body_mass.sum() == pytest.approx(m.body_mass.sum() - 16 * FRAME_MASS, abs=1e-6)


def test_a_bad_csv_is_refused_and_nothing_is_written(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("part,mass_g\ntoe,17\n")
    for cmd in (["mjcf"], ["urdf"]):
        out = tmp_path / f"out_{cmd[0]}"
        result = runner.invoke(app, [*cmd, "--design", "d1star", "--out", str(out), "--no-meshes", "--weighed", str(bad)])
        assert result.exit_code == 2, result.output
        assert "unknown part 'toe'" in " ".join(result.output.split())
        assert not out.exists()
    none = runner.invoke(app, ["mjcf", "--design", "d1n", "--out", str(tmp_path / "n"), "--no-meshes",
                               "--weighed", str(tmp_path / "spring.csv")])
    assert none.exit_code == 2 and not (tmp_path / "n").exists()


def test_robot_sim_plant_meets_the_knee_stop_and_the_floor(tmp_path):
    """The MuJoCo plant of `robot sim` on a written model: full torque into knee flexion on the floor
    leaves every knee on its stop; the torso rests on the floor, not under it."""
    from robot.mujoco_plant import MujocoPlant
    from robot.observation import ACTUATOR_NAMES
    from robot.plant import JointTargets

    write_model_dir(D1STAR, tmp_path / "m", meshes=False)
    plant = MujocoPlant(tmp_path / "m" / "scene.xml", ACTUATOR_NAMES)
    t = JointTargets.zeros(12)
    t.position[:] = np.tile([0.0, 3.0, -3.0], 4)  # far past the knee's flexion stop: torque saturates
    t.kp[:], t.kd[:] = 40.0, 1.0
    plant.apply(t)
    m, d = plant.model, plant.data
    flex = []
    for _ in range(100):
        plant.step(0.02)
        flex.append([-d.qpos[m.jnt_qposadr[m.joint(names.joint(leg, "knee")).id]] for leg in names.LEGS])
    flex = np.array(flex)
    assert np.abs(plant.state().torque).max() == pytest.approx(12.0)
    hi = SPEC.joint_ranges["knee_flexion"][1]
    assert np.abs(flex[50:] - hi).max() < 0.015, flex[50:].max()  # settled on the stop
    assert flex.max() < hi + 0.1, flex.max()  # the rush onto it overshoots one step's travel at most
    assert d.qpos[2] > 0.0  # crouched or fallen, the torso stays above the floor
