"""The MuJoCo plant behind the emulator, and `robot.sim.simulate` end to end."""

import numpy as np
import pytest

pytest.importorskip("mujoco")

from robot.bundle import load_bundle  # noqa: E402
from robot.commands import ScheduleSource  # noqa: E402
from robot.mujoco_plant import MujocoPlant  # noqa: E402
from robot.observation import ACTUATOR_NAMES, gravity_in_body  # noqa: E402
from robot.plant import JointTargets  # noqa: E402
from robot.sim import simulate  # noqa: E402
from robot.telemetry import MemorySink, Telemetry  # noqa: E402


def hold(kit, kp=20.0):
    t = JointTargets.zeros(12)
    t.position[:] = kit.standing
    t.kp[:], t.kd[:] = kp, 0.5
    return t


def test_plant_holds_the_standing_pose_upright(mjcf_dir, kit):
    plant = MujocoPlant(mjcf_dir / "scene.xml", ACTUATOR_NAMES)
    plant.apply(hold(kit))
    for _ in range(50):
        plant.step(0.02)
    st = plant.state()
    assert np.allclose(st.q, kit.standing, atol=0.05)
    quat, gyro = plant.imu()
    assert np.allclose(gravity_in_body(np, quat), [0, 0, -1], atol=0.02)
    assert np.linalg.norm(gyro) < 0.05
    m = plant.metrics()
    assert m.time_s == pytest.approx(1.0) and 0.17 < m.base_height_m < 0.21
    assert m.mech_energy_j > 0.0  # holding against gravity costs I²R
    assert np.all(np.abs(st.torque) <= 12.0)


def test_plant_applies_the_law_and_its_clip(mjcf_dir, kit):
    plant = MujocoPlant(mjcf_dir / "scene.xml", ACTUATOR_NAMES)
    t = hold(kit)
    t.position[1] += 3.0  # a huge error on one joint: the motor saturates at 12 N·m
    plant.apply(t)
    plant.step(0.002)
    assert plant.state().torque[1] == pytest.approx(12.0)
    q0 = plant.state().q[4]
    t = JointTargets.zeros(12)
    t.torque[4] = 0.5  # pure feed-forward: the joint accelerates in its direction
    plant.apply(t)
    plant.step(0.02)
    assert plant.state().q[4] > q0 and plant.state().torque[4] == pytest.approx(0.5)


def test_plant_refuses_unknown_actuators_and_missing_files(mjcf_dir, tmp_path):
    names = list(ACTUATOR_NAMES)
    names[5] = "FR_knee"
    with pytest.raises(ValueError, match="no actuator 'FR_knee'.*FL_hip_abduction"):
        MujocoPlant(mjcf_dir / "scene.xml", names)
    with pytest.raises(FileNotFoundError):
        MujocoPlant(tmp_path / "none.xml", ACTUATOR_NAMES)


def test_position_servo_actuators_are_driven_as_torque_motors(tmp_path, kit):
    xml = kit.quadruped_mjcf().replace('<motor name="FL_hip_pitch" joint="FL_hip_pitch_j" ctrlrange="-12 12"/>',
                                       '<position name="FL_hip_pitch" joint="FL_hip_pitch_j" kp="35" kv="1" forcerange="-12 12"/>')
    (tmp_path / "m.xml").write_text(xml)
    plant = MujocoPlant(tmp_path / "m.xml", ACTUATOR_NAMES)
    t = JointTargets.zeros(12)
    t.torque[1] = 0.3
    plant.apply(t)
    plant.step(0.002)
    assert plant.data.actuator_force[plant.actuators[1]] == pytest.approx(0.3)  # no servo term


def test_simulate_reports_energy_consistently(make_bundle, kit):
    b = load_bundle(make_bundle())
    sched = ScheduleSource.from_toml("[[schedule]]\nt = 0\nvx = 0.3\nvy = 0\nyaw = 0\n"
                                     "[[schedule]]\nt = 1.5\nvx = 0\nvy = 0\nyaw = 0\n", b.config.command_bounds)
    sink = MemorySink()
    r = simulate(b, sched, telemetry=Telemetry([sink], 25.0, 2.5))
    assert r.run.trips == [] and r.run.ticks == 75 and r.seconds == pytest.approx(1.5)
    assert r.base_height_m > 0.17  # still standing
    assert r.energy_model_wh == pytest.approx(r.mech_energy_wh + 16.2 * 1.5 / 3600)
    assert r.energy_wh == pytest.approx(r.energy_model_wh, rel=0.03)  # the emulated power board agrees
    assert r.cot_integral_j_per_m == pytest.approx(r.energy_model_wh * 3600 / r.distance_m)
    # the headline is the built-in tasks' accounting: Eq. 8, sampled once per control period
    sampled_j = (r.mech_energy_sampled_wh * 3600 + 16.2 * 1.5)
    assert r.energy_mode == "sampled" and r.cot_j_per_m == pytest.approx(sampled_j / r.distance_m)
    assert r.distance_mode == "floor" and r.distance_m <= r.path_distance_m
    assert 0 < r.run.loop_ms_p50 <= r.run.loop_ms_p99
    assert len(sink.samples) == 38 and sink.samples[-1]["state"] == "running"
    assert sink.samples[10]["cmd"] == [0.3, 0.0, 0.0] and sink.samples[10]["voltage"] == pytest.approx(24.0)
