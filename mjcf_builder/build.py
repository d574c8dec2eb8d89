"""`build(design)`: the closed-chain MuJoCo model of one design, written with MjSpec.

Tree per leg (hinges about y unless noted, all frames aligned in the straight-leg reference pose):

    torso ─ hip (abduction, x) ─┬─ thigh (hip_pitch) ─┬─ shank (knee) ── foot (ankle)
                                │                     └─ parallel_bar ···connect··· foot heel
                                └─ knee_crank (knee_motor) ── knee_rod ···connect··· shank lever

The two `<connect>` equalities close the pantograph (foot parallel to thigh) and the knee-drive
parallelogram (knee motor angle = shank angle). Their solref is twice the timestep and their solimp
stiff, because MuJoCo's default lets such a loop open by ~25 mm under the robot's weight
(FINDINGS.md). The PEA (Eq. 1) is a one-sided tendon spring on the knee hinge.
"""

from __future__ import annotations

from typing import Mapping

import mujoco
import numpy as np

from geometry.design import Design
from geometry.spec import RobotSpec
from mjcf_builder import names
from mjcf_builder.params import ModelParams, check_payload, model_params

TIMESTEP = 0.004
SOLVER_ITERATIONS = 2  # FINDINGS.md: closed chains in MJX need 2 Newton iterations to stay stable
LS_ITERATIONS = 4
LOOP_SOLREF = (2 * TIMESTEP, 1.0)
# Impedance 0.9999 from 0.2 mm of loop error on: with a 1 mm width the knee drive of a spring-less
# design opened 0.6 mm under its static knee torque and the robot stood 6 mm below its design height;
# at 0.1 mm the knee motor chattered (±0.13 rad/s, period 2 steps) while standing.
LOOP_SOLIMP = (0.995, 0.9999, 0.0002, 0.5, 2.0)
FOOT_SOLREF = (2 * TIMESTEP, 1.0)  # stiff TPU pad: ~2 mm sink under the robot's weight (measured)
FOOT_SINK_MM = 2.5  # what a standing design's feet sink at most (tests/mjcf_builder/test_menagerie.py)
FOOT_SOLIMP = (0.97, 0.995, 0.001, 0.5, 2.0)  # MuJoCo's default (0.9, 0.95) sank 2.5-2.7 mm
# Joint limits as hard as the loops: with MuJoCo's default (0.02 s, soft impedance) a 12 N·m knee
# motor pushes the light passive knee hinge ~0.3 rad past its range (docs/model.md, "Knee stops").
LIMIT_SOLREF = (2 * TIMESTEP, 1.0)
LIMIT_SOLIMP = LOOP_SOLIMP
PASSIVE_DAMPING = 0.01
FOOT_FRICTION = (1.0, 0.02, 0.01)

_HINGE = mujoco.mjtJoint.mjJNT_HINGE
# Which robot geoms touch the floor. "all": feet, torso box, hip motor housings and link capsules (what
# the written models and `robot sim` use: a fallen robot lies on the floor); "feet": the four foot
# spheres only (the training env, which ends an episode before anything else can touch the floor).
CONTACTS = ("all", "feet")


def _options(spec: mujoco.MjSpec) -> None:
    o = spec.option
    o.timestep = TIMESTEP
    o.iterations = SOLVER_ITERATIONS
    o.ls_iterations = LS_ITERATIONS
    o.solver = mujoco.mjtSolver.mjSOL_NEWTON
    o.integrator = mujoco.mjtIntegrator.mjINT_EULER
    o.disableflags |= mujoco.mjtDisableBit.mjDSBL_EULERDAMP
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.compiler.degree = False  # every angle in this project is in radians
    spec.compiler.autolimits = True


def _set_inertial(body, p: ModelParams, name: str) -> None:
    i = p.inertial[name]
    body.explicitinertial = True
    body.mass = float(i.mass[0])
    body.ipos = i.ipos[0].tolist()
    body.iquat = i.iquat[0].tolist()
    body.inertia = i.inertia[0].tolist()


