"""mjbots power_dist r4.5b over CAN-FD with the moteus register protocol (HARDWARE.md §3).

The runtime reads four int32 registers from 0x010: output voltage (mV), current (mA), FET temperature
(m°C) and energy since power-on (µWh): query ``18 04 10``, reply ``28 04 10`` + 4 little-endian int32.
Ids: low byte destination, next byte source, bit 15 "reply requested"; a query to board 32 from host 0
is extended id 0x8020 and the reply comes from 0x2000. Scaled ints use the minimum value as NaN.
The energy counter restarts at power-up and saturates/wraps near 2147 Wh; `EnergyCounter` turns the
raw readings into a monotonic total.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import struct
import threading
import time
from typing import Callable

import can

from robot.errors import PowerBoardError

log = logging.getLogger(__name__)

DEFAULT_BOARD_ID = 32
REPLY_REQUESTED = 0x8000
NOP = 0x50
REG_STATE, REG_FAULT, REG_SWITCH = 0x000, 0x001, 0x002
REG_VOLTAGE, REG_CURRENT, REG_TEMPERATURE, REG_ENERGY = 0x010, 0x011, 0x012, 0x013
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
_KINDS = {"int8": (0, "<b", 1), "int16": (1, "<h", 2), "int32": (2, "<i", 4), "float": (3, "<f", 4)}
_KIND_BY_CODE = {code: (name, fmt, size) for name, (code, fmt, size) in _KINDS.items()}
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


# ----- varuint and framing ----------------------------------------------------------------------
def encode_varuint(value: int) -> bytes:
    """7 bits per byte, least significant first, MSB set while more follow."""
    if value < 0:
        raise ValueError(f"varuint cannot hold {value}")
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


def decode_varuint(data: bytes, pos: int) -> tuple[int, int]:
    """(value, next position)."""
    value, shift = 0, 0
    while True:
        if pos >= len(data):
            raise PowerBoardError("truncated varuint in power board frame")
        byte = data[pos]
        value |= (byte & 0x7F) << shift
        pos += 1
        if not byte & 0x80:
            return value, pos
        shift += 7
        if shift > 28:
            raise PowerBoardError("varuint longer than 5 bytes")


def _op_with_count(base: int, kind: str, count: int) -> bytes:
    if count < 1:
        raise ValueError("register count must be >= 1")
    op = base | (_KINDS[kind][0] << 2)
    return bytes([op | count]) if count <= 3 else bytes([op]) + encode_varuint(count)


def encode_read(kind: str, start_register: int, count: int) -> bytes:
    """A read subframe: opcode 0x10 | type << 2 | count, then the start register."""
    return _op_with_count(0x10, kind, count) + encode_varuint(start_register)


def encode_reply(kind: str, start_register: int, values: list[float | int]) -> bytes:
    """A reply subframe (what the board sends): opcode 0x20 | type << 2 | count, register, values."""
    fmt = _KINDS[kind][1]
    body = b"".join(struct.pack(fmt, v) for v in values)
    return _op_with_count(0x20, kind, len(values)) + encode_varuint(start_register) + body


def pad_fd(data: bytes) -> bytes:
    """Pad with NOP (0x50) to the next valid CAN-FD length."""
    for n in FD_LENGTHS:
        if n >= len(data):
            return data + bytes([NOP]) * (n - len(data))
    raise ValueError(f"{len(data)} bytes do not fit one CAN-FD frame")


QUERY = encode_read("int32", REG_VOLTAGE, 4)  # 18 04 10


def _count(op: int, data: bytes, pos: int) -> tuple[int, int]:
    return (op & 3, pos) if op & 3 else decode_varuint(data, pos)


def parse_frame(data: bytes) -> dict[int, float | int]:
    """Register values of the reply subframes in `data` (NOPs skipped).

    Raises:
      PowerBoardError: an error subframe, an unknown opcode or truncated data.
    """
    out: dict[int, float | int] = {}
    pos = 0
    while pos < len(data):
        op = data[pos]
        pos += 1
        if op == NOP:
            continue
        if op in (0x30, 0x31):
            reg, pos = decode_varuint(data, pos)
            code, pos = decode_varuint(data, pos)
            raise PowerBoardError(f"power board {'write' if op == 0x30 else 'read'} error {code} on register "
                                  f"{reg:#05x}")
        if op & 0xF0 != 0x20:
            raise PowerBoardError(f"unexpected opcode {op:#04x} in power board reply")
        name, fmt, size = _KIND_BY_CODE[(op >> 2) & 3]
        count, pos = _count(op, data, pos)
        reg, pos = decode_varuint(data, pos)
        for k in range(count):
            if pos + size > len(data):
                raise PowerBoardError(f"truncated {name} value for register {reg + k:#05x}")
            out[reg + k] = struct.unpack(fmt, data[pos:pos + size])[0]
            pos += size
    return out


def query_id(board_id: int = DEFAULT_BOARD_ID, host_id: int = 0) -> int:
    return REPLY_REQUESTED | (host_id << 8) | board_id


def reply_id(board_id: int = DEFAULT_BOARD_ID, host_id: int = 0) -> int:
    return (board_id << 8) | host_id


# ----- readings -----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class PowerReading:
    """One decoded reply; NaN where the board reported "no value"."""

    voltage_v: float
    current_a: float
    temperature_c: float
    energy_uwh: int | None

    @property
    def power_w(self) -> float:
        return self.voltage_v * self.current_a


def _scaled(value: int, scale: float) -> float:
    return math.nan if value == INT32_MIN else value * scale


def decode_reading(registers: dict[int, float | int]) -> PowerReading:
    """From the int32 registers 0x010..0x013."""
    missing = [r for r in (REG_VOLTAGE, REG_CURRENT, REG_TEMPERATURE, REG_ENERGY) if r not in registers]
    if missing:
        regs = ", ".join(f"{r:#05x}" for r in missing)
        raise PowerBoardError(f"power board reply lacks register(s) {regs}")
    energy = int(registers[REG_ENERGY])
    return PowerReading(
        voltage_v=_scaled(int(registers[REG_VOLTAGE]), 1e-3),
        current_a=_scaled(int(registers[REG_CURRENT]), 1e-3),
        temperature_c=_scaled(int(registers[REG_TEMPERATURE]), 1e-3),
        energy_uwh=None if energy == INT32_MIN else energy,
    )


class EnergyCounter:
    """A monotonic energy total from the board's int32 µWh counter, never counting energy twice.

    The total grows by how far the counter passes the highest value seen since the last restart.
    A drop of more than half the int32 span is a wrap (add 2^32). A drop of up to RESTART_DROP_UWH
    below that high (regeneration: the board integrates V·I, and I < 0 when the legs back-drive the
    motors; rounding) is no restart: nothing is added until the counter climbs past the high again,
    so the stretch between is not counted twice. A larger drop is a board restart (the new value is
    energy since then). A restart while the counter was below RESTART_DROP_UWH reads as regeneration
    and can undercount by up to that much, never overcount. A value pinned at INT32_MAX is saturation.
    """

    RESTART_DROP_UWH = 1_000_000  # 1 Wh = 3.6 kJ, far more than the legs can give back

    def __init__(self) -> None:
        self.total_uwh = 0
        self._last: int | None = None
        self._high: int | None = None
        self.wraps = 0
        self.restarts = 0
        self.decreases = 0

    def update(self, raw_uwh: int | None) -> float:
        """Feed one raw reading; returns the total in Wh."""
        if raw_uwh is None:
            return self.total_wh
        if self._high is None:
            self._high = raw_uwh
        else:
            assert self._last is not None
            if raw_uwh - self._last < -(2**31):  # wrapped past INT32_MAX
                self.wraps += 1
                self.total_uwh += max(raw_uwh + 2**32 - self._high, 0)
                self._high = raw_uwh
            elif raw_uwh >= self._high:
                self.total_uwh += raw_uwh - self._high
                self._high = raw_uwh
            elif self._high - raw_uwh > self.RESTART_DROP_UWH:
                self.restarts += 1
                log.warning("power board energy counter restarted (%d -> %d µWh)", self._last, raw_uwh)
                self.total_uwh += raw_uwh
                self._high = raw_uwh
            elif raw_uwh < self._last:
                self.decreases += 1  # regeneration or rounding: held at the high
        if raw_uwh == INT32_MAX:
            log.warning("power board energy counter saturated at %.0f Wh", INT32_MAX / 1e6)
        self._last = raw_uwh
        return self.total_wh

    @property
    def total_wh(self) -> float:
        return self.total_uwh / 1e6


class PowerBoard:
    """The runtime's view of the board: send a query, read one reply."""

    def __init__(self, bus: can.BusABC, board_id: int = DEFAULT_BOARD_ID, host_id: int = 0,
                 timeout_s: float = 0.005) -> None:
        self.bus, self.board_id, self.host_id, self.timeout_s = bus, board_id, host_id, timeout_s
        self.energy = EnergyCounter()
        self.last: PowerReading | None = None

    def read(self) -> PowerReading:
        """Query the four registers; raises PowerBoardError on error or timeout."""
        msg = can.Message(arbitration_id=query_id(self.board_id, self.host_id), data=pad_fd(QUERY),
                          is_extended_id=True, is_fd=True, bitrate_switch=True)
        want = reply_id(self.board_id, self.host_id)
        try:
            self.bus.send(msg, timeout=self.timeout_s)
            deadline = time.monotonic() + self.timeout_s
            while (left := deadline - time.monotonic()) > 0:
                reply = self.bus.recv(left)
                if reply is not None and not reply.is_error_frame and reply.arbitration_id == want:
                    self.last = decode_reading(parse_frame(bytes(reply.data)))
                    self.energy.update(self.last.energy_uwh)
                    return self.last
        except can.CanError as exc:
            raise PowerBoardError(f"power board bus: {exc}") from exc
        ms = self.timeout_s * 1e3
        raise PowerBoardError(f"power board {self.board_id} did not answer within {ms:.0f} ms")


