"""CyberGear driver over a python-can bus: one `CyberGearBus` per leg (3 motors), four on the robot.

Every request expects exactly one reply (the protocol has no streaming). Replies are matched on
type, destination (the host id) and the motor id in id bits 15..8; the status bits 23..16 of a
type-2 id are masked out when matching. Error frames, standard-id frames and frames of the wrong
length are dropped before decoding. Reply timeouts are wall-clock time, also under a simulated
control clock, because the bus traffic itself is real.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Iterable, Mapping, Sequence

import can

from robot import cybergear as cg
from robot import cybergear_params as cgp
from robot.errors import BusError, MotorFault, MotorTimeout

log = logging.getLogger(__name__)

DEFAULT_REPLY_TIMEOUT_S = 0.005
# An error storm (a loose cable, a wrong bitrate) can bring thousands of error frames a second: they
# are counted always, and logged at most once per ERROR_LOG_INTERVAL_S per bus with the count since.
ERROR_LOG_INTERVAL_S = 1.0


@dataclasses.dataclass
class ExchangeResult:
    """What one round of operation-control commands on a bus brought back."""

    feedback: dict[int, cg.Feedback]
    missing: list[int]
    fault_reports: list[cgp.FaultReport]


class CyberGearBus:
    """The motors on one CAN bus.

    Args:
      bus: an open python-can bus (socketcan on the robot, virtual in tests).
      motor_ids: the motor ids expected on this bus, in actuator order.
      host_id: the id this host uses in data area 2 and expects as reply destination.
      ranges: the uint16 field ranges (position range per firmware).
      reply_timeout_s: how long to wait for a reply.
      name: a label for messages (e.g. "FL on can0").
    """

    def __init__(self, bus: can.BusABC, motor_ids: Sequence[int], *, host_id: int = cg.DEFAULT_HOST_ID,
                 ranges: cg.Ranges = cg.DEFAULT_RANGES, reply_timeout_s: float = DEFAULT_REPLY_TIMEOUT_S,
                 name: str = "bus") -> None:
        for m in motor_ids:
            cg.check_motor_id(m)
        cg.check_host_id(host_id)
        if reply_timeout_s <= 0:
            raise ValueError(f"reply timeout must be positive, got {reply_timeout_s}")
        self.bus = bus
        self.motor_ids = tuple(motor_ids)
        self.host_id = host_id
        self.ranges = ranges
        self.reply_timeout_s = reply_timeout_s
        self.name = name
        self.dropped_frames = 0  # frames that are not CyberGear frames (standard id, wrong DLC, FD, remote)
        self.error_frames = 0
        self.send_failures = 0
        self.errors_logged = 0
        self._unlogged_errors = 0
        self._next_error_log = 0.0
        self._reports: list[cgp.FaultReport] = []

    # ----- raw I/O ----------------------------------------------------------------------------
    def send(self, frame: cg.Frame) -> None:
        """Send one frame; python-can errors become `BusError`."""
        msg = can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=True)
        try:
            self.bus.send(msg, timeout=self.reply_timeout_s)
        except can.CanError as exc:
            self.send_failures += 1
            raise BusError(f"{self.name}: send failed: {exc}") from exc

    def _error_frame(self, msg: can.Message) -> None:
        """Count an error frame; log it unless one was logged within ERROR_LOG_INTERVAL_S."""
        self.error_frames += 1
        self._unlogged_errors += 1
        now = time.monotonic()
        if now >= self._next_error_log:
            more = f" ({self._unlogged_errors} since the last report)" if self.errors_logged else ""
            log.warning("%s: CAN error frame %s%s; %d error frames so far", self.name, msg, more,
                        self.error_frames)
            self.errors_logged += 1
            self._unlogged_errors = 0
            self._next_error_log = now + ERROR_LOG_INTERVAL_S

    @property
    def counters(self) -> dict[str, int]:
        """Error frames, dropped (non-CyberGear) frames and failed sends on this bus so far."""
        return {"error_frames": self.error_frames, "dropped_frames": self.dropped_frames,
                "send_failures": self.send_failures}

    def receive(self, timeout: float) -> cg.Frame | None:
        """The next valid CyberGear frame within `timeout` s, or None. Invalid frames are dropped."""
        deadline = time.monotonic() + timeout
        while True:
            remaining = max(deadline - time.monotonic(), 0.0)
            try:
                msg = self.bus.recv(remaining)
            except can.CanError as exc:
                raise BusError(f"{self.name}: receive failed: {exc}") from exc
            if msg is None:
                return None
            if msg.is_error_frame:
                self._error_frame(msg)
            elif not msg.is_extended_id or msg.is_remote_frame or msg.is_fd or msg.dlc != 8:
                self.dropped_frames += 1
            else:
                return cg.Frame(msg.arbitration_id, bytes(msg.data))

    def drain(self) -> int:
        """Drop whatever is waiting (late replies of an earlier request); returns how many.

        Unsolicited type-21 fault reports are kept for the next `collect_feedback`.
        """
        count = 0
        while (frame := self.receive(0.0)) is not None:
            report = self._fault_report(frame)
            if report is not None:
                self._reports.append(report)
            count += 1
        return count

    # ----- matching ---------------------------------------------------------------------------
    def _is_reply(self, frame: cg.Frame, motor_id: int, comm_type: int) -> bool:
        t, data2, dest = cg.split_id(frame.arbitration_id)
        if t != comm_type:
            return False
        if comm_type == cg.CommType.GET_ID:
            return dest == cg.UID_REPLY_DEST and (data2 & 0xFF) == motor_id
        return dest == self.host_id and (data2 & 0xFF) == motor_id  # bits 23..16 masked

    def _fault_report(self, frame: cg.Frame) -> cgp.FaultReport | None:
        if cg.split_id(frame.arbitration_id)[0] != cg.CommType.FAULT_REPORT:
            return None
        return cgp.decode_fault_report(frame)

    def request(self, frame: cg.Frame, motor_id: int, reply_type: int) -> cg.Frame:
        """Send `frame` and wait for the matching reply.

        Raises:
          MotorTimeout: no reply within the reply timeout.
          MotorFault: the motor sent a type-21 fault report instead.
          BusError: python-can failed.
        """
        self.drain()
        self.send(frame)
        deadline = time.monotonic() + self.reply_timeout_s
        while True:
            reply = self.receive(max(deadline - time.monotonic(), 0.0))
            if reply is None:
                ms = self.reply_timeout_s * 1e3
                raise MotorTimeout(f"{self.name}: motor {motor_id} did not answer within {ms:.1f} ms",
                                   motor_id=motor_id)
            if self._is_reply(reply, motor_id, reply_type):
                return reply
            report = self._fault_report(reply)
            if report is not None and motor_id in report.motor_candidates:
                raise MotorFault(f"{self.name}: motor {motor_id} reports {', '.join(report.names())}",
                                 motor_id=motor_id, bits=report.fault_word)

    def _feedback(self, frame: cg.Frame, motor_id: int) -> cg.Feedback:
        fb = cg.decode_feedback(self.request(frame, motor_id, cg.CommType.FEEDBACK), self.ranges)
        if fb.faults.any:
            raise MotorFault(f"{self.name}: motor {motor_id} status faults {', '.join(fb.faults.names())}",
                             motor_id=motor_id, bits=fb.faults.bits)
        return fb

    # ----- single-motor requests ------------------------------------------------------------
    def enable(self, motor_id: int) -> cg.Feedback:
        """Type 3: enter run mode (operation control after power-up)."""
        return self._feedback(cg.encode_enable(motor_id, self.host_id), motor_id)

    def stop(self, motor_id: int, clear_faults: bool = False) -> cg.Feedback:
        """Type 4: stop (reset mode); `clear_faults` also clears the fault state."""
        frame = cg.encode_stop(motor_id, self.host_id, clear_faults)
        reply = self.request(frame, motor_id, cg.CommType.FEEDBACK)
        return cg.decode_feedback(reply, self.ranges)

    def set_zero(self, motor_id: int) -> cg.Feedback:
        """Type 6: the present position becomes zero (RAM only)."""
        return self._feedback(cg.encode_set_zero(motor_id, self.host_id), motor_id)

    def command(self, motor_id: int, cmd: cg.OperationCommand) -> cg.Feedback:
        """Type 1 operation control; returns the type-2 reply, MotorFault if it has fault bits."""
        return self._feedback(cg.encode_operation(motor_id, cmd, self.ranges), motor_id)

    def read_param(self, motor_id: int, name: str | int) -> float | int:
        """Type 17 read of a table 0x70xx parameter."""
        p = cgp.param(name)
        frame = cgp.encode_read_param(motor_id, p, self.host_id)
        reply = self.request(frame, motor_id, cg.CommType.READ_PARAM)
        _motor, index, value = cgp.decode_param_reply(reply)
        if index != p.index:
            raise MotorFault(
                f"{self.name}: motor {motor_id} answered parameter {index:#06x} for {p.index:#06x}",
                motor_id=motor_id)
        return value

    def write_param(self, motor_id: int, name: str | int, value: float | int) -> cg.Feedback:
        """Type 18 write (RAM); the motor answers with type-2 feedback."""
        frame = cgp.encode_write_param(motor_id, cgp.param(name), value, self.host_id)
        return cg.decode_feedback(self.request(frame, motor_id, cg.CommType.FEEDBACK), self.ranges)

    def write_config(self, motor_id: int, name: str | int, value: float | int) -> cg.Feedback:
        """Type 18 write of a debugger-table entry (0x20xx, RAM); the motor answers with type-2 feedback.
        Some firmware ignores these writes [GR]: read the value back with `read_config`."""
        frame = cgp.encode_write_param(motor_id, cgp.config_param(name), value, self.host_id)
        return cg.decode_feedback(self.request(frame, motor_id, cg.CommType.FEEDBACK), self.ranges)

    def read_config(self, motor_id: int, name: str | int) -> float | int:
        """Type 9 read of a debugger-table entry (reverse-engineered [MK], HARDWARE.md §1.2)."""
        p = cgp.config_param(name)
        reply = self.request(cgp.encode_read_config(motor_id, p, self.host_id), motor_id, cg.CommType.READ_CONFIG)
        try:
            _motor, index, value = cgp.decode_config_reply(reply)
        except ValueError as exc:
            raise MotorFault(f"{self.name}: motor {motor_id}: {exc}", motor_id=motor_id) from None
        if index != p.index:
            raise MotorFault(
                f"{self.name}: motor {motor_id} answered entry {index:#06x} for {p.index:#06x}", motor_id=motor_id)
        return value

    def device_uid(self, motor_id: int) -> bytes:
        """Type 0: the 64-bit MCU UID (also a harmless "are you there" probe)."""
        reply = self.request(cg.encode_get_id(motor_id, self.host_id), motor_id, cg.CommType.GET_ID)
        return cg.decode_uid_reply(reply)[1]

    def probe(self, motor_ids: Iterable[int] | None = None, attempts: int = 2) -> dict[int, bool]:
        """Which of the expected motors answer a type-0 request within `attempts` tries (a reply lost
        once is not a missing motor); no motor is enabled."""
        out: dict[int, bool] = {}
        for m in self.motor_ids if motor_ids is None else motor_ids:
            out[m] = False
            for _ in range(max(attempts, 1)):
                try:
                    self.device_uid(m)
                    out[m] = True
                    break
                except MotorTimeout:
                    continue
        return out

    # ----- one control round on the whole bus -------------------------------------------------
    def send_commands(self, commands: Mapping[int, cg.OperationCommand]) -> None:
        """Send one type-1 frame per motor without waiting (replies via `collect_feedback`)."""
        self.drain()
        for motor_id, cmd in commands.items():
            self.send(cg.encode_operation(motor_id, cmd, self.ranges))

    def collect_feedback(self, motor_ids: Iterable[int], deadline: float) -> ExchangeResult:
        """Type-2 replies of `motor_ids` until all came or `deadline` (time.monotonic) passed."""
        waiting = set(motor_ids)
        result = ExchangeResult({}, [], self._reports)
        self._reports = []
        while waiting:
            frame = self.receive(max(deadline - time.monotonic(), 0.0))
            if frame is None:
                break
            t, data2, dest = cg.split_id(frame.arbitration_id)
            if t == cg.CommType.FEEDBACK and dest == self.host_id and (data2 & 0xFF) in waiting:
                fb = cg.decode_feedback(frame, self.ranges)
                result.feedback[fb.motor_id] = fb
                waiting.discard(fb.motor_id)
            elif t == cg.CommType.FAULT_REPORT:
                result.fault_reports.append(cgp.decode_fault_report(frame))
        result.missing = sorted(waiting)
        return result

    def exchange(self, commands: Mapping[int, cg.OperationCommand]) -> ExchangeResult:
        """`send_commands` then `collect_feedback` with the reply timeout."""
        self.send_commands(commands)
        return self.collect_feedback(commands.keys(), time.monotonic() + self.reply_timeout_s)