def _floor_contact(collide: bool) -> dict:
    """contype/conaffinity of a robot geom: it touches the floor (conaffinity 1) and nothing else."""
    return {"contype": 1 if collide else 0, "conaffinity": 0}


def _visual_capsule(body, name: str, p: ModelParams, rgba, collide: bool) -> None:
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE, pos=p.geom_pos[name][0].tolist(),
                  size=p.geom_size[name][0].tolist(), group=2, rgba=rgba, condim=3, **_floor_contact(collide))


def _hinge(body, name: str, rng: tuple[float, float] | None, spec: RobotSpec, actuated: bool,
           p: ModelParams, axis=(0.0, 1.0, 0.0)):
    """A hinge whose ref is its home angle: the body is written turned by it (`ModelParams.body_quat`),
    so qpos0, the configuration a viewer opens, is the standing pose while q = 0 stays straight."""
    j = body.add_joint(name=name, type=_HINGE, axis=list(axis), ref=float(p.home_joint[name][0]))
    body.quat = p.body_quat[body.name][0].tolist()
    if rng is not None:
        j.range = list(rng)
        j.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        j.solref_limit = list(LIMIT_SOLREF)
        j.solimp_limit = list(LIMIT_SOLIMP)
    if actuated:
        j.armature = spec.armature
        j.damping = [float(spec.actuator["joint_damping"]), 0.0, 0.0]
        j.frictionloss = float(spec.actuator["joint_frictionloss"])
    else:
        j.damping = [PASSIVE_DAMPING, 0.0, 0.0]
    return j


