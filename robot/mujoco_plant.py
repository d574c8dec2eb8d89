"""A `Plant` backed by MuJoCo: the bundle's MJCF behind the emulated motors.

`mujoco` is imported when a `MujocoPlant` is built, never at module import, so the robot runtime
runs without it. The plant finds its 12 actuators by name (the order of deploy.toml
``model.actuators``, i.e. actuator order 3*leg + joint) and turns each into MuJoCo's affine actuator
τ = ctrl − Kp·q − Kd·q̇ with ctrl = Kp·p* + Kd·v* + τ_ff: the CyberGear law
τ = Kp(p*−p) + Kd(v*−v) + τ_ff, clipped to ±12 N·m by the actuator's force range. MuJoCo evaluates
it inside every `mj_step` on that step's state, as the MJX training model's position servos do, so
the motor law runs on the present state at every model timestep (the motor's current loop). Gear
must be 1 on a joint transmission: joint position and velocity are the joint's qpos and qvel.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from robot.energy import PowerModel, motor_power
from robot.plant import AMBIENT_C, PEAK_TORQUE, JointTargets, PlantMetrics, PlantState

log = logging.getLogger(__name__)


class MujocoPlant:
    """MuJoCo physics for the emulator.

    Args:
      mjcf_path: the model (or a scene including it).
      actuator_names: the 12 actuator names in actuator order.
      imu_quat_sensor: a framequat sensor on the torso (falls back to the torso body's orientation).
      imu_gyro_sensor: a gyro sensor on the torso (falls back to the torso's local angular velocity).
      torso_body: the torso body (default: the body of the first free joint).
      keyframe: keyframe to start from, if the model has it.
      power: Eq. 4 constants for the energy integral.
      peak_torque: clip of the control law, N·m.
    """

    def __init__(self, mjcf_path: str | Path, actuator_names: Sequence[str], *,
                 imu_quat_sensor: str = "imu_quat", imu_gyro_sensor: str = "imu_gyro",
                 torso_body: str | None = None, keyframe: str = "home",
                 power: PowerModel = PowerModel(), peak_torque: float = PEAK_TORQUE) -> None:
        import mujoco

        self._mj = mujoco
        path = Path(mjcf_path)
        if not path.is_file():
            raise FileNotFoundError(f"MJCF {path} not found")
        try:
            self.model = mujoco.MjModel.from_xml_path(str(path))
        except ValueError as exc:
            raise ValueError(f"MJCF {path} does not load: {exc}") from None
        self.data = mujoco.MjData(self.model)
        self.num_joints = len(actuator_names)
        self.power = power
        self.peak_torque = peak_torque
        self.actuators = np.array([self._actuator_id(n) for n in actuator_names], dtype=int)
        joints = self.model.actuator_trnid[self.actuators, 0]
        self._qadr = self.model.jnt_qposadr[joints].copy()
        self._dadr = self.model.jnt_dofadr[joints].copy()
        self.targets = JointTargets.zeros(self.num_joints)
        self._torso = self._find_torso(torso_body)
        self._quat_adr = self._sensor_adr(imu_quat_sensor, 4)
        self._gyro_adr = self._sensor_adr(imu_gyro_sensor, 3)
        key = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
        if key >= 0:
            mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        self.apply(self.targets)  # disabled motors: no torque (a keyframe's ctrl is a servo's)
        mujoco.mj_forward(self.model, self.data)
        self._t0 = float(self.data.time)
        self.energy_j = 0.0
        self.energy_sampled_j = 0.0
        self.distance_m = 0.0
        self._last_xy = self.base_position()[:2].copy()
        self.track = [self._last_xy.copy()]  # the torso's ground track, one row per step(dt) call
        self._tau = np.zeros(self.num_joints)

    # ----- set-up helpers ---------------------------------------------------------------------
    def _actuator_id(self, name: str) -> int:
        """The actuator's id, turned into the motor law's affine actuator in this model copy.

        The MJCF may model the motor as a position servo (mjcf_builder does, for training); the
        emulator sets the law's gains from the commanded Kp, Kd, p*, v*, τ_ff at every `apply`
        (gain 1 on ctrl, bias −Kp·q − Kd·q̇), so the servo's own gains are replaced. The force range
        becomes ±peak_torque (within the MJCF's own range, if it has one).
        """
        mj, m = self._mj, self.model
        i = mj.mj_name2id(m, mj.mjtObj.mjOBJ_ACTUATOR, name)
        if i < 0:
            names = [mj.mj_id2name(m, mj.mjtObj.mjOBJ_ACTUATOR, k) for k in range(m.nu)]
            raise ValueError(f"MJCF has no actuator {name!r}; it has: {', '.join(str(n) for n in names)}")
        joint_trn = (int(mj.mjtTrn.mjTRN_JOINT), int(mj.mjtTrn.mjTRN_JOINTINPARENT))
        if (m.actuator_dyntype[i] != mj.mjtDyn.mjDYN_NONE or abs(m.actuator_gear[i, 0] - 1.0) > 1e-12
                or int(m.actuator_trntype[i]) not in joint_trn):
            raise ValueError(
                f"actuator {name!r} must act directly on its joint (joint transmission, gear 1, no activation "
                "dynamics)")
        m.actuator_gaintype[i] = mj.mjtGain.mjGAIN_FIXED
        m.actuator_gainprm[i, :] = 0.0
        m.actuator_gainprm[i, 0] = 1.0
        m.actuator_biastype[i] = mj.mjtBias.mjBIAS_AFFINE
        m.actuator_biasprm[i, :] = 0.0
        m.actuator_ctrllimited[i] = 0
        lo, hi = -self.peak_torque, self.peak_torque
        if m.actuator_forcelimited[i]:
            lo, hi = max(lo, float(m.actuator_forcerange[i, 0])), min(hi, float(m.actuator_forcerange[i, 1]))
        m.actuator_forcelimited[i] = 1
        m.actuator_forcerange[i] = [lo, hi]
        return i

    def _find_torso(self, name: str | None) -> int:
        mj, m = self._mj, self.model
        if name is not None:
            b = mj.mj_name2id(m, mj.mjtObj.mjOBJ_BODY, name)
            if b >= 0:
                return b
        free = [j for j in range(m.njnt) if m.jnt_type[j] == mj.mjtJoint.mjJNT_FREE]
        if not free:
            raise ValueError("MJCF has no free joint; cannot find the torso")
        return int(m.jnt_bodyid[free[0]])

    def _sensor_adr(self, name: str, dim: int) -> int | None:
        mj, m = self._mj, self.model
        s = mj.mj_name2id(m, mj.mjtObj.mjOBJ_SENSOR, name)
        if s < 0:
            log.info("MJCF has no sensor %r; using the torso body instead", name)
            return None
        if m.sensor_dim[s] != dim:
            raise ValueError(f"sensor {name!r} has dimension {m.sensor_dim[s]}, expected {dim}")
        return int(m.sensor_adr[s])

    # ----- Plant protocol -------------------------------------------------------------------
    def apply(self, targets: JointTargets) -> None:
        self.targets = targets.copy()
        t, m, a = self.targets, self.model, self.actuators
        m.actuator_biasprm[a, 1] = -t.kp
        m.actuator_biasprm[a, 2] = -t.kd
        self.data.ctrl[a] = t.kp * t.position + t.kd * t.velocity + t.torque

    def step(self, dt: float) -> None:
        mj, m, d = self._mj, self.model, self.data
        h = float(m.opt.timestep)
        n = max(int(round(dt / h)), 1)
        a = self.actuators
        for _ in range(n):
            mj.mj_step(m, d)
            # the force MuJoCo applied in this step and the velocity it was computed from (the
            # step's start): Eq. 4 integrated as a left Riemann sum over the model timesteps
            self._tau = d.actuator_force[a].copy()
            self.energy_j += float(motor_power(np, self._tau, d.actuator_velocity[a], self.power)) * h
        if not np.all(np.isfinite(d.qpos)):
            raise FloatingPointError(f"MuJoCo state became non-finite at t = {d.time:.3f} s")
        # Eq. 8 as the MJX evaluation sums it: the last force and the velocity at the end of the
        # period, times the period
        self.energy_sampled_j += float(motor_power(np, self._tau, d.qvel[self._dadr], self.power)) * n * h
        xy = self.base_position()[:2].copy()
        self.distance_m += float(np.linalg.norm(xy - self._last_xy))
        self._last_xy = xy
        self.track.append(xy)

    def state(self) -> PlantState:
        d = self.data  # the present state (actuator_length/velocity are a timestep old after mj_step)
        return PlantState(
            q=d.qpos[self._qadr].copy(),
            qd=d.qvel[self._dadr].copy(),
            torque=self._tau.copy(),
            temperature_c=np.full(self.num_joints, AMBIENT_C),
        )

    def imu(self) -> tuple[np.ndarray, np.ndarray]:
        mj, d = self._mj, self.data
        if self._quat_adr is not None:
            quat = d.sensordata[self._quat_adr:self._quat_adr + 4].copy()
        else:
            quat = d.xquat[self._torso].copy()
        if self._gyro_adr is not None:
            gyro = d.sensordata[self._gyro_adr:self._gyro_adr + 3].copy()
        else:
            vel = np.zeros(6)
            mj.mj_objectVelocity(self.model, d, mj.mjtObj.mjOBJ_BODY, self._torso, vel, 1)
            gyro = vel[:3]
        return quat, gyro

    def base_position(self) -> np.ndarray:
        """Torso position in the world, m."""
        return self.data.xpos[self._torso].copy()

    def metrics(self) -> PlantMetrics:
        return PlantMetrics(float(self.data.time) - self._t0, self.energy_j, self.distance_m,
                            float(self.base_position()[2]), self.energy_sampled_j)

    def sim_info(self) -> dict[str, Any]:
        """Model facts for reports."""
        return {"timestep_s": float(self.model.opt.timestep), "nq": int(self.model.nq),
                "mass_kg": float(np.sum(self.model.body_mass))}
