"""Emulated CyberGear motors on python-can's `virtual` interface (same process, one channel per leg).

The emulator speaks the protocol of `robot.cybergear` from the motor side: it validates each frame
(extended id, DLC 8), answers with one reply per request (type 2 feedback, type 0 uid, type 17
parameter), keeps each motor's enable state, mode, zero and parameters, and hands the latched
operation-control targets to a pluggable `Plant`. Faults are injected for tests: status fault bits,
over-temperature, a motor that stops answering, an unsolicited type-21 fault report.

As strict as a motor, and it never dies: a frame a motor would not act on (a standard id, a remote,
error or FD frame, a frame with DLC < 8, an unknown type, an out-of-range parameter value, an
unknown parameter, a type 7 to an out-of-range or taken id) gets no reply or changes nothing, is
counted in `invalid_frames`/`refused_writes`, and the next request is answered as usual; a serving
thread never exits on a frame or a bus error, only on `stop()`. Every type-18 write is answered with
type-2 feedback (the manual's reply), also a refused one and one to an unknown index. The one exception
to DLC 8 is the type-0 id probe, answered at any DLC (third-party drivers send it with DLC 1). Replies
go to the host id the request carried in bits 15..8 (type 1 carries the torque there, so its reply goes
to `host_id`, the CAN_MASTER); type 20 stops the motor like type 4. Both are unconfirmed firmware
behaviour (docs/robot.md, firmware notes). Each motor has a fixed 64-bit MCU UID that does not change
with its CAN id.

The firmware's own protections are modelled: the debugger-table CAN_TIMEOUT (0x200C, read with type 9,
written with type 18): a running motor that hears no frame addressed to it for that long drops to
reset mode by itself, its command dropped; and the winding temperature, heated by the copper loss
(τ/K_T)²·R through a first-order thermal model (`THERMAL_*` below), reported in type 2 and setting the
over-temperature fault bit at motorOverTemp (80 °C).

Physics (and the CAN timeout and temperatures) advance only in `advance(dt)` (driven by a simulated
clock), so a run is reproducible;
replies use the state at the moment the request is handled. Each bus is served by its own thread
(`start`/`stop`), or synchronously with `process_pending` in low-level tests.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import threading
from typing import Sequence

import can
import numpy as np

from robot import cybergear as cg
from robot import cybergear_params as cgp
from robot.plant import AMBIENT_C, JointTargets, Plant

log = logging.getLogger(__name__)

EMERGENCY_STOP = 20  # reverse-engineered type 20 [GR], handled like type 4 (unconfirmed)
# Data bytes a request needs before the motor can act on it (shorter frames get no reply).
# The manual sends DLC 8 always; only the type-0 id probe is answered at any DLC (third-party drivers
# send it with DLC 1, and a probe changes nothing).
_PAYLOAD_BYTES = {int(t): 8 for t in (cg.CommType.OPERATION, cg.CommType.ENABLE, cg.CommType.STOP,
                                      cg.CommType.SET_ZERO, cg.CommType.SET_CAN_ID, cg.CommType.READ_CONFIG,
                                      cg.CommType.READ_PARAM, cg.CommType.WRITE_PARAM, cg.CommType.SET_BITRATE,
                                      EMERGENCY_STOP)}
_PAYLOAD_BYTES[int(cg.CommType.GET_ID)] = 0
_RUN_MODES = (0, 1, 2, 3, 4, 7)  # 4 (return to zero) and 7 (quick move) per [GR] only
OVER_TEMP_LIMIT_C = 80.0  # firmware default motorOverTemp (800 = 80.0 °C)
# CAN_TIMEOUT (0x200C) counts in units the manual does not give: python-cybergear's set_watchdog_timeout
# takes milliseconds [GR] (unconfirmed there: its writes had no effect). The emulator follows it; the
# runtime's deploy.toml can.timeout_unit_s must match the motor's (docs/robot.md: how to measure it).
CAN_TIMEOUT_UNIT_S = 0.001
# Motor thermal model, first order: C·dT/dt = P − (T − T_ambient)/R_th, P = (τ/K_T)²·R (copper loss of
# Eq. 4). Datasheet (HARDWARE.md §2, manual §1.3.15: 25 °C ambient, winding limit 120 °C): rated 4 N·m
# continuous gives R_th = 95 K / ((4/0.87)²·0.45 W) = 10 K/W; 12 N·m for 28 s then gives τ = 238 s.
# One pole through those two points reaches the limit sooner than the datasheet's overload curve at
# every torque between (8 N·m: 68 s instead of 160 s), so it errs on the hot side.
THERMAL_RESISTANCE_K_PER_W = 10.0
THERMAL_TIME_CONSTANT_S = 240.0
TORQUE_CONSTANT = 0.87  # N·m/A rms
LINE_RESISTANCE_OHM = 0.45
_DAMPING_KP = 1e-6
_DEFAULT_PARAMS = {
    "run_mode": 0, "iq_ref": 0.0, "spd_ref": 0.0, "limit_torque": 12.0, "cur_kp": 0.125, "cur_ki": 0.0158,
    "cur_filt_gain": 0.1, "loc_ref": 0.0, "limit_spd": 2.0, "limit_cur": 23.0, "mechPos": 0.0, "iqf": 0.0,
    "mechVel": 0.0, "VBUS": 24.0, "rotation": 0, "loc_kp": 30.0, "spd_kp": 1.0, "spd_ki": 0.002,
}
# debugger-table entries kept in the motor's flash (manual §3.3.3 defaults); CAN_ID is the motor id
_DEFAULT_CONFIG = {"CAN_MASTER": 0, "CAN_TIMEOUT": 0, "motorOverTemp": 800, "overTempTime": 20000}


def fixed_uid(joint: int) -> bytes:
    """A 64-bit MCU UID for the emulated motor at `joint` (actuator order): fixed by which motor it is,
    never by its CAN id, like a real MCU's (the same in every emulated robot)."""
    return hashlib.blake2b(f"dogger-emulated-cybergear/{joint}".encode(), digest_size=8).digest()