def _leg(spec_m: mujoco.MjSpec, torso, leg: str, p: ModelParams, spec: RobotSpec, collide: bool) -> None:
    r = spec.joint_ranges
    b = lambda part: names.body(leg, part)  # noqa: E731
    link_rgba, drive_rgba = [0.85, 0.45, 0.15, 1], [0.3, 0.3, 0.35, 1]
    hip = torso.add_body(name=b("hip"), pos=p.body_pos[b("hip")][0].tolist())
    _set_inertial(hip, p, b("hip"))
    _hinge(hip, names.joint(leg, "hip_abduction"), r["hip_abduction"], spec, True, p, axis=(1.0, 0.0, 0.0))
    hip.add_geom(name=names.hip_geom(leg), type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.04, 0.045, 0],
                 quat=[0.7071068, 0.7071068, 0, 0], pos=[0, names.LEG_SIGNS[leg][1] * spec.leg_plane_y / 2, 0],
                 group=2, rgba=[0.15, 0.15, 0.15, 1], condim=3, **_floor_contact(collide))

    thigh = hip.add_body(name=b("thigh"), pos=p.body_pos[b("thigh")][0].tolist())
    _set_inertial(thigh, p, b("thigh"))
    _hinge(thigh, names.joint(leg, "hip_pitch"), r["hip_pitch"], spec, True, p)
    _visual_capsule(thigh, f"{leg}_thigh_visual", p, link_rgba, collide)

    shank = thigh.add_body(name=b("shank"), pos=p.body_pos[b("shank")][0].tolist())
    _set_inertial(shank, p, b("shank"))
    lo, hi = r["knee_flexion"]
    _hinge(shank, names.joint(leg, "knee"), (-hi, -lo), spec, False, p)
    _visual_capsule(shank, f"{leg}_shank_visual", p, link_rgba, collide)

    foot = shank.add_body(name=b("foot"), pos=p.body_pos[b("foot")][0].tolist())
    _set_inertial(foot, p, b("foot"))
    _hinge(foot, names.joint(leg, "ankle"), None, spec, False, p)
    _visual_capsule(foot, f"{leg}_foot_visual", p, link_rgba, collide)
    foot.add_geom(name=names.foot_geom(leg), type=mujoco.mjtGeom.mjGEOM_SPHERE,
                  size=[float(p.sphere_size[names.foot_geom(leg)][0]), 0, 0], pos=p.geom_pos[names.foot_geom(leg)][0].tolist(),
                  contype=1, conaffinity=0, condim=3, friction=list(FOOT_FRICTION), group=3,
                  solref=list(FOOT_SOLREF), solimp=list(FOOT_SOLIMP),
                  rgba=[0.1, 0.1, 0.1, 1])
    foot.add_site(name=names.foot_site(leg), pos=p.site_pos[names.foot_site(leg)][0].tolist(),
                  size=[0.005, 0, 0])

    bar = thigh.add_body(name=b("parallel_bar"), pos=p.body_pos[b("parallel_bar")][0].tolist())
    _set_inertial(bar, p, b("parallel_bar"))
    _hinge(bar, names.joint(leg, "parallel_bar"), None, spec, False, p)
    _visual_capsule(bar, f"{leg}_parallel_bar_visual", p, drive_rgba, collide)

    crank = hip.add_body(name=b("knee_crank"), pos=p.body_pos[b("knee_crank")][0].tolist())
    _set_inertial(crank, p, b("knee_crank"))
    _hinge(crank, names.joint(leg, "knee_motor"), r["knee_motor"], spec, True, p)

    rod = crank.add_body(name=b("knee_rod"), pos=p.body_pos[b("knee_rod")][0].tolist())
    _set_inertial(rod, p, b("knee_rod"))
    # The knee flexion stop twice: on the knee hinge and on the drive's rod (rod–crank angle = knee
    # flexion), so the knee motor meets the stop in its own chain and cannot turn the crank past the
    # drive's dead points while the knee hinge sits at its limit.
    _hinge(rod, names.joint(leg, "knee_rod"), (lo, hi), spec, False, p)
    _visual_capsule(rod, f"{leg}_knee_rod_visual", p, drive_rgba, collide)

    for loop, body1, body2 in (("knee_drive", "knee_rod", "shank"), ("pantograph", "parallel_bar", "foot")):
        eq = spec_m.add_equality(name=names.equality(leg, loop), type=mujoco.mjtEq.mjEQ_CONNECT,
                                 objtype=mujoco.mjtObj.mjOBJ_BODY, name1=b(body1), name2=b(body2))
        data = np.zeros(len(eq.data))
        data[0:3], data[3:6] = (a[0] for a in p.connect[eq.name])
        eq.data = data.tolist()
        eq.solref = list(LOOP_SOLREF)
        eq.solimp = list(LOOP_SOLIMP)

    tendon = spec_m.add_tendon(name=names.spring_tendon(leg))
    tendon.wrap_joint(names.joint(leg, "knee"), -1.0)  # tendon length = knee flexion q
    stiffness, springlength = (a[0] for a in p.spring[tendon.name])
    tendon.stiffness = [float(stiffness), 0.0, 0.0]
    tendon.springlength = springlength.tolist()


def _actuators(spec_m: mujoco.MjSpec, spec: RobotSpec) -> None:
    """Position servos as the CyberGear runs them: τ = Kp(ctrl - q) - Kd q̇, clipped to ±12 N·m.

    The spring feed-forward enters as a control shift (ctrl = q_des + τ_ff / Kp), so the force limit
    applies to the motor's whole torque, as on the real motor.
    """
    kp, kd = spec.kp(), spec.kd()
    limit = float(spec.actuator["peak_torque"])
    for leg in names.LEGS:
        for j, joint in enumerate(names.MOTOR_JOINTS):
            a = spec_m.add_actuator(name=names.actuator(leg, joint), target=names.joint(leg, joint),
                                    trntype=mujoco.mjtTrn.mjTRN_JOINT)
            a.gaintype = mujoco.mjtGain.mjGAIN_FIXED
            a.biastype = mujoco.mjtBias.mjBIAS_AFFINE
            gain = np.zeros(10)
            gain[0] = kp[j]
            bias = np.zeros(10)
            bias[1], bias[2] = -kp[j], -kd[j]
            a.gainprm, a.biasprm = gain.tolist(), bias.tolist()
            a.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
            a.forcerange = [-limit, limit]
            a.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE


