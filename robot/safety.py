"""Safety: what counts as a fault, the record of why, and the damping command.

Any fault trips the runtime into damping: every motor gets Kp = 0, Kd = damping_kd, τ = 0 (the legs
fold slowly instead of going limp or holding a bad target) in the same control period in which the
fault is seen, and keeps getting it until the runtime stops. The first trip is the reason reported;
later ones are recorded too.

`StateMonitor` holds the trips for what a person would stop the robot for, each with its threshold in
deploy.toml [safety]: torso tilt and a fall (IMU), a joint outside its range, the power board's current
or power, a tracking error that stays large. It also keeps the closest approach to each limit
(`peaks`), reported after a run, so a threshold can be judged against what a run really reached.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import math
import time
from typing import Callable, Sequence

import numpy as np

from robot import cybergear as cg
from robot.deploy_config import SafetyTable

log = logging.getLogger(__name__)

# Fault kinds.
MOTOR_FAULT = "motor_fault"
MOTOR_MODE = "motor_mode"
MISSING_FEEDBACK = "missing_feedback"
CAN_ERROR = "can_error"
IMU_LOST = "imu_lost"
COMMAND_LOST = "command_lost"
OVER_TEMPERATURE = "over_temperature"
MOTOR_MISMATCH = "motor_mismatch"
POLICY_OUTPUT = "policy_output"
MOTOR_CONFIG = "motor_config"
TILT = "tilt"
FALL = "fall"
JOINT_RANGE = "joint_range"
BOARD_POWER = "board_power"
TRACKING_ERROR = "tracking_error"
KINDS = (MOTOR_FAULT, MOTOR_MODE, MISSING_FEEDBACK, CAN_ERROR, IMU_LOST, COMMAND_LOST, OVER_TEMPERATURE,
         MOTOR_MISMATCH, POLICY_OUTPUT, MOTOR_CONFIG, TILT, FALL, JOINT_RANGE, BOARD_POWER, TRACKING_ERROR)
_MAX_RECORDS = 100
# An intermittent motor is judged over its last MISSED_WINDOW requests (1 s at 50 Hz): more than
# safety.max_missed_fraction of them missed trips `missing_feedback`, even with none missed twice in a row.
MISSED_WINDOW = 50


@dataclasses.dataclass(frozen=True)
class Trip:
    """One recorded fault: control-clock time, kind (one of KINDS) and a human-readable detail."""

    time: float
    kind: str
    detail: str

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


class Safety:
    """The fault record and the running/damping state."""

    def __init__(self, config: SafetyTable, on_trip: Callable[[Trip], None] | None = None) -> None:
        self.config = config
        self.trips: list[Trip] = []
        self.on_trip = on_trip
        self._missed: dict[tuple[int, int], int] = {}
        self._recent: dict[tuple[int, int], collections.deque[bool]] = {}
        self.missed_total: dict[tuple[int, int], int] = {}
        self.tripped_wall: float | None = None

    @property
    def tripped(self) -> bool:
        return bool(self.trips)

    @property
    def reason(self) -> Trip | None:
        return self.trips[0] if self.trips else None

    def trip(self, now: float, kind: str, detail: str) -> None:
        """Record a fault; the first one switches the runtime to damping."""
        if kind not in KINDS:
            raise ValueError(f"unknown fault kind {kind!r}; kinds: {', '.join(KINDS)}")
        first = not self.trips
        if len(self.trips) < _MAX_RECORDS:
            self.trips.append(Trip(now, kind, detail))
        if first:
            self.tripped_wall = time.perf_counter()
            log.error("SAFETY TRIP at t=%.3f s: %s: %s -> damping", now, kind, detail)
            if self.on_trip is not None:
                self.on_trip(self.trips[0])
        else:
            log.warning("further fault at t=%.3f s: %s: %s", now, kind, detail)

    def check_feedback(self, now: float, where: str, fb: cg.Feedback) -> None:
        """Trip on status fault bits, a motor out of run mode, or over-temperature."""
        if fb.faults.any:
            self.trip(now, MOTOR_FAULT, f"{where} motor {fb.motor_id}: {', '.join(fb.faults.names())}")
        if fb.mode != cg.Mode.RUN:
            self.trip(now, MOTOR_MODE, f"{where} motor {fb.motor_id} left run mode (mode {fb.mode})")
        if fb.temperature_c > self.config.max_temperature_c:
            self.trip(now, OVER_TEMPERATURE, f"{where} motor {fb.motor_id} at {fb.temperature_c:.1f} °C "
                      f"(limit {self.config.max_temperature_c:.1f} °C)")

    def count_reply(self, now: float, where: str, leg: int, motor_id: int, answered: bool) -> None:
        """Missed replies per motor: more than `max_missed_replies` in a row trips, and so does more
        than `max_missed_fraction` of the last `MISSED_WINDOW` (an intermittent motor)."""
        key = (leg, motor_id)
        recent = self._recent.setdefault(key, collections.deque(maxlen=MISSED_WINDOW))
        recent.append(not answered)
        if answered:
            self._missed[key] = 0
            return
        self.missed_total[key] = self.missed_total.get(key, 0) + 1
        self._missed[key] = self._missed.get(key, 0) + 1
        if self._missed[key] > self.config.max_missed_replies:
            self.trip(now, MISSING_FEEDBACK, f"{where} motor {motor_id}: {self._missed[key]} replies missed")
            return
        in_window = sum(recent)
        if in_window > self.config.max_missed_fraction * MISSED_WINDOW:
            self.trip(now, MISSING_FEEDBACK, f"{where} motor {motor_id} answers intermittently: "
                      f"{in_window} of its last {len(recent)} replies missed (limit "
                      f"{self.config.max_missed_fraction:.0%} of {MISSED_WINDOW})")


def tilt_deg(gravity_body: np.ndarray) -> float:
    """Angle between the torso's z axis and up, from gravity in the body frame ((0, 0, −1) upright)."""
    g = np.asarray(gravity_body, dtype=float)
    norm = float(np.linalg.norm(g))
    return math.degrees(math.acos(min(max(-float(g[2]) / norm, -1.0), 1.0))) if norm > 0 else 0.0


