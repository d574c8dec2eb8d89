"""CyberGear parameters (types 17/18, table 0x7005..0x7020), the debugger table entries the runtime
uses (type 9 read, type 18 write), and fault reports (type 21).

Parameter index and value are little-endian: a request carries the index in bytes 0-1, a write the
value in bytes 4-7; a type-17 reply carries index in bytes 0-1 and value in bytes 4-7 (a one-byte
value in byte 4). Types per HARDWARE.md §1.5.

The manual lists no range for cur_kp, cur_ki, loc_kp, spd_kp and spd_ki in the 0x70xx table; its
debugger table gives the same-named gains (0x2012..0x2016) 0..200, used here for both **[?]**.

Debugger table (0x0000..0x302F, manual §3.3.3): read with type 9, reverse-engineered in [MK]: request
B0-1 index LE; reply type 9, data2 = motor id, dest = host, B0-1 index, B2 a type code (0 u8, 2 u16,
3 i16, 4 u32, 5 i32, 6 float, 0x0A string in several frames), B4-7 the value LE **[?]**. Only the
numeric entries in `CONFIG_PARAMS` are modelled. They are written with type 18 like the 0x70xx ones;
[GR] found such writes to have no effect on its motors **[?]** (HARDWARE.md §1.5), which is why the
runtime reads every write back.
"""

from __future__ import annotations

import dataclasses
import math
import struct

from robot.cybergear import (
    DEFAULT_HOST_ID,
    CommType,
    Frame,
    check_host_id,
    check_motor_id,
    make_id,
    simple_request,
    split_id,
)

_FORMATS = {"u8": "<B", "i16": "<h", "u32": "<I", "f32": "<f"}
# type codes of a type-9 reply [MK]
CONFIG_TYPE_CODES = {"u8": 0x00, "u16": 0x02, "i16": 0x03, "u32": 0x04, "i32": 0x05, "f32": 0x06}