def _sensors(spec_m: mujoco.MjSpec) -> None:
    S = mujoco.mjtSensor
    for name, kind in ((names.SENSOR_QUAT, S.mjSENS_FRAMEQUAT), (names.SENSOR_GYRO, S.mjSENS_GYRO),
                       (names.SENSOR_ACC, S.mjSENS_ACCELEROMETER), (names.SENSOR_VEL, S.mjSENS_VELOCIMETER)):
        s = spec_m.add_sensor(name=name, type=kind, objname=names.IMU_SITE)
        s.objtype = mujoco.mjtObj.mjOBJ_SITE


def build(design: Design, *, payload_kg: float = 0.0, spec: RobotSpec | None = None,
          contacts: str = "all", weighed_kg: Mapping[str, float] | None = None) -> mujoco.MjSpec:
    """The MjSpec of `design` (robot only; `scene` adds floor and light); `contacts` in CONTACTS;
    `weighed_kg` (part -> kg per piece) builds the parts as weighed (`params.weighed_parts`)."""
    if contacts not in CONTACTS:
        raise ValueError(f"contacts = {contacts!r}; allowed: {', '.join(CONTACTS)}")
    collide = contacts == "all"
    spec = spec or design.robot_spec()  # the packaged spec, unless the design's space sets spec fields
    payload_kg = check_payload(payload_kg)
    p = model_params(design.as_vector()[None], spec, payload_kg, weighed_kg=weighed_kg)
    m = mujoco.MjSpec()
    m.modelname = "dogger"
    _options(m)
    torso = m.worldbody.add_body(name=names.TORSO, pos=[0, 0, float(p.home_height[0])])
    torso.add_freejoint(name="root")
    _set_inertial(torso, p, names.TORSO)
    torso.add_geom(name=names.TORSO_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in spec.torso_size],
                   group=2, rgba=[0.2, 0.25, 0.3, 1], condim=3, **_floor_contact(collide))
    torso.add_site(name=names.IMU_SITE, pos=list(spec.imu_pos), size=[0.01, 0, 0])
    if payload_kg > 0:
        load = torso.add_body(name=names.PAYLOAD, pos=[0, 0, spec.torso_size[2] / 2 + PAYLOAD_HALF_Z])
        _set_inertial(load, p, names.PAYLOAD)
        load.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.08, 0.05, PAYLOAD_HALF_Z], contype=0,
                      conaffinity=0, group=2, rgba=[0.6, 0.6, 0.65, 1])
    for leg in names.LEGS:
        _leg(m, torso, leg, p, spec, collide)
    _actuators(m, spec)
    _sensors(m)
    _home_key(m, p, spec)
    return m


PAYLOAD_HALF_Z = 0.03


def _home_key(m: mujoco.MjSpec, p: ModelParams, spec: RobotSpec) -> None:
    """The standing pose; its targets are trimmed by the static load, carry the knee springs'
    feed-forward (ctrl = q_stand + (τ_static + τ_ff) / Kp, as the robot commands) and make up for the
    feet's sink (`params.HOME_SINK_M`), so every design stands at its design height."""
    model = m.compile()
    qpos = np.zeros(model.nq)
    qpos[0:3] = [0.0, 0.0, float(p.home_height[0])]
    qpos[3] = 1.0
    for name, value in p.home_joint.items():
        qpos[model.jnt_qposadr[model.joint(name).id]] = value[0]
    m.add_key(name=names.HOME_KEY, qpos=qpos.tolist(), ctrl=p.home_ctrl[0].tolist())


def compile_model(design: Design, *, payload_kg: float = 0.0, scene: bool = True,
                  contacts: str = "all") -> mujoco.MjModel:
    """Compiled MjModel of the design, on a floor when `scene` is true."""
    from mjcf_builder.scene import add_scene

    m = build(design, payload_kg=payload_kg, contacts=contacts)
    if scene:
        add_scene(m)
    return m.compile()