class EmulatedPowerBoard:
    """A power board on a virtual FD channel whose power comes from a callable (W).

    Energy integrates in simulated time (`advance`); the emulated counter is int32 µWh like the board's.
    """

    def __init__(self, channel: str, power_w: Callable[[], float], *, board_id: int = DEFAULT_BOARD_ID,
                 voltage_v: float = 24.0, start_uwh: int = 0) -> None:
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.power_w, self.board_id, self.voltage_v = power_w, board_id, voltage_v
        self.energy_uwh = float(start_uwh)
        self.temperature_c = 35.0
        self.silent = False
        self._running = threading.Event()
        self._thread: threading.Thread | None = None

    def advance(self, dt: float) -> None:
        self.energy_uwh += self.power_w() * dt / 3600.0 * 1e6

    def _raw_energy(self) -> int:
        e = int(self.energy_uwh) % 2**32  # the firmware's 32-bit counter
        return e - 2**32 if e > INT32_MAX else e

    def reply_data(self) -> bytes:
        current = self.power_w() / self.voltage_v
        values = [int(self.voltage_v * 1e3), int(current * 1e3), int(self.temperature_c * 1e3),
                  self._raw_energy()]
        return pad_fd(encode_reply("int32", REG_VOLTAGE, values))

    def handle(self, msg: can.Message) -> None:
        if self.silent or not msg.is_extended_id or (msg.arbitration_id & 0xFF) != self.board_id:
            return
        if not msg.arbitration_id & REPLY_REQUESTED or bytes(msg.data[:3]) != QUERY:
            return
        host = (msg.arbitration_id >> 8) & 0x7F
        self.bus.send(can.Message(arbitration_id=reply_id(self.board_id, host), data=self.reply_data(),
                                  is_extended_id=True, is_fd=True, bitrate_switch=True))

    def _serve(self) -> None:
        while self._running.is_set():
            try:
                msg = self.bus.recv(0.02)
            except can.CanError:
                return
            if msg is not None:
                self.handle(msg)

    def start(self) -> "EmulatedPowerBoard":
        self._running.set()
        self._thread = threading.Thread(target=self._serve, name="emulated-power-board", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._running.clear()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self.bus.shutdown()
