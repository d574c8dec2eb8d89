"""C MuJoCo physics of the built models: compile clean, stand, loops closed, spring = Eq. 1."""

import mujoco
import numpy as np
import pytest

from geometry import Design, default_spec
from mjcf_builder import names
from mjcf_builder.build import build, compile_model
from mjcf_builder.loops import loop_gaps
from mjcf_builder.params import model_params
from robot.spring import spring_feedforward, spring_torque

SPEC = default_spec()


def motor_qpos(m, d):
    return np.array([d.qpos[m.jnt_qposadr[m.actuator_trnid[i, 0]]] for i in range(m.nu)])


def stand(design: Design, seconds: float = 4.0):
    """Hold the home targets with the spring feed-forward, as the controller does."""
    m = compile_model(design)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(names.HOME_KEY).id)
    kp = m.actuator_gainprm[:, 0]
    standing = model_params(design.as_vector()[None]).standing_motor[0]
    # the keyframe's targets carry the feed-forward at the standing pose; the controller's follows q
    home = d.ctrl - spring_feedforward(np, standing, design.wheel_diameter_mm, design.spring_offset_mm) / kp
    worst_loop = 0.0
    for i in range(int(seconds / m.opt.timestep)):
        tau = spring_feedforward(np, motor_qpos(m, d), design.wheel_diameter_mm, design.spring_offset_mm)
        d.ctrl[:] = home + tau / kp
        mujoco.mj_step(m, d)
        if i * m.opt.timestep > 1.0:
            worst_loop = max(worst_loop, loop_gaps(m, d).max())
    return m, d, worst_loop


def test_compiles_without_warnings(test_designs):
    for design in test_designs:
        m = compile_model(design)
        d = mujoco.MjData(m)
        mujoco.mj_resetDataKeyframe(m, d, 0)
        mujoco.mj_step(m, d, 10)
        assert all(d.warning[i].number == 0 for i in range(len(d.warning))), design.label()
        assert m.nu == 12 and m.neq == 8 and m.ntendon == 4
        assert loop_gaps(m, d).max() < 1e-3


def test_every_design_stands_at_its_height_with_closed_loops(test_designs):
    for design in test_designs:
        m, d, worst_loop = stand(design)
        h = model_params(design.as_vector()[None]).home_height[0]
        assert abs(d.qpos[2] - h) < 0.002, f"{design.label()}: torso at {d.qpos[2]:.4f}, design height {h:.4f}"
        assert worst_loop < 1e-3, f"{design.label()}: loop open by {worst_loop * 1e3:.2f} mm"
        up = d.xmat[m.body(names.TORSO).id].reshape(3, 3)[:, 2]
        assert up[2] > 0.999  # level


@pytest.mark.parametrize("design", [Design.named("d2n"), Design.named("d1star"), Design(1.1, 0.8, 1.2, 50, 10)])
def test_spring_torque_is_eq_1_at_ten_knee_angles(design):
    m = compile_model(design, scene=False)
    d = mujoco.MjData(m)
    leg = "FL"
    knee_dof = m.jnt_dofadr[m.joint(names.joint(leg, "knee")).id]
    r, o = design.wheel_diameter_mm / 2000, design.spring_offset_mm / 1000
    for q in np.linspace(*SPEC.joint_ranges["knee_flexion"], 10):
        d.qpos[:] = m.qpos0
        d.qpos[m.jnt_qposadr[m.joint(names.joint(leg, "knee")).id]] = -q  # knee hinge = -flexion
        mujoco.mj_fwdPosition(m, d)
        mujoco.mj_fwdVelocity(m, d)
        expected = max(SPEC.spring_stiffness * r * (r * q + o), 0.0)
        # passive force on the knee hinge (coordinate -q): +τ extends the knee
        assert d.qfrc_passive[knee_dof] == pytest.approx(expected, rel=1e-9, abs=1e-12)
        assert float(spring_torque(np, q, design.wheel_diameter_mm, design.spring_offset_mm)) == pytest.approx(expected)


def test_spring_is_absent_without_a_wheel():
    m = compile_model(Design.named("d1n"), scene=False)
    assert np.all(m.tendon_stiffness == 0)


def test_standing_spring_torque_matches_the_thesis_range():
    # Sec. III-A2: initial torque at the standing position up to 5.62 N·m (ø = 50 mm, o = 10 mm).
    assert float(spring_torque(np, SPEC.standing_knee_flexion, 50.0, 10.0)) == pytest.approx(5.62, abs=0.01)
    assert SPEC.spring_stiffness * (0.025) ** 2 == pytest.approx(2.61, abs=0.01)  # 2.62 N·m/rad in the text


def test_knee_drive_makes_the_knee_motor_the_shank_angle():
    """Parallelogram transmission: shank angle to the torso equals the knee motor angle.

    No spring here: a loaded spring stretches the soft loop by a fraction of a millimetre, which
    is the loop-closure test's business, not the kinematics'.
    """
    design = Design(1.3, 0.7, 1.3, 0, 0)
    m = build(design)
    m.delete(m.worldbody.first_body().first_joint())  # hang the robot: torso fixed
    m.delete(m.key(names.HOME_KEY))
    model = m.compile()
    d = mujoco.MjData(model)
    p = model_params(design.as_vector()[None])
    for name, value in p.home_joint.items():
        d.qpos[model.jnt_qposadr[model.joint(name).id]] = value[0]
    d.ctrl[:] = p.standing_motor[0]
    rng = np.random.default_rng(3)
    targets = d.ctrl.copy()
    for _ in range(3):
        for li in range(4):
            targets[3 * li + 1] = rng.uniform(0.1, 1.0)
            targets[3 * li + 2] = targets[3 * li + 1] - rng.uniform(1.0, 2.2)
        d.ctrl[:] = targets
        mujoco.mj_step(model, d, 750)
        for leg in names.LEGS:
            thigh = d.xmat[model.body(names.body(leg, "thigh")).id].reshape(3, 3)
            shank = d.xmat[model.body(names.body(leg, "shank")).id].reshape(3, 3)
            foot = d.xmat[model.body(names.body(leg, "foot")).id].reshape(3, 3)
            hip = d.xmat[model.body(names.body(leg, "hip")).id].reshape(3, 3)
            angle = lambda r: np.arctan2(r[0, 2], r[0, 0])  # noqa: E731  rotation about y
            motor = d.qpos[model.jnt_qposadr[model.joint(names.joint(leg, "knee_motor")).id]]
            assert angle(hip.T @ shank) == pytest.approx(motor, abs=2e-3)
            assert angle(thigh.T @ foot) == pytest.approx(0.0, abs=2e-3)  # pantograph: foot ∥ thigh


def test_payload_is_refused_outside_0_to_10_kg():
    for bad in (-1.0, 10.5, float("nan")):
        with pytest.raises(ValueError, match="payload_kg"):
            build(Design.named("d1n"), payload_kg=bad)
    m = compile_model(Design.named("d1n"), payload_kg=2.0)
    assert m.body(names.PAYLOAD).mass[0] == pytest.approx(2.0)