@dataclasses.dataclass(frozen=True)
class Param:
    """One entry of the parameter table."""

    index: int
    name: str
    kind: str  # u8 | i16 | u32 | f32
    writable: bool
    low: float | None = None
    high: float | None = None

    def pack(self, value: float | int) -> bytes:
        """The value as the 4 little-endian bytes of bytes 4-7 (narrow types zero-padded)."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"parameter {self.name}: value must be a number, got {value!r}")
        if self.kind == "f32":
            if not math.isfinite(value):
                raise ValueError(f"parameter {self.name}: value {value} is not finite")
        elif float(value) != int(value):
            raise ValueError(f"parameter {self.name} ({self.kind}) needs an integer, got {value!r}")
        if self.low is not None and self.high is not None and not self.low <= value <= self.high:
            raise ValueError(f"parameter {self.name} = {value} outside [{self.low}, {self.high}]")
        packed = struct.pack(_FORMATS[self.kind], value if self.kind == "f32" else int(value))
        return packed + bytes(4 - len(packed))

    def unpack(self, raw: bytes) -> float | int:
        """Inverse of `pack` on bytes 4-7."""
        size = struct.calcsize(_FORMATS[self.kind])
        return struct.unpack(_FORMATS[self.kind], bytes(raw[:size]))[0]


PARAMS: dict[str, Param] = {
    p.name: p
    for p in (
        Param(0x7005, "run_mode", "u8", True, 0, 3),
        Param(0x7006, "iq_ref", "f32", True, -23.0, 23.0),
        Param(0x700A, "spd_ref", "f32", True, -30.0, 30.0),
        Param(0x700B, "limit_torque", "f32", True, 0.0, 12.0),
        Param(0x7010, "cur_kp", "f32", True, 0.0, 200.0),
        Param(0x7011, "cur_ki", "f32", True, 0.0, 200.0),
        Param(0x7014, "cur_filt_gain", "f32", True, 0.0, 1.0),
        Param(0x7016, "loc_ref", "f32", True),
        Param(0x7017, "limit_spd", "f32", True, 0.0, 30.0),
        Param(0x7018, "limit_cur", "f32", True, 0.0, 23.0),
        Param(0x7019, "mechPos", "f32", False),
        Param(0x701A, "iqf", "f32", False),
        Param(0x701B, "mechVel", "f32", False),
        Param(0x701C, "VBUS", "f32", False),
        Param(0x701D, "rotation", "i16", True),
        Param(0x701E, "loc_kp", "f32", True, 0.0, 200.0),
        Param(0x701F, "spd_kp", "f32", True, 0.0, 200.0),
        Param(0x7020, "spd_ki", "f32", True, 0.0, 200.0),
    )
}
PARAMS_BY_INDEX: dict[int, Param] = {p.index: p for p in PARAMS.values()}

# Debugger-table entries (manual §3.3.3: type, attribute, max, min, default). CAN_ID and CAN_MASTER are
# "set up" entries (changed with type 7 or the debugger), so not writable here. CAN_TIMEOUT: "can
# timeout threshold, default 0", uint32 0..100000; its unit is not documented (docs/robot.md).
CONFIG_PARAMS: dict[str, Param] = {
    p.name: p
    for p in (
        Param(0x200A, "CAN_ID", "u8", False, 0, 127),
        Param(0x200B, "CAN_MASTER", "u8", False, 0, 127),
        Param(0x200C, "CAN_TIMEOUT", "u32", True, 0, 100_000),
        Param(0x200D, "motorOverTemp", "i16", True, 0, 1500),  # °C × 10, default 800
        Param(0x200E, "overTempTime", "u32", True, 1000, 1_000_000),  # default 20000, unit not documented
    )
}
CONFIG_PARAMS_BY_INDEX: dict[int, Param] = {p.index: p for p in CONFIG_PARAMS.values()}

# Run modes of parameter run_mode.
RUN_MODE_OPERATION, RUN_MODE_POSITION, RUN_MODE_SPEED, RUN_MODE_CURRENT = 0, 1, 2, 3


def _lookup(name_or_index: str | int, by_name: dict, by_index: dict, what: str) -> Param:
    table = by_index if isinstance(name_or_index, int) else by_name
    try:
        return table[name_or_index]
    except KeyError:
        raise ValueError(f"unknown CyberGear {what} {name_or_index!r}; known: {', '.join(by_name)}") from None


def param(name_or_index: str | int) -> Param:
    """Look a parameter up by name or index; ValueError lists the known names."""
    return _lookup(name_or_index, PARAMS, PARAMS_BY_INDEX, "parameter")


def config_param(name_or_index: str | int) -> Param:
    """A debugger-table entry of `CONFIG_PARAMS` by name or index; ValueError lists the known names."""
    return _lookup(name_or_index, CONFIG_PARAMS, CONFIG_PARAMS_BY_INDEX, "debugger-table entry")


def encode_read_param(motor_id: int, p: Param, host_id: int = DEFAULT_HOST_ID) -> Frame:
    """Type 17: B0-1 index LE, rest 0."""
    return simple_request(CommType.READ_PARAM, motor_id, host_id, struct.pack("<H", p.index) + bytes(6))


def encode_write_param(motor_id: int, p: Param, value: float | int, host_id: int = DEFAULT_HOST_ID) -> Frame:
    """Type 18: B0-1 index LE, B2-3 0, B4-7 value LE. Refuses read-only parameters."""
    if not p.writable:
        raise ValueError(f"parameter {p.name} ({p.index:#06x}) is read-only")
    return simple_request(CommType.WRITE_PARAM, motor_id, host_id,
                          struct.pack("<H", p.index) + bytes(2) + p.pack(value))


def decode_param_request(frame: Frame) -> tuple[int, int, int, bytes]:
    """(host id, motor id, index, value bytes 4-7) of a type 9/17/18 request (emulator side)."""
    comm_type, data2, dest = split_id(frame.arbitration_id)
    if comm_type not in (CommType.READ_PARAM, CommType.WRITE_PARAM, CommType.READ_CONFIG):
        raise ValueError(f"not a parameter request (type {comm_type})")
    return data2 & 0xFF, dest, struct.unpack("<H", frame.data[:2])[0], frame.data[4:8]


def encode_param_reply(motor_id: int, host_id: int, p: Param, value: float | int) -> Frame:
    """Type 17 reply: data2 = motor id, dest = host, B0-1 index, B4-7 value."""
    check_motor_id(motor_id)
    check_host_id(host_id)
    data = struct.pack("<H", p.index) + bytes(2) + p.pack(value)
    return Frame(make_id(CommType.READ_PARAM, motor_id, host_id), data)


def decode_param_reply(frame: Frame) -> tuple[int, int, float | int]:
    """(motor id, index, value) of a type-17 reply; unknown indices raise ValueError."""
    comm_type, data2, _dest = split_id(frame.arbitration_id)
    if comm_type != CommType.READ_PARAM:
        raise ValueError(f"not a parameter reply (type {comm_type})")
    index = struct.unpack("<H", frame.data[:2])[0]
    return data2 & 0xFF, index, param(index).unpack(frame.data[4:8])


def encode_read_config(motor_id: int, p: Param, host_id: int = DEFAULT_HOST_ID) -> Frame:
    """Type 9 [MK]: B0-1 index LE, rest 0."""
    return simple_request(CommType.READ_CONFIG, motor_id, host_id, struct.pack("<H", p.index) + bytes(6))


def encode_config_reply(motor_id: int, host_id: int, p: Param, value: float | int) -> Frame:
    """Type 9 reply [MK]: data2 = motor id, dest = host, B0-1 index, B2 type code, B4-7 value."""
    check_motor_id(motor_id)
    check_host_id(host_id)
    data = struct.pack("<HBB", p.index, CONFIG_TYPE_CODES[p.kind], 0) + p.pack(value)
    return Frame(make_id(CommType.READ_CONFIG, motor_id, host_id), data)


def decode_config_reply(frame: Frame) -> tuple[int, int, float | int]:
    """(motor id, index, value) of a type-9 reply; unknown entries or a type code other than the
    entry's raise ValueError."""
    comm_type, data2, _dest = split_id(frame.arbitration_id)
    if comm_type != CommType.READ_CONFIG:
        raise ValueError(f"not a debugger-table reply (type {comm_type})")
    index, code = struct.unpack("<HB", frame.data[:3])
    p = config_param(index)
    if code != CONFIG_TYPE_CODES[p.kind]:
        raise ValueError(f"{p.name} ({index:#06x}) answered with type code {code:#04x}, expected "
                         f"{CONFIG_TYPE_CODES[p.kind]:#04x} ({p.kind})")
    return data2 & 0xFF, index, p.unpack(frame.data[4:8])


