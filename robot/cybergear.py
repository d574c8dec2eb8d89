"""Xiaomi CyberGear CAN frame codec (HARDWARE.md §1): pure functions and dataclasses, no I/O.

Frames are classical CAN, 29-bit extended ids, DLC 8. The id is ``(type << 24) | (data2 << 8) | dest``.
Operation-control (type 1) and feedback (type 2) fields are uint16 big-endian on a linear map over
each field's range; parameter index and value (types 17/18) are little-endian.

The position range is the one point where the sources disagree (±4π in the manual's table, ±12.5 in
its own sample code and in two drivers): `Ranges` takes it as a parameter, default 12.5
(`POSITION_RANGE_12_5`); use `POSITION_RANGE_4PI` for firmware that follows the table. A bundle
records which one its motors use (deploy.toml ``can.position_range``).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import struct

DEFAULT_HOST_ID = 0xFD
MAX_MOTOR_ID = 127
POSITION_RANGE_12_5 = 12.5
POSITION_RANGE_4PI = 4.0 * math.pi
UID_REPLY_DEST = 0xFE  # dest of type-0 replies


class CommType(enum.IntEnum):
    """Communication types (bits 28..24 of the id)."""

    GET_ID = 0
    OPERATION = 1
    FEEDBACK = 2
    ENABLE = 3
    STOP = 4
    SET_ZERO = 6
    SET_CAN_ID = 7
    READ_CONFIG = 9  # read a debugger-table entry 0x0000..0x302F; reverse-engineered [MK], not in the manual
    READ_PARAM = 17
    WRITE_PARAM = 18
    FAULT_REPORT = 21
    SET_BITRATE = 22


class Mode(enum.IntEnum):
    """Motor mode, bits 23..22 of a type-2 id."""

    RESET = 0
    CALIBRATION = 1
    RUN = 2


@dataclasses.dataclass(frozen=True)
class Ranges:
    """Ranges of the uint16-mapped fields. Velocity ±30 rad/s, torque ±12 N·m, Kp 0..500, Kd 0..5."""

    position: float = POSITION_RANGE_12_5
    velocity: float = 30.0
    torque: float = 12.0
    kp_max: float = 500.0
    kd_max: float = 5.0

    def __post_init__(self) -> None:
        for name in ("position", "velocity", "torque", "kp_max", "kd_max"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"CyberGear range {name} must be a positive number, got {value!r}")


DEFAULT_RANGES = Ranges()


def position_range(name_or_value: str | float) -> float:
    """'12.5' / 12.5 or '4pi' -> the position half-range in rad."""
    if isinstance(name_or_value, str):
        key = name_or_value.strip().lower().replace("π", "pi").replace(" ", "")
        if key in ("4pi", "4*pi"):
            return POSITION_RANGE_4PI
        if key == "12.5":
            return POSITION_RANGE_12_5
        raise ValueError(f"position range {name_or_value!r}: use 12.5 or '4pi'")
    value = float(name_or_value)
    if value not in (POSITION_RANGE_12_5, POSITION_RANGE_4PI):
        raise ValueError(f"position range {value}: use 12.5 or 4π ({POSITION_RANGE_4PI:.6f})")
    return value


# ----- uint16 linear map ----------------------------------------------------------------------
def float_to_uint(x: float, lo: float, hi: float, bits: int = 16) -> int:
    """Clamp to [lo, hi] and map linearly to 0..2^bits−1, truncating (the manual's encoder)."""
    if not math.isfinite(x):
        raise ValueError(f"cannot encode non-finite value {x!r}")
    top = (1 << bits) - 1
    x = min(max(x, lo), hi)
    return min(int((x - lo) * top / (hi - lo)), top)


def uint_to_float(u: int, lo: float, hi: float, bits: int = 16) -> float:
    """Inverse map of `float_to_uint`: u·(hi−lo)/(2^bits−1) + lo."""
    top = (1 << bits) - 1
    if not 0 <= u <= top:
        raise ValueError(f"raw value {u} outside 0..{top}")
    return u * (hi - lo) / top + lo


# ----- ids ------------------------------------------------------------------------------------
def make_id(comm_type: int, data2: int, dest: int) -> int:
    """29-bit id from its three fields."""
    if not 0 <= comm_type <= 0x1F:
        raise ValueError(f"communication type {comm_type} outside 0..31")
    if not 0 <= data2 <= 0xFFFF:
        raise ValueError(f"data area 2 {data2:#x} outside 0..0xFFFF")
    if not 0 <= dest <= 0xFF:
        raise ValueError(f"destination {dest} outside 0..255")
    return (comm_type << 24) | (data2 << 8) | dest


def split_id(arbitration_id: int) -> tuple[int, int, int]:
    """(type, data2, dest) of a 29-bit id."""
    return (arbitration_id >> 24) & 0x1F, (arbitration_id >> 8) & 0xFFFF, arbitration_id & 0xFF


def check_motor_id(motor_id: int) -> None:
    if isinstance(motor_id, bool) or not isinstance(motor_id, int) or not 0 <= motor_id <= MAX_MOTOR_ID:
        raise ValueError(f"motor id {motor_id!r} outside 0..{MAX_MOTOR_ID}")


def check_host_id(host_id: int) -> None:
    if isinstance(host_id, bool) or not isinstance(host_id, int) or not 0 <= host_id <= 0xFF:
        raise ValueError(f"host id {host_id!r} outside 0..255")


@dataclasses.dataclass(frozen=True)
class Frame:
    """One CAN frame: extended id and 8 data bytes."""

    arbitration_id: int
    data: bytes

    def __post_init__(self) -> None:
        if len(self.data) != 8:
            raise ValueError(f"CyberGear frames carry 8 bytes, got {len(self.data)}")


ZEROS = bytes(8)


def simple_request(comm_type: CommType, motor_id: int, host_id: int = DEFAULT_HOST_ID,
                   data: bytes = ZEROS) -> Frame:
    """A host request whose data2 is the host id (types 0, 3, 4, 6, 9, 17, 18, 22)."""
    check_motor_id(motor_id)
    check_host_id(host_id)
    return Frame(make_id(comm_type, host_id, motor_id), data)


def encode_get_id(motor_id: int, host_id: int = DEFAULT_HOST_ID) -> Frame:
    return simple_request(CommType.GET_ID, motor_id, host_id)


def encode_enable(motor_id: int, host_id: int = DEFAULT_HOST_ID) -> Frame:
    return simple_request(CommType.ENABLE, motor_id, host_id)


def encode_stop(motor_id: int, host_id: int = DEFAULT_HOST_ID, clear_faults: bool = False) -> Frame:
    """Type 4; byte 0 = 1 also clears the fault state."""
    return simple_request(CommType.STOP, motor_id, host_id, bytes([1 if clear_faults else 0]) + bytes(7))


def encode_set_zero(motor_id: int, host_id: int = DEFAULT_HOST_ID) -> Frame:
    """Type 6: the present position becomes the mechanical zero (RAM only, lost at power-off)."""
    return simple_request(CommType.SET_ZERO, motor_id, host_id, bytes([1]) + bytes(7))


def encode_set_can_id(motor_id: int, new_id: int, host_id: int = DEFAULT_HOST_ID) -> Frame:
    """Type 7: new id in bits 23..16, host in 15..8, sent to the old id; the motor answers type 0."""
    check_motor_id(motor_id)
    check_motor_id(new_id)
    check_host_id(host_id)
    return Frame(make_id(CommType.SET_CAN_ID, (new_id << 8) | host_id, motor_id), bytes([1]) + bytes(7))


BITRATE_CODES = {1_000_000: 1, 500_000: 2, 250_000: 3, 125_000: 4}


def encode_set_bitrate(motor_id: int, bitrate: int, host_id: int = DEFAULT_HOST_ID) -> Frame:
    """Type 22 (firmware >= 1.2.1.5)."""
    if bitrate not in BITRATE_CODES:
        raise ValueError(f"bitrate {bitrate} not one of {sorted(BITRATE_CODES)}")
    return simple_request(CommType.SET_BITRATE, motor_id, host_id, bytes([BITRATE_CODES[bitrate]]) + bytes(7))


# ----- operation control (type 1) --------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class OperationCommand:
    """Targets of the motor's control law τ = Kp(p*−p) + Kd(v*−v) + τ_ff (output shaft side)."""

    position: float = 0.0
    velocity: float = 0.0
    kp: float = 0.0
    kd: float = 0.0
    torque: float = 0.0


def encode_operation(motor_id: int, cmd: OperationCommand, ranges: Ranges = DEFAULT_RANGES) -> Frame:
    """Type 1: torque in data2, B0-1 pos, B2-3 vel, B4-5 Kp, B6-7 Kd (uint16 big-endian)."""
    check_motor_id(motor_id)
    torque = float_to_uint(cmd.torque, -ranges.torque, ranges.torque)
    data = struct.pack(
        ">HHHH",
        float_to_uint(cmd.position, -ranges.position, ranges.position),
        float_to_uint(cmd.velocity, -ranges.velocity, ranges.velocity),
        float_to_uint(cmd.kp, 0.0, ranges.kp_max),
        float_to_uint(cmd.kd, 0.0, ranges.kd_max),
    )
    return Frame(make_id(CommType.OPERATION, torque, motor_id), data)


def decode_operation(frame: Frame, ranges: Ranges = DEFAULT_RANGES) -> tuple[int, OperationCommand]:
    """(motor id, command) of a type-1 frame (what a motor, or the emulator, reads)."""
    comm_type, data2, dest = split_id(frame.arbitration_id)
    if comm_type != CommType.OPERATION:
        raise ValueError(f"not an operation-control frame (type {comm_type})")
    p, v, kp, kd = struct.unpack(">HHHH", frame.data)
    return dest, OperationCommand(
        position=uint_to_float(p, -ranges.position, ranges.position),
        velocity=uint_to_float(v, -ranges.velocity, ranges.velocity),
        kp=uint_to_float(kp, 0.0, ranges.kp_max),
        kd=uint_to_float(kd, 0.0, ranges.kd_max),
        torque=uint_to_float(data2, -ranges.torque, ranges.torque),
    )


# ----- feedback (type 2) -----------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class FaultFlags:
    """Status fault bits 16..21 of a type-2 id."""

    under_voltage: bool = False
    over_current: bool = False
    over_temperature: bool = False
    encoder: bool = False
    hall: bool = False
    not_calibrated: bool = False

    _ORDER = ("under_voltage", "over_current", "over_temperature", "encoder", "hall", "not_calibrated")

    @classmethod
    def from_bits(cls, bits: int) -> "FaultFlags":
        """From the 6-bit field (bit 0 = id bit 16)."""
        return cls(**{name: bool(bits >> i & 1) for i, name in enumerate(cls._ORDER)})

    @property
    def bits(self) -> int:
        return sum(1 << i for i, name in enumerate(self._ORDER) if getattr(self, name))

    @property
    def any(self) -> bool:
        return self.bits != 0

    def names(self) -> list[str]:
        return [name for name in self._ORDER if getattr(self, name)]


# Bit values within the 6-bit status field, for fault injection and tests.
FAULT_UNDER_VOLTAGE, FAULT_OVER_CURRENT, FAULT_OVER_TEMP = 1, 2, 4
FAULT_ENCODER, FAULT_HALL, FAULT_NOT_CALIBRATED = 8, 16, 32


@dataclasses.dataclass(frozen=True)
class Feedback:
    """A decoded type-2 frame."""

    motor_id: int
    host_id: int
    mode: int
    faults: FaultFlags
    position: float
    velocity: float
    torque: float
    temperature_c: float


def encode_feedback(fb: Feedback, ranges: Ranges = DEFAULT_RANGES) -> Frame:
    """Type 2 from motor to host (what a motor, or the emulator, sends)."""
    check_motor_id(fb.motor_id)
    check_host_id(fb.host_id)
    if not 0 <= fb.mode <= 3:
        raise ValueError(f"mode {fb.mode} outside 0..3")
    data2 = (fb.mode << 14) | (fb.faults.bits << 8) | fb.motor_id
    temp = int(round(min(max(fb.temperature_c, 0.0), 6553.5) * 10.0))
    data = struct.pack(
        ">HHHH",
        float_to_uint(fb.position, -ranges.position, ranges.position),
        float_to_uint(fb.velocity, -ranges.velocity, ranges.velocity),
        float_to_uint(fb.torque, -ranges.torque, ranges.torque),
        temp,
    )
    return Frame(make_id(CommType.FEEDBACK, data2, fb.host_id), data)


def decode_feedback(frame: Frame, ranges: Ranges = DEFAULT_RANGES) -> Feedback:
    """A type-2 frame: motor id bits 15..8, faults 21..16, mode 23..22, dest = host."""
    comm_type, data2, dest = split_id(frame.arbitration_id)
    if comm_type != CommType.FEEDBACK:
        raise ValueError(f"not a feedback frame (type {comm_type})")
    p, v, t, temp = struct.unpack(">HHHH", frame.data)
    return Feedback(
        motor_id=data2 & 0xFF,
        host_id=dest,
        mode=(data2 >> 14) & 0x3,
        faults=FaultFlags.from_bits((data2 >> 8) & 0x3F),
        position=uint_to_float(p, -ranges.position, ranges.position),
        velocity=uint_to_float(v, -ranges.velocity, ranges.velocity),
        torque=uint_to_float(t, -ranges.torque, ranges.torque),
        temperature_c=temp / 10.0,
    )


# ----- device id (type 0 reply) ---------------------------------------------------------------
def encode_uid_reply(motor_id: int, uid: bytes) -> Frame:
    """Type 0 reply: data2 = motor id, dest 0xFE, data = 64-bit MCU UID."""
    check_motor_id(motor_id)
    return Frame(make_id(CommType.GET_ID, motor_id, UID_REPLY_DEST), bytes(uid))


def decode_uid_reply(frame: Frame) -> tuple[int, bytes]:
    """(motor id, UID) of a type-0 reply. The motor id is the low byte of data2."""
    comm_type, data2, dest = split_id(frame.arbitration_id)
    if comm_type != CommType.GET_ID or dest != UID_REPLY_DEST:
        raise ValueError(f"not a device-id reply (type {comm_type}, dest {dest:#x})")
    return data2 & 0xFF, frame.data
