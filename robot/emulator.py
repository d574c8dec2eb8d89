"""Emulated CyberGear motors on python-can's `virtual` interface (same process, one channel per leg).

The emulator speaks the protocol of `robot.cybergear` from the motor side: it validates each frame
(extended id, DLC 8), answers with one reply per request (type 2 feedback, type 0 uid, type 17
parameter), keeps each motor's enable state, mode, zero and parameters, and hands the latched
operation-control targets to a pluggable `Plant`. Faults are injected for tests: status fault bits,
over-temperature, a motor that stops answering, an unsolicited type-21 fault report.

Physics advances only in `advance(dt)` (driven by a simulated clock), so a run is reproducible;
replies use the state at the moment the request is handled. Each bus is served by its own thread
(`start`/`stop`), or synchronously with `process_pending` in low-level tests.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
from typing import Sequence

import can
import numpy as np

from robot import cybergear as cg
from robot import cybergear_params as cgp
from robot.plant import JointTargets, Plant

log = logging.getLogger(__name__)

OVER_TEMP_LIMIT_C = 80.0  # firmware default motorOverTemp
_DAMPING_KP = 1e-6
_DEFAULT_PARAMS = {
    "run_mode": 0, "iq_ref": 0.0, "spd_ref": 0.0, "limit_torque": 12.0, "cur_kp": 0.125, "cur_ki": 0.0158,
    "cur_filt_gain": 0.1, "loc_ref": 0.0, "limit_spd": 2.0, "limit_cur": 23.0, "mechPos": 0.0, "iqf": 0.0,
    "mechVel": 0.0, "VBUS": 24.0, "rotation": 0, "loc_kp": 30.0, "spd_kp": 1.0, "spd_ki": 0.002,
}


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

    @property
    def uid(self) -> bytes:
        return bytes([0xC6, 0xB0, 0x00, self.leg, self.joint, 0x10, 0x20, self.motor_id])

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
    """

    def __init__(self, plant: Plant, channels: Sequence[str], motor_ids: Sequence[Sequence[int]], *,
                 host_id: int = cg.DEFAULT_HOST_ID, ranges: cg.Ranges = cg.DEFAULT_RANGES,
                 signs: Sequence[float] | None = None, offsets: Sequence[float] | None = None) -> None:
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
            row = []
            for j, m in enumerate(ids):
                cg.check_motor_id(m)
                row.append(EmulatedMotor(m, leg, index, float(signs[index]), float(offsets[index])))
                index += 1
            self.motors.append(row)
        self.buses = [can.Bus(interface="virtual", channel=ch, receive_own_messages=False) for ch in channels]
        self.invalid_frames = 0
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
        bus = self.buses[leg]
        while self._running.is_set():
            try:
                msg = bus.recv(0.02)
            except can.CanError:
                return
            if msg is not None:
                self.handle(leg, msg)

    def process_pending(self) -> int:
        """Handle every frame already waiting on every bus (for tests without threads)."""
        count = 0
        for leg, bus in enumerate(self.buses):
            while (msg := bus.recv(0.0)) is not None:
                self.handle(leg, msg)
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

    def set_silent(self, motor_id: int, silent: bool = True, leg: int | None = None) -> None:
        """Make a motor stop answering (a cut cable, a dead driver)."""
        with self._lock:
            self.motor(motor_id, leg).silent = silent

    def set_temperature(self, motor_id: int, celsius: float | None, leg: int | None = None) -> None:
        """Override the reported temperature; at >= 80 °C the firmware sets its over-temp bit."""
        with self._lock:
            self.motor(motor_id, leg).temperature_override_c = celsius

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
        """Step the plant by `dt` seconds of simulated time under the latched commands."""
        with self._lock:
            self.plant.apply(self.joint_targets())
            self.plant.step(dt)
            self.time += dt

    # ----- protocol --------------------------------------------------------------------------
    def _send(self, leg: int, frame: cg.Frame) -> None:
        msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=True)
        try:
            self.buses[leg].send(msg)
        except can.CanError as exc:
            log.warning("emulator %s: send failed: %s", self.channels[leg], exc)

    def _feedback(self, m: EmulatedMotor) -> cg.Frame:
        st = self.plant.state()
        i = m.joint
        temp = float(st.temperature_c[i]) if m.temperature_override_c is None else m.temperature_override_c
        faults = m.injected_faults | (cg.FAULT_OVER_TEMP if temp >= OVER_TEMP_LIMIT_C else 0)
        fb = cg.Feedback(
            motor_id=m.motor_id, host_id=self.host_id, mode=int(m.mode),
            faults=cg.FaultFlags.from_bits(faults),
            position=(st.q[i] - m.offset) / m.sign - m.zero, velocity=st.qd[i] / m.sign,
            torque=st.torque[i] / m.sign, temperature_c=temp,
        )
        return cg.encode_feedback(fb, self.ranges)

    def handle(self, leg: int, msg: can.Message) -> None:
        """Validate and answer one received frame."""
        if (not msg.is_extended_id or msg.dlc != 8 or msg.is_error_frame or msg.is_remote_frame
                or msg.is_fd):
            self.invalid_frames += 1
            log.debug("emulator %s: invalid frame %s", self.channels[leg], msg)
            return
        frame = cg.Frame(msg.arbitration_id, bytes(msg.data))
        comm_type, _data2, dest = cg.split_id(frame.arbitration_id)
        with self._lock:
            try:
                m = self.motor(dest, leg)
            except KeyError:
                return  # not addressed to a motor on this bus
            m.frames_received += 1
            if m.silent:
                return
            reply = self._dispatch(m, comm_type, frame)
            if reply is not None:
                m.replies_sent += 1
                self._send(leg, reply)

    def _dispatch(self, m: EmulatedMotor, comm_type: int, frame: cg.Frame) -> cg.Frame | None:
        if comm_type == cg.CommType.GET_ID:
            return cg.encode_uid_reply(m.motor_id, m.uid)
        if comm_type == cg.CommType.OPERATION:
            self._operate(m, cg.decode_operation(frame, self.ranges)[1])
        elif comm_type == cg.CommType.ENABLE:
            if not m.enabled:
                m.mode, m.enabled_at, m.damped_since = cg.Mode.RUN, self.time, None
        elif comm_type == cg.CommType.STOP:
            m.mode, m.command = cg.Mode.RESET, None
            if frame.data[0] == 1:
                m.injected_faults = 0
        elif comm_type == cg.CommType.SET_ZERO:
            if frame.data[0] == 1:
                st = self.plant.state()
                m.zero = (st.q[m.joint] - m.offset) / m.sign
        elif comm_type in (cg.CommType.READ_PARAM, cg.CommType.WRITE_PARAM):
            return self._param(m, comm_type, frame)
        elif comm_type == cg.CommType.SET_CAN_ID:
            m.motor_id = (frame.arbitration_id >> 16) & 0xFF
            return cg.encode_uid_reply(m.motor_id, m.uid)
        elif comm_type == cg.CommType.SET_BITRATE:
            return cg.encode_uid_reply(m.motor_id, m.uid)
        else:
            return None
        return self._feedback(m)

    def _operate(self, m: EmulatedMotor, cmd: cg.OperationCommand) -> None:
        if not m.enabled:
            return
        m.command = cmd
        damping = cmd.kp < _DAMPING_KP and abs(cmd.torque) < 2 * self.ranges.torque / 65535
        if damping and m.damped_since is None:
            m.damped_since = self.time
        elif not damping:
            m.damped_since = None

    def _param(self, m: EmulatedMotor, comm_type: int, frame: cg.Frame) -> cg.Frame | None:
        _host, _motor, index, raw = cgp.decode_param_request(frame)
        p = cgp.PARAMS_BY_INDEX.get(index)
        if p is None:
            log.info("emulator: motor %d: unknown parameter %#06x, no reply", m.motor_id, index)
            return None
        if comm_type == cg.CommType.READ_PARAM:
            return cgp.encode_param_reply(m.motor_id, self.host_id, p, self._param_value(m, p))
        if not p.writable or (p.name == "run_mode" and m.enabled):
            log.info("emulator: motor %d: write to %s refused", m.motor_id, p.name)
        else:
            m.params[p.name] = p.unpack(raw)
        return self._feedback(m)

    def _param_value(self, m: EmulatedMotor, p: cgp.Param) -> float | int:
        st = self.plant.state()
        live = {"mechPos": (st.q[m.joint] - m.offset) / m.sign - m.zero, "mechVel": st.qd[m.joint] / m.sign,
                "iqf": st.torque[m.joint] / 0.87}
        return float(live[p.name]) if p.name in live else m.params[p.name]
