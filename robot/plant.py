"""The physics behind emulated motors: the `Plant` protocol and a trivial first-order plant.

A plant works in joint coordinates (actuator order 3*leg + joint). The emulator hands it the targets
of each motor's control law; the plant evaluates τ = Kp(p*−p) + Kd(v*−v) + τ_ff, clipped to the
motor's peak torque, at its own (fast) rate while it steps, like the motor's current loop does.
"""

from __future__ import annotations

import dataclasses
from typing import Protocol, runtime_checkable

import numpy as np

from robot.energy import PowerModel, motor_power

PEAK_TORQUE = 12.0
AMBIENT_C = 30.0


@dataclasses.dataclass
class JointTargets:
    """Per-joint targets of the motor control law (joint side), arrays of shape (n,)."""

    position: np.ndarray
    velocity: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    torque: np.ndarray

    @classmethod
    def zeros(cls, n: int) -> "JointTargets":
        """All zero: a disabled motor (no torque)."""
        return cls(*(np.zeros(n) for _ in range(5)))

    def copy(self) -> "JointTargets":
        return JointTargets(*(np.array(getattr(self, f.name)) for f in dataclasses.fields(self)))


@dataclasses.dataclass(frozen=True)
class PlantState:
    """Joint-side state, arrays of shape (n,)."""

    q: np.ndarray
    qd: np.ndarray
    torque: np.ndarray
    temperature_c: np.ndarray


@dataclasses.dataclass(frozen=True)
class PlantMetrics:
    """What a run is judged by: time, mechanical energy (Eq. 4) and distance.

    `mech_energy_j` integrates Eq. 4 at every physics step; `mech_energy_sampled_j` is Eq. 8's left
    Riemann sum of Eq. 4 at the end of each `step(dt)` call (the control period), which is what the
    MJX evaluation and a log of the motors' 50 Hz feedback compute (None: the plant does not keep it).
    """

    time_s: float
    mech_energy_j: float
    distance_m: float
    base_height_m: float
    mech_energy_sampled_j: float | None = None


@runtime_checkable
class Plant(Protocol):
    """What the emulator needs from a physics model."""

    num_joints: int

    def apply(self, targets: JointTargets) -> None:
        """Latch the control-law targets until the next call."""

    def step(self, dt: float) -> None:
        """Advance the physics by `dt` seconds under the latched targets."""

    def state(self) -> PlantState:
        """Joint positions, velocities, applied torques, temperatures."""

    def imu(self) -> tuple[np.ndarray, np.ndarray]:
        """Torso orientation quaternion (w, x, y, z) and body-frame gyro (rad/s)."""

    def metrics(self) -> PlantMetrics:
        """Time, energy and distance so far."""


def pd_torque(q: np.ndarray, qd: np.ndarray, targets: JointTargets, limit: float = PEAK_TORQUE) -> np.ndarray:
    """The CyberGear operation-control law, clipped to ±limit."""
    tau = targets.kp * (targets.position - q) + targets.kd * (targets.velocity - qd) + targets.torque
    return np.clip(tau, -limit, limit)


class FirstOrderPlant:
    """Each joint a first-order system b·q̇ = τ + τ_load (no inertia), for fast unit tests.

    The control law is solved with the velocity implicit (τ = Kp(p*−q) + Kd(v*−q̇) + τ_ff and
    b·q̇ = τ + τ_load together), then τ is clipped and q̇ recomputed, so any gain is stable.

    Args:
      num_joints: number of joints.
      damping: b, N·m·s/rad.
      substep: integration step, s.
      q0: initial positions (defaults to zeros).
      load: a constant external torque per joint (e.g. gravity), N·m.
      power: constants for the energy integral.
    """

    def __init__(self, num_joints: int = 12, *, damping: float = 0.5, substep: float = 0.001,
                 q0: np.ndarray | None = None, load: np.ndarray | None = None,
                 power: PowerModel = PowerModel()) -> None:
        if damping <= 0 or substep <= 0:
            raise ValueError("damping and substep must be positive")
        self.num_joints = num_joints
        self.damping = damping
        self.substep = substep
        self.q = np.zeros(num_joints) if q0 is None else np.array(q0, dtype=float)
        self.qd = np.zeros(num_joints)
        self.tau = np.zeros(num_joints)
        self.load = np.zeros(num_joints) if load is None else np.array(load, dtype=float)
        self.temperature_c = np.full(num_joints, AMBIENT_C)
        self.targets = JointTargets.zeros(num_joints)
        self.power = power
        self.time = 0.0
        self.energy_j = 0.0

    def apply(self, targets: JointTargets) -> None:
        self.targets = targets.copy()

    def _substep(self, h: float) -> None:
        t = self.targets
        qd = (t.kp * (t.position - self.q) + t.kd * t.velocity + t.torque + self.load) / (self.damping + t.kd)
        tau = np.clip(t.kp * (t.position - self.q) + t.kd * (t.velocity - qd) + t.torque, -PEAK_TORQUE,
                      PEAK_TORQUE)
        self.qd = (tau + self.load) / self.damping
        self.tau = tau
        self.q = self.q + self.qd * h
        self.energy_j += float(motor_power(np, tau, self.qd, self.power)) * h
        self.time += h

    def step(self, dt: float) -> None:
        n = max(int(round(dt / self.substep)), 1)
        for _ in range(n):
            self._substep(dt / n)

    def state(self) -> PlantState:
        return PlantState(self.q.copy(), self.qd.copy(), self.tau.copy(), self.temperature_c.copy())

    def imu(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)

    def metrics(self) -> PlantMetrics:
        return PlantMetrics(self.time, self.energy_j, 0.0, 0.0)
