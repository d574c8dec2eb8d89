"""Safety: what counts as a fault, the record of why, and the damping command.

Any fault trips the runtime into damping: every motor gets Kp = 0, Kd = damping_kd, τ = 0 (the legs
fold slowly instead of going limp or holding a bad target) in the same control period in which the
fault is seen, and keeps getting it until the runtime stops. The first trip is the reason reported;
later ones are recorded too.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import time
from typing import Callable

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
KINDS = (MOTOR_FAULT, MOTOR_MODE, MISSING_FEEDBACK, CAN_ERROR, IMU_LOST, COMMAND_LOST, OVER_TEMPERATURE,
         MOTOR_MISMATCH, POLICY_OUTPUT, MOTOR_CONFIG)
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


def damping_command(damping_kd: float, position: float = 0.0) -> cg.OperationCommand:
    """Kp = 0, Kd = damping_kd, v* = 0, τ = 0 (position is ignored with Kp = 0)."""
    return cg.OperationCommand(position=position, velocity=0.0, kp=0.0, kd=damping_kd, torque=0.0)