# ----- fault report (type 21) -----------------------------------------------------------------
_FAULT_WORD_BITS = {
    0: "over_temperature",
    1: "driver_chip",
    2: "under_voltage",
    3: "over_voltage",
    4: "phase_b_over_current",
    5: "phase_c_over_current",
    7: "not_calibrated",
    16: "phase_a_over_current",
}


@dataclasses.dataclass(frozen=True)
class FaultReport:
    """A decoded type-21 frame.

    The manual puts the host id in id bits 15..8, one driver reads the motor id there (HARDWARE.md
    §1.2, [DISAGREE]); `source` and `dest` are the raw id bytes and `motor_candidates` both readings.
    """

    source: int
    dest: int
    fault_word: int
    warning_word: int

    @property
    def motor_candidates(self) -> tuple[int, int]:
        return self.source, self.dest

    @property
    def overload(self) -> int:
        """Bits 8..15 of the fault word."""
        return (self.fault_word >> 8) & 0xFF

    @property
    def over_temperature_warning(self) -> bool:
        return bool(self.warning_word & 1)

    def names(self) -> list[str]:
        out = [name for bit, name in _FAULT_WORD_BITS.items() if self.fault_word >> bit & 1]
        if self.overload:
            out.append(f"overload({self.overload:#04x})")
        if self.over_temperature_warning:
            out.append("over_temperature_warning")
        return out


def encode_fault_report(source: int, dest: int, fault_word: int, warning_word: int = 0) -> Frame:
    """Type 21: B0-3 fault word LE, B4-7 warning word LE."""
    data = struct.pack("<II", fault_word, warning_word)
    return Frame(make_id(CommType.FAULT_REPORT, source & 0xFF, dest), data)


def decode_fault_report(frame: Frame) -> FaultReport:
    comm_type, data2, dest = split_id(frame.arbitration_id)
    if comm_type != CommType.FAULT_REPORT:
        raise ValueError(f"not a fault report (type {comm_type})")
    fault, warning = struct.unpack("<II", frame.data)
    return FaultReport(source=data2 & 0xFF, dest=dest, fault_word=fault, warning_word=warning)