class StateMonitor:
    """Per-period checks of the robot's state against deploy.toml [safety]; trips `safety`.

    Args:
      safety: the fault record to trip.
      config: the thresholds.
      lower, upper: the joint ranges (deploy.toml action.lower/upper), rad.
      names: actuator names for messages.
    """

    def __init__(self, safety: Safety, config: SafetyTable, lower: Sequence[float], upper: Sequence[float],
                 names: Sequence[str]) -> None:
        self.safety, self.config = safety, config
        self.lower, self.upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self.names = list(names)
        self._track_since = np.full(len(self.names), np.nan)
        self._power_since: float | None = None
        self.peaks: dict[str, float] = {"tilt_deg": 0.0, "tilt_rate_dps": 0.0, "joint_outside_rad": -math.inf,
                                        "tracking_error_rad": 0.0, "tracking_error_held_s": 0.0,
                                        "current_a": 0.0, "power_w": 0.0}

    def imu(self, now: float, gravity_body: np.ndarray, gyro: np.ndarray) -> None:
        """Tilt beyond max_tilt_deg; or a fall: tilt beyond fall_tilt_deg while the roll/pitch rate is
        beyond max_tilt_rate_dps."""
        c = self.config
        tilt = tilt_deg(gravity_body)
        rate = math.degrees(float(np.hypot(gyro[0], gyro[1])))
        self.peaks["tilt_deg"] = max(self.peaks["tilt_deg"], tilt)
        self.peaks["tilt_rate_dps"] = max(self.peaks["tilt_rate_dps"], rate)
        if tilt > c.max_tilt_deg:
            self.safety.trip(now, TILT, f"torso tilted {tilt:.1f}° from upright (limit safety.max_tilt_deg "
                             f"{c.max_tilt_deg:g}°)")
        elif tilt > c.fall_tilt_deg and rate > c.max_tilt_rate_dps:
            self.safety.trip(now, FALL, f"falling: torso {tilt:.1f}° from upright and rolling/pitching at "
                             f"{rate:.0f}°/s (limits safety.fall_tilt_deg {c.fall_tilt_deg:g}°, max_tilt_rate_dps "
                             f"{c.max_tilt_rate_dps:g}°/s)")

    def joints(self, now: float, q: np.ndarray) -> None:
        """A measured joint more than joint_range_margin_rad outside its range."""
        outside = np.maximum(self.lower - q, q - self.upper)
        worst = int(np.argmax(outside))
        self.peaks["joint_outside_rad"] = max(self.peaks["joint_outside_rad"], float(outside[worst]))
        margin = self.config.joint_range_margin_rad
        if outside[worst] > margin:
            self.safety.trip(now, JOINT_RANGE, f"joint {self.names[worst]} at {q[worst]:+.3f} rad, outside its range "
                             f"[{self.lower[worst]:+.3f}, {self.upper[worst]:+.3f}] by {outside[worst]:.3f} rad "
                             f"(limit safety.joint_range_margin_rad {margin:g})")

    def tracking(self, now: float, q: np.ndarray, target: np.ndarray) -> None:
        """One joint further than max_tracking_error_rad from the position it was sent, for
        tracking_error_s."""
        c = self.config
        err = np.abs(np.asarray(q, dtype=float) - np.asarray(target, dtype=float))
        over = err > c.max_tracking_error_rad
        self._track_since[~over] = np.nan
        self._track_since[over & np.isnan(self._track_since)] = now
        held = np.where(over, now - self._track_since, 0.0)
        self.peaks["tracking_error_rad"] = max(self.peaks["tracking_error_rad"], float(err.max()))
        worst = int(np.argmax(held))
        self.peaks["tracking_error_held_s"] = max(self.peaks["tracking_error_held_s"], float(held[worst]))
        if over[worst] and held[worst] >= c.tracking_error_s - 1e-9:
            self.safety.trip(now, TRACKING_ERROR, f"joint {self.names[worst]} {err[worst]:.3f} rad from its target "
                             f"for {held[worst]:.2f} s (limits safety.max_tracking_error_rad "
                             f"{c.max_tracking_error_rad:g}, tracking_error_s {c.tracking_error_s:g})")

    def power(self, now: float, current_a: float, voltage_v: float) -> None:
        """Board current or power above its limit on consecutive readings for power_over_s."""
        c = self.config
        if not (math.isfinite(current_a) and math.isfinite(voltage_v)):
            return  # the board's "no value"
        power = current_a * voltage_v
        self.peaks["current_a"] = max(self.peaks["current_a"], current_a)
        self.peaks["power_w"] = max(self.peaks["power_w"], power)
        if current_a <= c.max_current_a and power <= c.max_power_w:
            self._power_since = None
            return
        if self._power_since is None:
            self._power_since = now
        if now - self._power_since >= c.power_over_s - 1e-9:
            self.safety.trip(now, BOARD_POWER, f"power board {current_a:.1f} A, {power:.0f} W at {voltage_v:.1f} V "
                             f"for {now - self._power_since:.2f} s (limits safety.max_current_a "
                             f"{c.max_current_a:g} A, max_power_w {c.max_power_w:g} W)")


def damping_command(damping_kd: float, position: float = 0.0) -> cg.OperationCommand:
    """Kp = 0, Kd = damping_kd, v* = 0, τ = 0 (position is ignored with Kp = 0)."""
    return cg.OperationCommand(position=position, velocity=0.0, kp=0.0, kd=damping_kd, torque=0.0)