@dataclasses.dataclass
class EmulatedMotor:
    """One motor's firmware state. `sign`/`offset` map motor to joint: q_joint = sign·p_raw + offset."""

    motor_id: int
    leg: int
    joint: int
    sign: float = 1.0
    offset: float = 0.0
    mode: int = cg.Mode.RESET
    zero: float = 0.0  # raw (shaft) position that reads as 0
    command: cg.OperationCommand | None = None
    params: dict = dataclasses.field(default_factory=lambda: dict(_DEFAULT_PARAMS))
    injected_faults: int = 0
    silent: bool = False
    temperature_override_c: float | None = None
    frames_received: int = 0
    replies_sent: int = 0
    damped_since: float | None = None  # sim time of the first damping command (Kp = 0, τ = 0)
    enabled_at: float | None = None
    enable_fault_bits: int = 0  # injected: the motor refuses to enter run mode with these status bits
    frozen_params: set = dataclasses.field(default_factory=set)  # injected: writes to these are ignored
    drop_every: int = 0  # injected: every n-th request gets no reply (an intermittent motor)
    uid: bytes = bytes(8)  # the MCU's, fixed (see `fixed_uid`)
    config: dict = dataclasses.field(default_factory=lambda: dict(_DEFAULT_CONFIG))  # debugger table
    last_heard: float = 0.0  # sim time of the last frame addressed to it that it acted on
    timed_out_at: float | None = None  # sim time its own CAN timeout dropped it to reset mode
    temperature_c: float = AMBIENT_C  # the thermal model's winding temperature

    @property
    def can_timeout_s(self) -> float:
        """CAN_TIMEOUT in seconds (0: off), at `CAN_TIMEOUT_UNIT_S` per count."""
        return float(self.config["CAN_TIMEOUT"]) * CAN_TIMEOUT_UNIT_S

    @property
    def over_temp_limit_c(self) -> float:
        return float(self.config["motorOverTemp"]) / 10.0

    @property
    def enabled(self) -> bool:
        return self.mode == cg.Mode.RUN


