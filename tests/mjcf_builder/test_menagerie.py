"""Menagerie-style checks of the model folders `dogger mjcf` writes, loaded from their files (C MuJoCo):
they load without warnings, stand from `home` with its own controls, open in a valid pose, keep the knee
in its range under the motors' peak torque and lie on the floor when they fall."""

import mujoco
import numpy as np
import pytest

from geometry import Design, default_spec
from geometry.design import BOX_HIGH, BOX_LOW
from mjcf_builder import names
from mjcf_builder.build import FOOT_SINK_MM
from mjcf_builder.loops import loop_gaps
from mjcf_builder.params import model_params
from mjcf_builder.writer import write_model_dir

SPEC = default_spec()
_rng = np.random.default_rng(20)
DESIGNS = [Design.named(n) for n in ("d1n", "d2n", "d1star", "d2star")] + [
    Design.from_box(_rng.uniform(BOX_LOW, BOX_HIGH)) for _ in range(2)]
LO, HI = SPEC.joint_ranges["knee_flexion"]


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    root = tmp_path_factory.mktemp("menagerie")
    return [(d, write_model_dir(d, root / f"m{i}", meshes=False) and root / f"m{i}") for i, d in enumerate(DESIGNS)]


def foot_bottoms(m, d) -> np.ndarray:
    return np.array([d.geom_xpos[m.geom(names.foot_geom(leg)).id][2] for leg in names.LEGS]) - SPEC.foot_radius


def q(m, d, joint: str) -> float:
    return float(d.qpos[m.jnt_qposadr[m.joint(joint).id]])


def test_every_written_file_loads_and_steps_without_warnings(folders):
    for design, folder in folders:
        for name in ("scene.xml", "scene_payload.xml", "dogger.xml", "dogger_payload.xml"):
            m = mujoco.MjModel.from_xml_path(str(folder / name))
            d = mujoco.MjData(m)
            mujoco.mj_resetDataKeyframe(m, d, m.key(names.HOME_KEY).id)
            mujoco.mj_step(m, d, 50)
            assert all(w.number == 0 for w in d.warning), f"{design.label()} {name}"


def test_stands_from_home_with_the_keyframe_controls_alone(folders):
    """No controller: the keyframe's controls (static load + spring feed-forward) hold every design at its
    design height within 2 mm after 5 s, loops closed to 1 mm, feet sunk no deeper than documented."""
    for design, folder in folders:
        m = mujoco.MjModel.from_xml_path(str(folder / "scene.xml"))
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key(names.HOME_KEY).id)
        worst_gap = 0.0
        for i in range(int(5.0 / m.opt.timestep)):
            mujoco.mj_step(m, d)
            if i * m.opt.timestep > 1.0:
                worst_gap = max(worst_gap, loop_gaps(m, d).max())
        height = model_params(design.as_vector()[None]).home_height[0]
        assert abs(d.qpos[2] - height) <= 0.002, f"{design.label()}: {d.qpos[2] - height:+.4f} m"
        assert worst_gap <= 1e-3, f"{design.label()}: loop open by {worst_gap * 1e3:.2f} mm"
        sink = -foot_bottoms(m, d).min()
        assert 0 < sink <= FOOT_SINK_MM * 1e-3, f"{design.label()}: feet {sink * 1e3:.2f} mm in the floor"
        assert d.xmat[m.body(names.TORSO).id][8] > 0.999  # level
        for leg in names.LEGS:  # the design's posture, not one lifted by its spring
            assert abs(-q(m, d, names.joint(leg, "knee")) - SPEC.standing_knee_flexion) < 0.03


def test_default_configuration_is_the_standing_pose_at_rest(folders):
    """What `python -m mujoco.viewer` opens (qpos0): the home pose, feet on and not in the floor, every
    joint in its range, loops closed; with the home controls nothing moves."""
    for design, folder in folders:
        m = mujoco.MjModel.from_xml_path(str(folder / "scene.xml"))
        d = mujoco.MjData(m)
        mujoco.mj_forward(m, d)
        assert np.allclose(m.qpos0, m.key_qpos[m.key(names.HOME_KEY).id], atol=1e-12)
        # on the floor, not in it (to 1 µm: the XML writes numbers to ~1e-7 m)
        assert np.all(np.abs(foot_bottoms(m, d)) < 1e-6), design.label()
        for j in range(m.njnt):
            if m.jnt_limited[j]:
                lo, hi = m.jnt_range[j]
                assert lo < d.qpos[m.jnt_qposadr[j]] < hi, f"{design.label()}: {m.joint(j).name}"
        assert loop_gaps(m, d).max() < 1e-9
        d.ctrl[:] = m.key_ctrl[m.key(names.HOME_KEY).id]
        z0 = d.qpos[2]
        mujoco.mj_step(m, d, int(1.0 / m.opt.timestep))
        assert abs(d.qpos[2] - z0) < 0.002 and np.abs(d.qvel).max() < 0.05, design.label()


def _held_in_the_air(folder):
    spec = mujoco.MjSpec.from_file(str(folder / "dogger.xml"))
    spec.delete(spec.joint("root"))  # the torso held: all the motor torque goes into the legs
    return spec.compile()


@pytest.mark.parametrize("direction", [+1, -1])
def test_peak_torque_cannot_push_the_knee_past_its_stops(folders, direction):
    """Both motors of every leg at their 12 N·m peak, hip pitch and knee motor opposed, so 24 N·m of
    flexing (+1) or extending (-1) torque: the knee settles on its stop, and the knee hinge and the motor
    angles agree (the drive did not pass a dead point)."""
    for design, folder in folders:
        m = _held_in_the_air(folder)
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key(names.HOME_KEY).id)
        for leg in names.LEGS:
            d.ctrl[m.actuator(names.actuator(leg, "hip_pitch")).id] = direction * 20.0
            d.ctrl[m.actuator(names.actuator(leg, "knee_motor")).id] = -direction * 20.0
        flex = []
        for i in range(int(2.0 / m.opt.timestep)):
            mujoco.mj_step(m, d)
            if i * m.opt.timestep >= 1.0:
                for leg in names.LEGS:
                    hinge = -q(m, d, names.joint(leg, "knee"))
                    motors = q(m, d, names.joint(leg, "hip_pitch")) - q(m, d, names.joint(leg, "knee_motor"))
                    assert abs(hinge - motors) < 0.03, f"{design.label()} {leg}: {hinge:.3f} vs {motors:.3f}"
                    flex.append(hinge)
        assert np.abs(d.actuator_force).max() == pytest.approx(12.0)  # saturated: the peak torque
        stop = HI if direction > 0 else LO
        assert np.abs(np.array(flex) - stop).max() < 0.015, f"{design.label()}: {min(flex):.3f}..{max(flex):.3f}"


def test_a_fallen_robot_lies_on_the_floor(folders):
    for design, folder in folders[:2]:
        m = mujoco.MjModel.from_xml_path(str(folder / "scene.xml"))
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, m.key(names.HOME_KEY).id)
        d.qpos[2], d.qpos[3:7] = 0.4, [0.0, 1.0, 0.0, 0.0]  # upside down, 0.4 m up
        mujoco.mj_step(m, d, int(3.0 / m.opt.timestep))
        assert d.qpos[2] == pytest.approx(SPEC.torso_size[2] / 2, abs=0.005), design.label()  # on its back
