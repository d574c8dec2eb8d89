"""The 50 Hz control loop.

Each period: re-send the last command to every motor (the protocol is request/reply, so this is how
fresh feedback is read), read the IMU (gravity, yaw rate) and the velocity command, build the
observation with `robot.observation`, run the policy, set q_des = clip(standing + scale·action),
τ_ff = spring feed-forward of the measured pose, and send the operation-control frames. Telemetry and
the power board are sampled at 25 Hz. Each period the state is checked (`robot.safety.StateMonitor`:
tilt, fall, joint range, board power, tracking error). Any fault switches to damping in the same
period. Frames go out on all four buses before replies are collected.

Before anything is enabled every motor is configured and each setting read back: its own torque limit
(limit_torque) and its own CAN timeout (CAN_TIMEOUT), so that a motor the host stops talking to drops to
reset mode by itself. The report names every motor's last known mode at exit.

Joint and motor coordinates: joint = sign·motor + offset (deploy.toml can.motor_sign/zero_offset).
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from typing import Callable, Sequence

import numpy as np

from robot import cybergear as cg
from robot import observation as ob
from robot import safety as sf
from robot.clock import Clock
from robot.commands import CommandSource, VelocityCommand
from robot.deploy_config import DeployConfig
from robot.driver import CyberGearBus
from robot.errors import BusError, CommandLost, ImuError, MotorFault, MotorTimeout, PowerBoardError
from robot.imu import OrientationSource
from robot.power_board import PowerBoard
from robot.spring import spring_feedforward
from robot.telemetry import Telemetry

log = logging.getLogger(__name__)
LEG_NAMES = ob.LEGS


@dataclasses.dataclass
class Hardware:
    """What the loop talks to (real or emulated)."""

    legs: Sequence[CyberGearBus]
    imu: OrientationSource
    commands: CommandSource
    power: PowerBoard | None = None
    telemetry: Telemetry | None = None


@dataclasses.dataclass
class RunReport:
    started: bool
    ticks: int
    duration_s: float
    trips: list[sf.Trip]
    loop_ms_p50: float
    loop_ms_p99: float
    loop_ms_max: float
    overruns: int
    energy_wh: float | None
    commands_refused: int
    missed_replies: dict[str, int] = dataclasses.field(default_factory=dict)  # "FL:can0 motor 2" -> count
    can: dict[str, dict[str, int]] = dataclasses.field(default_factory=dict)  # bus -> error/dropped counts
    torque_limit_nm: list[float] | None = None  # limit_torque read back from each motor at start
    can_timeout_counts: list[int] | None = None  # CAN_TIMEOUT read back from each motor at start
    can_timeout_s: float = 0.0  # what those counts mean (deploy.toml can.motor_timeout_s; 0: not set)
    # "FL (FL:can0) motor 1" -> {"mode": reset|run|calibration|unknown, "t": time of its last reply,
    # "stop_answered": whether it answered the last stop}
    motors: dict[str, dict[str, object]] = dataclasses.field(default_factory=dict)
    peaks: dict[str, float] = dataclasses.field(default_factory=dict)  # closest approach to each trip

    def motors_not_stopped(self) -> list[str]:
        """The motors not known to be in reset mode at exit."""
        return [k for k, v in self.motors.items() if v["mode"] != "reset"]

    def to_dict(self) -> dict[str, object]:
        d = dataclasses.asdict(self)
        d["trips"] = [t.to_dict() for t in self.trips]
        return d


class Runtime:
    """The control loop.

    Args:
      config: the bundle's deploy.toml.
      policy: callable (540,) observation -> (12,) action in [-1, 1].
      hw: buses, IMU, command source, power board, telemetry.
      clock: `RealClock` on the robot, `SimClock` against the emulator.
    """

    def __init__(self, config: DeployConfig, policy: Callable[[np.ndarray], np.ndarray], hw: Hardware,
                 clock: Clock) -> None:
        if len(hw.legs) != len(LEG_NAMES):
            raise ValueError(f"the runtime needs {len(LEG_NAMES)} leg buses, got {len(hw.legs)}")
        self.config, self.policy, self.hw, self.clock = config, policy, hw, clock
        self.period = 1.0 / config.control.rate_hz
        self.safety = sf.Safety(config.safety)
        self.monitor = sf.StateMonitor(self.safety, config.safety, config.action.lower, config.action.upper,
                                       ob.ACTUATOR_NAMES)
        a, c = config.action, config.can
        self.standing = np.array(a.standing_pose)
        self.scale, self.lower, self.upper = np.array(a.scale), np.array(a.lower), np.array(a.upper)
        self.kp, self.kd = np.array(config.control.kp), np.array(config.control.kd)
        self.sign, self.offset = np.array(c.motor_sign), np.array(c.zero_offset)
        self.design = np.array(config.design.observed())  # the policy's view of the design (box or raw)
        self.core = np.array(config.design.core)  # [λ1, λ2, λ3, ø, o]: the spring feed-forward's ø and o
        self.q = np.zeros(ob.NUM_JOINTS)  # joint side
        self.qd = np.zeros(ob.NUM_JOINTS)
        self.tau = np.zeros(ob.NUM_JOINTS)
        self.temperature = np.zeros(ob.NUM_JOINTS)
        self.q_des = self.standing.copy()
        self.tau_ff = np.zeros(ob.NUM_JOINTS)
        self.action = np.zeros(ob.NUM_JOINTS)
        self.history: np.ndarray | None = None
        self.command = VelocityCommand()
        self.gravity = np.array([0.0, 0.0, -1.0])
        self.gyro = np.zeros(3)
        self.yaw_rate = 0.0
        self.started = False
        self.t_start: float | None = None
        self.q_start = self.standing.copy()
        self.ticks = 0
        self.loop_ms: list[float] = []
        self.overruns = 0
        self._next_power: float | None = None
        self._last_cmds: list[dict[int, cg.OperationCommand]] = [{} for _ in hw.legs]
        self.missed = np.zeros(ob.NUM_JOINTS, dtype=int)  # missed replies per joint (actuator order)
        self.torque_limit_read: list[float] | None = None
        self.can_timeout_read: list[int] | None = None
        self.mode = np.full(ob.NUM_JOINTS, -1)  # last mode each motor reported (-1: never heard)
        self.mode_t = np.full(ob.NUM_JOINTS, np.nan)
        self.stop_answered = np.zeros(ob.NUM_JOINTS, dtype=bool)
        self.target: np.ndarray | None = None  # joint positions the last tracking commands aimed at
        self._power_polled = False
        self._power_sample = None

    # ----- coordinates ------------------------------------------------------------------------
    def _joint(self, leg: int, k: int) -> int:
        return 3 * leg + k

    def _motor_command(self, i: int, q_des: float, kp: float, kd: float, tau: float) -> cg.OperationCommand:
        s = self.sign[i]
        return cg.OperationCommand(position=s * (q_des - self.offset[i]), velocity=0.0, kp=kp, kd=kd,
                                   torque=s * tau)

    def _store_feedback(self, leg: int, fb: cg.Feedback) -> None:
        k = self.hw.legs[leg].motor_ids.index(fb.motor_id)
        i = self._joint(leg, k)
        s = self.sign[i]
        self.q[i] = s * fb.position + self.offset[i]
        self.qd[i], self.tau[i], self.temperature[i] = s * fb.velocity, s * fb.torque, fb.temperature_c
        self.mode[i], self.mode_t[i] = fb.mode, self.clock.now()

    # ----- start-up -------------------------------------------------------------------------
    def start(self) -> bool:
        """Check that every motor of the bundle answers, then clear faults and enable them.

        Returns False (and trips `motor_mismatch`, no motor enabled) when a motor id does not answer,
        or False after tripping when enabling fails.
        """
        now = self.clock.now()
        if not self._all_motors_answer(now) or not self._configure_motors(now):
            self._damp(now)  # nothing is enabled yet
            return False
        if not self._enable_all(now):
            return False  # _enable_all stopped every motor
        self.q_start = self.q.copy()
        self._last_cmds = self._hold(self.q)  # hold the present pose until the first period
        self.target = self.q.copy()
        self.started, self.t_start = True, now
        start = getattr(self.hw.commands, "start", None)
        if callable(start):  # a schedule's time counts from when the policy takes over
            start(now + self.config.control.stand_up_s)
        log.info("runtime started: %d motors enabled", sum(len(b.motor_ids) for b in self.hw.legs))
        return True

    def _all_motors_answer(self, now: float) -> bool:
        missing = []
        for leg, bus in enumerate(self.hw.legs):
            try:
                answers = bus.probe()
            except BusError as exc:
                self.safety.trip(now, sf.CAN_ERROR, str(exc))
                return False
            missing += [f"{LEG_NAMES[leg]} ({bus.name}) motor {m}" for m, ok in answers.items() if not ok]
        if missing:
            self.safety.trip(now, sf.MOTOR_MISMATCH, "bundle motor ids do not answer: " + ", ".join(missing))
        return not missing

    def _configure_motors(self, now: float) -> bool:
        """Before anything is enabled: write control.torque_limit to every motor's limit_torque (type 18,
        RAM) and read it back (type 17); write can.motor_timeout_s as CAN_TIMEOUT (type 18) and read it
        back (type 9). A motor that keeps another value trips `motor_config`."""
        limit = float(self.config.control.torque_limit)
        c = self.config.can
        counts = c.motor_timeout_counts if c.motor_timeout_s > 0 else None
        if counts is None:
            log.warning("can.motor_timeout_s = 0: the motors' own CAN timeout is left as it is; a motor that "
                        "loses its bus keeps its last command")
        read: list[float] = []
        timeouts: list[int] = []
        kinds = {MotorFault: sf.MOTOR_FAULT, MotorTimeout: sf.MISSING_FEEDBACK, BusError: sf.CAN_ERROR}
        for leg, bus in enumerate(self.hw.legs):
            for m in bus.motor_ids:
                where = f"{LEG_NAMES[leg]} ({bus.name}) motor {m}"
                step = "limit_torque"
                try:
                    self._store_feedback(leg, bus.write_param(m, "limit_torque", limit))
                    value = float(bus.read_param(m, "limit_torque"))
                    if counts is not None:
                        step = "CAN_TIMEOUT"
                        self._store_feedback(leg, bus.write_config(m, "CAN_TIMEOUT", counts))
                        timeouts.append(int(bus.read_config(m, "CAN_TIMEOUT")))
                except (MotorFault, MotorTimeout, BusError) as exc:
                    hint = ("; the type-9 read-back is reverse-engineered (docs/robot.md, firmware notes): "
                            "can.motor_timeout_s = 0 runs without the motor-side timeout"
                            if step == "CAN_TIMEOUT" and isinstance(exc, MotorTimeout) else "")
                    self.safety.trip(now, kinds[type(exc)], f"setting {step} of {where}: {exc}{hint}")
                    return False
                if not abs(value - limit) <= 1e-3:
                    self.safety.trip(now, sf.MOTOR_CONFIG, f"{where} reads back limit_torque {value:g} N·m "
                                     f"after {limit:g} N·m was written")
                    return False
                if counts is not None and timeouts[-1] != counts:
                    self.safety.trip(now, sf.MOTOR_CONFIG, (
                        f"{where} reads back CAN_TIMEOUT {timeouts[-1]} after {counts} was written "
                        f"(can.motor_timeout_s {c.motor_timeout_s:g} s at can.timeout_unit_s {c.timeout_unit_s:g} s); "
                        f"some firmware ignores type-18 writes to the 0x20xx table: set CAN_TIMEOUT = {counts} "
                        "with the Xiaomi debugger, or set can.motor_timeout_s = 0 to run without it"))
                    return False
                read.append(value)
        self.torque_limit_read = read
        self.can_timeout_read = timeouts if counts is not None else None
        return True

    def _enable_all(self, now: float) -> bool:
        """Clear faults and enable every motor; if one fails, stop (type 4) every motor, those already
        enabled included, so none is left in run mode."""
        kinds = {MotorFault: sf.MOTOR_FAULT, MotorTimeout: sf.MISSING_FEEDBACK, BusError: sf.CAN_ERROR}
        where = "?"
        try:
            for leg, bus in enumerate(self.hw.legs):
                for m in bus.motor_ids:
                    where = f"{LEG_NAMES[leg]} ({bus.name}) motor {m}"
                    self._store_feedback(leg, bus.stop(m, clear_faults=True))
                    self._store_feedback(leg, bus.enable(m))
        except (MotorFault, MotorTimeout, BusError) as exc:
            self.safety.trip(now, kinds[type(exc)], f"enabling {where} failed: {exc}; stopping every motor")
            self._stop_all()
            return False
        return True

    def _stop_all(self) -> None:
        """Type 4 to every motor; the reply's mode is recorded. Failures are logged, never raised."""
        c = self.config.can
        for leg, bus in enumerate(self.hw.legs):
            for k, m in enumerate(bus.motor_ids):
                i = self._joint(leg, k)
                try:
                    self._store_feedback(leg, bus.stop(m))
                    self.stop_answered[i] = True
                except (MotorTimeout, MotorFault, BusError) as exc:
                    self.stop_answered[i] = False
                    last = _mode_name(self.mode[i])
                    fallback = (f"its own CAN timeout ({c.motor_timeout_s:g} s, read back at start) stops it"
                                if self.can_timeout_read is not None else
                                "no motor-side CAN timeout was set: it may still be enabled")
                    log.warning("stop %s motor %d: %s; last known mode %s; %s", bus.name, m, exc, last, fallback)

    def _hold(self, q: np.ndarray) -> list[dict[int, cg.OperationCommand]]:
        """Commands that hold joint positions `q` with the bundle's gains and no feed-forward."""
        return [{m: self._motor_command(i, q[i], self.kp[i], self.kd[i], 0.0)
                 for k, m in enumerate(bus.motor_ids) for i in [self._joint(leg, k)]}
                for leg, bus in enumerate(self.hw.legs)]

    # ----- bus rounds -------------------------------------------------------------------------
    def _exchange(self, now: float, commands: list[dict[int, cg.OperationCommand]],
                  check: bool = True) -> None:
        """Send on every bus, then collect every reply; record faults unless `check` is False."""
        sent = []
        for leg, bus in enumerate(self.hw.legs):
            try:
                bus.send_commands(commands[leg])
                sent.append(leg)
            except BusError as exc:
                if check:
                    self.safety.trip(now, sf.CAN_ERROR, str(exc))
        deadline = time.monotonic() + max((b.reply_timeout_s for b in self.hw.legs), default=0.0)
        for leg in sent:
            bus = self.hw.legs[leg]
            where = f"{LEG_NAMES[leg]} ({bus.name})"
            try:
                result = bus.collect_feedback(commands[leg].keys(), deadline)
            except BusError as exc:
                if check:
                    self.safety.trip(now, sf.CAN_ERROR, str(exc))
                continue
            for fb in result.feedback.values():
                self._store_feedback(leg, fb)
                if check:
                    self.safety.check_feedback(now, where, fb)
            if check:
                for m in commands[leg]:
                    answered = m in result.feedback
                    if not answered:
                        self.missed[self._joint(leg, bus.motor_ids.index(m))] += 1
                    self.safety.count_reply(now, where, leg, m, answered)
                for rep in result.fault_reports:
                    what = ", ".join(rep.names()) or hex(rep.fault_word)
                    detail = f"{where} fault report from {rep.source}/{rep.dest}: {what}"
                    self.safety.trip(now, sf.MOTOR_FAULT, detail)

    def _damp(self, now: float) -> None:
        """Damping commands to every motor; errors are logged, never raised."""
        kd = self.config.control.damping_kd
        cmds = [{m: sf.damping_command(kd, self.sign[self._joint(leg, k)]
                                       * (self.q[self._joint(leg, k)] - self.offset[self._joint(leg, k)]))
                 for k, m in enumerate(bus.motor_ids)} for leg, bus in enumerate(self.hw.legs)]
        self._exchange(now, cmds, check=False)
        self._last_cmds = cmds

    # ----- one period ---------------------------------------------------------------------
    def _sense(self, now: float) -> None:
        try:
            sample = self.hw.imu.read(now)
            quat, gyro = np.asarray(sample.quat_wxyz, float), np.asarray(sample.gyro, float)
            if not (np.all(np.isfinite(quat)) and np.all(np.isfinite(gyro))) or np.linalg.norm(quat) < 0.5:
                raise ImuError(f"IMU returned non-finite or degenerate data {quat}, {gyro}")
            self.gravity, self.yaw_rate = ob.gravity_in_body(np, quat), float(gyro[2])
            self.gyro = gyro
            self.monitor.imu(now, self.gravity, gyro)
        except ImuError as exc:
            self.safety.trip(now, sf.IMU_LOST, str(exc))
        try:
            self.command = self.hw.commands.current(now)
        except CommandLost as exc:
            self.safety.trip(now, sf.COMMAND_LOST, str(exc))
        power = self._poll_power(now)
        if power is not None:
            self.monitor.power(now, power.current_a, power.voltage_v)

    def _check_state(self, now: float) -> None:
        """The joints' range and tracking, on this period's fresh feedback."""
        self.monitor.joints(now, self.q)
        if self.target is not None and not self.safety.tripped:
            self.monitor.tracking(now, self.q, self.target)
        self.monitor.peaks["temperature_c"] = max(self.monitor.peaks.get("temperature_c", 0.0),
                                                  float(self.temperature.max()))

    def _decide(self, now: float) -> None:
        command = np.array(self.command.as_tuple())
        step = ob.step_observation(np, self.design, command, self.gravity, self.yaw_rate, self.q,
                                   self.standing, self.action, self.config.observation)
        self.history = (ob.fill_history(np, step, self.config.observation.history) if self.history is None
                        else ob.push_history(np, self.history, step))
        # a start time of 0.0 is a time (the simulated clock starts there): test for None, not falsy
        elapsed = now - (now if self.t_start is None else self.t_start)
        ramp = self.config.control.stand_up_s
        if elapsed < ramp:
            alpha = elapsed / ramp
            self.q_des = np.clip((1 - alpha) * self.q_start + alpha * self.standing, self.lower, self.upper)
        else:
            action = self._run_policy(now)
            if action is None:
                return  # tripped; the raw output never enters self.action (the next observation)
            self.action = action
            self.q_des = np.clip(self.standing + self.scale * action, self.lower, self.upper)
        s = self.config.spring
        ff = spring_feedforward(np, self.q, self.core[3], self.core[4], s.gain, s.c_s)
        lim = self.config.control.torque_limit
        self.tau_ff = np.clip(ff, -lim, lim)

    def _run_policy(self, now: float) -> np.ndarray | None:
        """The policy's action, or None after tripping `policy_output` (it raised, or returned
        something other than 12 finite numbers in [-1, 1])."""
        try:
            action = np.asarray(self.policy(ob.flat(self.history)), dtype=float)
        except Exception as exc:  # any failure of the model is a fault, reported in one line
            self.safety.trip(now, sf.POLICY_OUTPUT, f"policy raised {type(exc).__name__}: {exc}")
            return None
        if action.shape != (ob.NUM_JOINTS,) or not np.all(np.isfinite(action)):
            text = np.array2string(action.reshape(-1)[:16], precision=3, threshold=16)
            self.safety.trip(now, sf.POLICY_OUTPUT,
                             f"policy output (shape {action.shape}) {text} is not 12 finite numbers")
            return None
        if np.max(np.abs(action)) > 1.0 + 1e-6:
            worst = int(np.argmax(np.abs(action)))
            self.safety.trip(now, sf.POLICY_OUTPUT, f"policy output {action[worst]:.4g} at actuator "
                             f"{ob.ACTUATOR_NAMES[worst]} is outside [-1, 1]")
            return None
        return action

    def _commands(self) -> list[dict[int, cg.OperationCommand]]:
        return [{m: self._motor_command(i, self.q_des[i], self.kp[i], self.kd[i], self.tau_ff[i])
                 for k, m in enumerate(bus.motor_ids) for i in [self._joint(leg, k)]}
                for leg, bus in enumerate(self.hw.legs)]

    def tick(self) -> None:
        """One control period."""
        now = self.clock.now()
        wall = time.perf_counter()
        self._power_polled, self._power_sample = False, None
        if not self.safety.tripped:
            self._exchange(now, self._last_cmds)  # fresh feedback
        if not self.safety.tripped:
            self._sense(now)
        if not self.safety.tripped:
            self._check_state(now)
        if not self.safety.tripped:
            self._decide(now)
        if not self.safety.tripped:
            cmds = self._commands()
            self._exchange(now, cmds)
            self._last_cmds = cmds
            self.target = self.q_des.copy()
        if self.safety.tripped:
            self._damp(now)
        self.ticks += 1
        self.loop_ms.append((time.perf_counter() - wall) * 1e3)
        self._record(now)

    def _poll_power(self, now: float):
        """`_read_power` once per period (in `_sense`, or in `_record` after a trip)."""
        if not self._power_polled:
            self._power_polled, self._power_sample = True, self._read_power(now)
        return self._power_sample

    def _read_power(self, now: float):
        """Query the power board at the telemetry rate; a failed read is logged (the board is optional:
        energy and the board_power trip need it)."""
        if self.hw.power is None or (self._next_power is not None and now < self._next_power - 1e-9):
            return None
        base = now if self._next_power is None else self._next_power
        self._next_power = max(base + 1.0 / self.config.telemetry.rate_hz, now)
        try:
            return self.hw.power.read()
        except PowerBoardError as exc:
            log.warning("power board: %s", exc)
            return None

    def _record(self, now: float) -> None:
        power = self._poll_power(now)
        tel = self.hw.telemetry
        if tel is None or not tel.wants_sample(now):
            return
        reason = self.safety.reason
        tel.offer(now, {
            "t": round(now, 4), "state": "damping" if self.safety.tripped else "running",
            "reason": None if reason is None else f"{reason.kind}: {reason.detail}",
            "cmd": list(self.command.as_tuple()), "q": self.q.round(4).tolist(),
            "qd": self.qd.round(3).tolist(),
            "tau": self.tau.round(3).tolist(), "q_des": self.q_des.round(4).tolist(),
            "tau_ff": self.tau_ff.round(3).tolist(), "temp": self.temperature.round(1).tolist(),
            "gravity": self.gravity.round(4).tolist(), "yaw_rate": round(self.yaw_rate, 4),
            "energy_wh": None if self.hw.power is None else round(self.hw.power.energy.total_wh, 6),
            "voltage": None if power is None else power.voltage_v,
            "current": None if power is None else power.current_a,
            "loop_ms": round(self.loop_ms[-1], 3) if self.loop_ms else None,
            "missed": self.missed.tolist(), "mode": self.mode.tolist(),
            "error_frames": sum(b.error_frames for b in self.hw.legs),
            "dropped_frames": sum(b.dropped_frames for b in self.hw.legs),
        })

    # ----- the loop -------------------------------------------------------------------------
    def run(self, duration_s: float | None = None, stop: threading.Event | None = None,
            stop_after_trip_s: float | None = None, shutdown: bool = True) -> RunReport:
        """Start (unless started) and run until `duration_s`, a finished schedule, `stop`, or
        `stop_after_trip_s` of damping; then (if `shutdown`) damp and stop the motors."""
        if not self.started and not self.safety.tripped and not self.start():
            return self.report(0.0)
        t0 = next_t = self.clock.now()
        damped_enough = False
        try:
            while True:
                self.clock.sleep_until(next_t)
                now = self.clock.now()
                if duration_s is not None and now - t0 >= duration_s - 1e-9:
                    break
                if stop is not None and stop.is_set():
                    break
                if not self.safety.tripped and self.hw.commands.finished(now):
                    break
                reason = self.safety.reason
                if reason and stop_after_trip_s is not None and now - reason.time >= stop_after_trip_s - 1e-9:
                    damped_enough = True
                    break
                self.tick()
                next_t += self.period
                if not self.clock.simulated and self.clock.now() > next_t:
                    self.overruns += 1
                    next_t = self.clock.now()
        finally:
            duration = self.clock.now() - t0
            if shutdown:
                self.shutdown(damp_s=0.0 if damped_enough else 1.0)
        return self.report(duration)

    def shutdown(self, damp_s: float = 1.0) -> None:
        """Damp for `damp_s` (the robot sits down slowly), stop every motor (type 4), flush telemetry.
        Errors are logged, never raised."""
        t_end = self.clock.now() + damp_s
        while self.started and self.clock.now() < t_end - 1e-9:
            self._damp(self.clock.now())
            self.clock.sleep_until(self.clock.now() + self.period)
        self._stop_all()
        if self.hw.telemetry is not None:
            self.hw.telemetry.flush()

    def report(self, duration_s: float) -> RunReport:
        ms = np.array(self.loop_ms) if self.loop_ms else np.zeros(1)
        return RunReport(
            started=self.started, ticks=self.ticks, duration_s=duration_s, trips=list(self.safety.trips),
            loop_ms_p50=float(np.percentile(ms, 50)), loop_ms_p99=float(np.percentile(ms, 99)),
            loop_ms_max=float(ms.max()), overruns=self.overruns,
            energy_wh=None if self.hw.power is None else self.hw.power.energy.total_wh,
            commands_refused=int(getattr(self.hw.commands, "refused", 0)),
            missed_replies={f"{LEG_NAMES[leg]} ({bus.name}) motor {m}": int(self.missed[self._joint(leg, k)])
                            for leg, bus in enumerate(self.hw.legs) for k, m in enumerate(bus.motor_ids)
                            if self.missed[self._joint(leg, k)]},
            can={bus.name: dict(getattr(bus, "counters", {})) for bus in self.hw.legs},
            torque_limit_nm=self.torque_limit_read,
            can_timeout_counts=self.can_timeout_read,
            can_timeout_s=self.config.can.motor_timeout_s if self.can_timeout_read is not None else 0.0,
            motors={f"{LEG_NAMES[leg]} ({bus.name}) motor {m}": {
                "mode": _mode_name(self.mode[i]),
                "t": None if np.isnan(self.mode_t[i]) else round(float(self.mode_t[i]), 4),
                "stop_answered": bool(self.stop_answered[i])}
                for leg, bus in enumerate(self.hw.legs) for k, m in enumerate(bus.motor_ids)
                for i in [self._joint(leg, k)]},
            peaks={k: round(float(v), 4) for k, v in self.monitor.peaks.items() if np.isfinite(v)},
        )


def _mode_name(mode: int) -> str:
    """A type-2 mode as a word; -1 (never heard) is unknown."""
    try:
        return cg.Mode(int(mode)).name.lower()
    except ValueError:
        return "unknown"