class EmulatedRobot:
    """Twelve emulated motors on four virtual buses, backed by one `Plant`.

    Args:
      plant: the physics (joint coordinates, actuator order 3*leg + joint).
      channels: one virtual channel name per leg.
      motor_ids: motor ids per leg, in joint order.
      host_id: where feedback goes (the motors' CAN_MASTER).
      ranges: field ranges (position range per firmware).
      signs: per joint, +1/-1 mounting direction (joint = sign·motor + offset).
      offsets: per joint, joint angle at motor zero, rad.
      ambient_c: ambient (and starting) temperature of the thermal model, °C.
      can_timeout: CAN_TIMEOUT in every motor's flash (as set with the Xiaomi debugger), counts.
      ignore_config_writes: type-18 writes to debugger-table entries are answered but have no effect,
        as [GR] found on its motors (HARDWARE.md §1.5).
    """

    def __init__(self, plant: Plant, channels: Sequence[str], motor_ids: Sequence[Sequence[int]], *,
                 host_id: int = cg.DEFAULT_HOST_ID, ranges: cg.Ranges = cg.DEFAULT_RANGES,
                 signs: Sequence[float] | None = None, offsets: Sequence[float] | None = None,
                 ambient_c: float = AMBIENT_C, can_timeout: int = 0, ignore_config_writes: bool = False) -> None:
        if len(channels) != len(motor_ids):
            raise ValueError(f"{len(channels)} channels but {len(motor_ids)} motor-id lists")
        n = sum(len(ids) for ids in motor_ids)
        if n != plant.num_joints:
            raise ValueError(f"{n} motors but the plant has {plant.num_joints} joints")
        signs = np.ones(n) if signs is None else np.asarray(signs, dtype=float)
        offsets = np.zeros(n) if offsets is None else np.asarray(offsets, dtype=float)
        self.plant = plant
        self.host_id = host_id
        self.ranges = ranges
        self.channels = tuple(channels)
        self.motors: list[list[EmulatedMotor]] = []
        index = 0
        for leg, ids in enumerate(motor_ids):
            if len(set(ids)) != len(ids):
                raise ValueError(f"leg {leg}: motor ids {list(ids)} repeat an id on one bus")
            row = []
            for j, m in enumerate(ids):
                cg.check_motor_id(m)
                motor = EmulatedMotor(m, leg, index, float(signs[index]), float(offsets[index]),
                                      uid=fixed_uid(index), temperature_c=float(ambient_c))
                motor.config["CAN_TIMEOUT"] = int(can_timeout)
                row.append(motor)
                index += 1
            self.motors.append(row)
        self.buses = [can.Bus(interface="virtual", channel=ch, receive_own_messages=False) for ch in channels]
        self.ambient_c = float(ambient_c)
        self.ignore_config_writes = ignore_config_writes
        self.invalid_frames = 0
        self.refused_writes = 0
        self.handler_errors = 0
        self.time = 0.0
        self._lock = threading.RLock()
        self._threads: list[threading.Thread] = []
        self._running = threading.Event()

    # ----- lifecycle ------------------------------------------------------------------------
    def start(self) -> "EmulatedRobot":
        """Serve every bus from its own daemon thread."""
        self._running.set()
        for leg in range(len(self.buses)):
            t = threading.Thread(target=self._serve, args=(leg,), name=f"emulator-{self.channels[leg]}",
                                 daemon=True)
            t.start()
            self._threads.append(t)
        return self

    def stop(self) -> None:
        """Stop the threads and close the buses."""
        self._running.clear()
        for t in self._threads:
            t.join(timeout=1.0)
        self._threads.clear()
        for bus in self.buses:
            bus.shutdown()

    def __enter__(self) -> "EmulatedRobot":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _serve(self, leg: int) -> None:
        """Answer frames until `stop()`; no frame and no bus error ends the thread."""
        bus = self.buses[leg]
        while self._running.is_set():
            try:
                msg = bus.recv(0.02)
            except can.CanError as exc:
                if not self._running.is_set():
                    return
                log.warning("emulator %s: receive failed: %s", self.channels[leg], exc)
                self._running.wait(0.01)
                continue
            if msg is not None:
                self._handle_safely(leg, msg)

    def _handle_safely(self, leg: int, msg: can.Message) -> None:
        try:
            self.handle(leg, msg)
        except Exception as exc:  # a bug on one frame costs that reply, never the thread
            self.handler_errors += 1
            log.error("emulator %s: frame %s not handled: %s: %s", self.channels[leg], msg,
                      type(exc).__name__, exc)

    def process_pending(self) -> int:
        """Handle every frame already waiting on every bus (for tests without threads)."""
        count = 0
        for leg, bus in enumerate(self.buses):
            while (msg := bus.recv(0.0)) is not None:
                self._handle_safely(leg, msg)
                count += 1
        return count

    # ----- access and fault injection ----------------------------------------------------------
    def motor(self, motor_id: int, leg: int | None = None) -> EmulatedMotor:
        """A motor by id (and leg, where ids repeat across buses)."""
        for row in self.motors if leg is None else [self.motors[leg]]:
            for m in row:
                if m.motor_id == motor_id:
                    return m
        raise KeyError(f"no emulated motor {motor_id}" + ("" if leg is None else f" on leg {leg}"))

    def all_motors(self) -> list[EmulatedMotor]:
        return [m for row in self.motors for m in row]

    def inject_fault(self, motor_id: int, bits: int, leg: int | None = None) -> None:
        """Set type-2 status fault bits (cg.FAULT_*) until a stop with clear-faults."""
        with self._lock:
            self.motor(motor_id, leg).injected_faults |= bits

    def fail_enable(self, motor_id: int, bits: int = cg.FAULT_NOT_CALIBRATED, leg: int | None = None) -> None:
        """Make a motor refuse type 3: it stays in reset mode and answers with `bits` set."""
        with self._lock:
            self.motor(motor_id, leg).enable_fault_bits = bits

    def freeze_param(self, motor_id: int, name: str, leg: int | None = None) -> None:
        """Make a motor ignore writes to parameter `name` (the read-back shows the old value)."""
        with self._lock:
            self.motor(motor_id, leg).frozen_params.add(name)

    def set_silent(self, motor_id: int, silent: bool = True, leg: int | None = None) -> None:
        """Make a motor stop answering (a cut cable, a dead driver)."""
        with self._lock:
            self.motor(motor_id, leg).silent = silent

    def set_intermittent(self, motor_id: int, every: int, leg: int | None = None) -> None:
        """From now on every `every`-th request to the motor goes unanswered (0: all answered)."""
        with self._lock:
            m = self.motor(motor_id, leg)
            m.drop_every, m.frames_received = int(every), 0

    def set_temperature(self, motor_id: int, celsius: float | None, leg: int | None = None) -> None:
        """Override the reported temperature; at >= 80 °C the firmware sets its over-temp bit."""
        with self._lock:
            self.motor(motor_id, leg).temperature_override_c = celsius

    def set_winding_temperature(self, motor_id: int, celsius: float, leg: int | None = None) -> None:
        """Set the thermal model's state (a motor still hot from an earlier run); it heats on from there."""
        with self._lock:
            self.motor(motor_id, leg).temperature_c = float(celsius)

    def send_fault_report(self, motor_id: int, fault_word: int, leg: int | None = None) -> None:
        """An unsolicited type-21 frame from the motor (motor id in bits 15..8, dest the host)."""
        m = self.motor(motor_id, leg)
        frame = cgp.encode_fault_report(m.motor_id, self.host_id, fault_word)
        self._send(m.leg, frame)

    # ----- physics ------------------------------------------------------------------------
    def joint_targets(self) -> JointTargets:
        """The latched motor commands in joint coordinates (zeros for disabled motors)."""
        t = JointTargets.zeros(self.plant.num_joints)
        for m in self.all_motors():
            c = m.command
            if not m.enabled or c is None:
                continue
            i = m.joint
            t.position[i] = m.sign * (c.position + m.zero) + m.offset
            t.velocity[i] = m.sign * c.velocity
            t.kp[i], t.kd[i] = c.kp, c.kd
            t.torque[i] = m.sign * c.torque
        return t

    def advance(self, dt: float) -> None:
        """Step the plant by `dt` seconds of simulated time under the latched commands.

        First each running motor whose CAN timeout has passed since the last frame it heard drops to
        reset mode (the frames of a control period arrive at its start, so with a timeout that is a
        whole number of periods this is the moment it expires; otherwise up to `dt` later). Then the
        plant steps, and the motors' winding temperatures follow the copper loss of their torque.
        """
        with self._lock:
            self._check_can_timeouts()
            self.plant.apply(self.joint_targets())
            self.plant.step(dt)
            self.time += dt
            self._heat(np.abs(self.plant.state().torque), dt)

    def _check_can_timeouts(self) -> None:
        for m in self.all_motors():
            limit = m.can_timeout_s
            if m.enabled and limit > 0 and self.time - m.last_heard >= limit - 1e-9:
                m.mode, m.command, m.timed_out_at = cg.Mode.RESET, None, self.time
                log.warning("emulator: motor %d heard nothing for %.3f s (CAN_TIMEOUT %d): reset mode",
                            m.motor_id, self.time - m.last_heard, m.config["CAN_TIMEOUT"])

    def _heat(self, torque: np.ndarray, dt: float) -> None:
        """Exact step of the first-order thermal model over `dt` at constant copper loss."""
        decay = math.exp(-dt / THERMAL_TIME_CONSTANT_S)
        for m in self.all_motors():
            loss = (float(torque[m.joint]) / TORQUE_CONSTANT) ** 2 * LINE_RESISTANCE_OHM
            steady = self.ambient_c + THERMAL_RESISTANCE_K_PER_W * loss
            m.temperature_c = steady + (m.temperature_c - steady) * decay

    # ----- protocol --------------------------------------------------------------------------
    def _send(self, leg: int, frame: cg.Frame) -> None:
        msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=True)
        try:
            self.buses[leg].send(msg)
        except can.CanError as exc:
            log.warning("emulator %s: send failed: %s", self.channels[leg], exc)

    def _feedback(self, m: EmulatedMotor, host_id: int | None = None) -> cg.Frame:
        st = self.plant.state()
        i = m.joint
        temp = m.temperature_c if m.temperature_override_c is None else m.temperature_override_c
        faults = (m.injected_faults | m.enable_fault_bits
                  | (cg.FAULT_OVER_TEMP if temp >= m.over_temp_limit_c else 0))
        fb = cg.Feedback(
            motor_id=m.motor_id, host_id=self.host_id if host_id is None else host_id, mode=int(m.mode),
            faults=cg.FaultFlags.from_bits(faults),
            position=(st.q[i] - m.offset) / m.sign - m.zero, velocity=st.qd[i] / m.sign,
            torque=st.torque[i] / m.sign, temperature_c=temp,
        )
        return cg.encode_feedback(fb, self.ranges)

    def _invalid(self, leg: int, why: str, msg: can.Message) -> None:
        self.invalid_frames += 1
        log.debug("emulator %s: %s: %s", self.channels[leg], why, msg)

    def handle(self, leg: int, msg: can.Message) -> None:
        """Validate and answer one received frame (at most one reply)."""
        if not msg.is_extended_id or msg.is_error_frame or msg.is_remote_frame or msg.is_fd:
            self._invalid(leg, "not a classical extended data frame", msg)
            return
        comm_type, data2, dest = cg.split_id(msg.arbitration_id)
        data = bytes(msg.data)[:msg.dlc]
        need = _PAYLOAD_BYTES.get(comm_type)
        if need is None:
            self._invalid(leg, f"unknown communication type {comm_type}", msg)
            return
        if len(data) < need:
            self._invalid(leg, f"type {comm_type} needs {need} data bytes, got {len(data)}", msg)
            return
        frame = cg.Frame(msg.arbitration_id, (data + bytes(8))[:8])
        with self._lock:
            try:
                m = self.motor(dest, leg)
            except KeyError:
                return  # not addressed to a motor on this bus
            m.frames_received += 1
            if m.silent or (m.drop_every and m.frames_received % m.drop_every == 0):
                return  # a motor that lost its bus hears nothing
            m.last_heard = self.time
            # replies go to the host id of the request (bits 15..8); type 1 carries torque there
            host = self.host_id if comm_type == cg.CommType.OPERATION else data2 & 0xFF
            if host == cg.UID_REPLY_DEST:
                host = self.host_id
            reply = self._dispatch(leg, m, comm_type, frame, host)
            if reply is not None:
                m.replies_sent += 1
                self._send(leg, reply)

    def _dispatch(self, leg: int, m: EmulatedMotor, comm_type: int, frame: cg.Frame,
                  host: int) -> cg.Frame | None:
        if comm_type == cg.CommType.GET_ID:
            return cg.encode_uid_reply(m.motor_id, m.uid)
        if comm_type == cg.CommType.OPERATION:
            self._operate(m, cg.decode_operation(frame, self.ranges)[1])
        elif comm_type == cg.CommType.ENABLE:
            if not m.enabled and not m.enable_fault_bits:
                m.mode, m.enabled_at, m.damped_since = cg.Mode.RUN, self.time, None
        elif comm_type in (cg.CommType.STOP, EMERGENCY_STOP):
            m.mode, m.command = cg.Mode.RESET, None
            if comm_type == cg.CommType.STOP and frame.data[0] == 1:
                m.injected_faults = 0
        elif comm_type == cg.CommType.SET_ZERO:
            if frame.data[0] == 1:
                st = self.plant.state()
                m.zero = (st.q[m.joint] - m.offset) / m.sign
        elif comm_type in (cg.CommType.READ_PARAM, cg.CommType.WRITE_PARAM, cg.CommType.READ_CONFIG):
            return self._param(m, comm_type, frame, host)
        elif comm_type == cg.CommType.SET_CAN_ID:
            new_id = (frame.arbitration_id >> 16) & 0xFF
            taken = any(o.motor_id == new_id for o in self.motors[leg] if o is not m)
            if new_id > cg.MAX_MOTOR_ID or taken:
                self.refused_writes += 1
                log.warning("emulator %s: motor %d: CAN id %d refused (%s)", self.channels[leg], m.motor_id,
                            new_id, "taken on this bus" if taken else f"outside 0..{cg.MAX_MOTOR_ID}")
                return None
            m.motor_id = new_id
            return cg.encode_uid_reply(m.motor_id, m.uid)
        elif comm_type == cg.CommType.SET_BITRATE:
            return cg.encode_uid_reply(m.motor_id, m.uid)
        else:
            return None
        return self._feedback(m, host)

    def _operate(self, m: EmulatedMotor, cmd: cg.OperationCommand) -> None:
        if not m.enabled:
            return
        m.command = cmd
        damping = cmd.kp < _DAMPING_KP and abs(cmd.torque) < 2 * self.ranges.torque / 65535
        if damping and m.damped_since is None:
            m.damped_since = self.time
        elif not damping:
            m.damped_since = None

    def _param(self, m: EmulatedMotor, comm_type: int, frame: cg.Frame, host: int) -> cg.Frame | None:
        _host, _motor, index, raw = cgp.decode_param_request(frame)
        if comm_type == cg.CommType.READ_CONFIG:
            p = cgp.CONFIG_PARAMS_BY_INDEX.get(index)
            if p is None:  # a string, or an entry not modelled here
                self.invalid_frames += 1
                log.info("emulator: motor %d: debugger entry %#06x not modelled, no reply", m.motor_id, index)
                return None
            return cgp.encode_config_reply(m.motor_id, host, p, self._config_value(m, p))
        if comm_type == cg.CommType.READ_PARAM:
            p = cgp.PARAMS_BY_INDEX.get(index)
            if p is None:  # type 17 is documented for the 0x70xx table only
                self.invalid_frames += 1
                log.info("emulator: motor %d: unknown parameter %#06x, no reply", m.motor_id, index)
                return None
            return cgp.encode_param_reply(m.motor_id, host, p, self._param_value(m, p))
        p = cgp.PARAMS_BY_INDEX.get(index) or cgp.CONFIG_PARAMS_BY_INDEX.get(index)
        if p is None:  # the manual answers type 18 with type 2; nothing to change
            self.refused_writes += 1
            log.info("emulator: motor %d: write to unknown parameter %#06x refused", m.motor_id, index)
            return self._feedback(m, host)
        config = p.index in cgp.CONFIG_PARAMS_BY_INDEX
        value = p.unpack(raw)
        why = None
        if not p.writable:
            why = "read-only"
        elif p.name == "run_mode" and m.enabled:
            why = "run mode changes only while stopped"
        elif p.name == "run_mode" and value not in _RUN_MODES:
            why = f"run mode {value} unknown"
        elif isinstance(value, float) and not math.isfinite(value):
            why = "not finite"
        elif p.low is not None and p.high is not None and not p.low <= value <= p.high:
            why = f"outside [{p.low}, {p.high}]"
        elif p.name in m.frozen_params:
            why = "ignored (injected)"
        elif config and self.ignore_config_writes:
            why = "ignored (debugger-table writes have no effect on this firmware [GR])"
        if why is None:
            (m.config if config else m.params)[p.name] = value
        else:
            self.refused_writes += 1
            log.info("emulator: motor %d: write %s = %r refused: %s", m.motor_id, p.name, value, why)
        return self._feedback(m, host)

    def _config_value(self, m: EmulatedMotor, p: cgp.Param) -> float | int:
        return m.motor_id if p.name == "CAN_ID" else m.config[p.name]

    def _param_value(self, m: EmulatedMotor, p: cgp.Param) -> float | int:
        st = self.plant.state()
        live = {"mechPos": (st.q[m.joint] - m.offset) / m.sign - m.zero, "mechVel": st.qd[m.joint] / m.sign,
                "iqf": st.torque[m.joint] / 0.87}
        return float(live[p.name]) if p.name in live else m.params[p.name]
