"""Orientation sources: the MPU-6050 in DMP mode (HARDWARE.md §4) and an emulated IMU on a plant.

The DMP reader speaks to an injectable I2C transport with smbus2's method names
(`read_byte_data`, `write_byte_data`, `read_i2c_block_data`, `write_i2c_block_data`), so nothing
here needs smbus2 at import. MotionApps 2.0 packets are 42 bytes: quaternion w, x, y, z as
big-endian Q30 int32 (bytes 0-15), gyro (16-27) and accel (28-39) int32, two trailing bytes. Only
whole packets are read; on FIFO overflow the FIFO is reset and reading resynchronises.

The DMP firmware image (≈1.9 KB, InvenSense's) is not shipped: pass its bytes to `upload_dmp`.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import struct
from typing import Callable, Protocol, runtime_checkable

import numpy as np

from robot.errors import ImuError

log = logging.getLogger(__name__)

ADDRESS = 0x68
WHO_AM_I, WHO_AM_I_VALUE = 0x75, 0x68
SMPLRT_DIV, CONFIG, GYRO_CONFIG, ACCEL_CONFIG = 0x19, 0x1A, 0x1B, 0x1C
INT_ENABLE, INT_STATUS, USER_CTRL, PWR_MGMT_1 = 0x38, 0x3A, 0x6A, 0x6B
BANK_SEL, MEM_START_ADDR, MEM_R_W, DMP_CFG_1, DMP_CFG_2 = 0x6D, 0x6E, 0x6F, 0x70, 0x71
FIFO_COUNT_H, FIFO_R_W = 0x72, 0x74
INT_FIFO_OFLOW = 0x10
USER_DMP_EN, USER_FIFO_EN, USER_DMP_RESET, USER_FIFO_RESET = 0x80, 0x40, 0x08, 0x04
PACKET_SIZE = 42
FIFO_SIZE = 1024
Q30 = float(1 << 30)
GYRO_LSB_PER_DPS = 16.4  # ±2000 °/s full scale
MAX_BLOCK = 32  # Linux SMBus block reads
MEM_CHUNK = 16
BANK_SIZE = 256


@dataclasses.dataclass(frozen=True)
class ImuSample:
    """Orientation (body to world, w first, unit) and body-frame angular rate (rad/s)."""

    quat_wxyz: np.ndarray
    gyro: np.ndarray
    timestamp: float


@runtime_checkable
class OrientationSource(Protocol):
    """What the runtime reads each control period."""

    def read(self, now: float) -> ImuSample:
        """The latest sample; raises ImuError when the source failed."""


class I2CTransport(Protocol):
    """The subset of smbus2.SMBus the reader uses."""

    def read_byte_data(self, address: int, register: int) -> int: ...

    def write_byte_data(self, address: int, register: int, value: int) -> None: ...

    def read_i2c_block_data(self, address: int, register: int, length: int) -> list[int]: ...

    def write_i2c_block_data(self, address: int, register: int, data: list[int]) -> None: ...


def decode_dmp_packet(packet: bytes,
                      gyro_lsb_per_dps: float = GYRO_LSB_PER_DPS) -> tuple[np.ndarray, np.ndarray]:
    """(unit quaternion wxyz, gyro rad/s) from one 42-byte MotionApps 2.0 packet.

    The quaternion is Q30 and renormalised. The gyro words are int32 whose top 16 bits are the raw
    sensor value (as i2cdevlib reads them), scaled by the full-scale sensitivity.
    """
    if len(packet) != PACKET_SIZE:
        raise ImuError(f"DMP packet must be {PACKET_SIZE} bytes, got {len(packet)}")
    quat = np.array(struct.unpack(">4i", packet[0:16]), dtype=float) / Q30
    norm = float(np.linalg.norm(quat))
    if not math.isfinite(norm) or norm < 0.5 or norm > 1.5:
        raise ImuError(f"DMP quaternion norm {norm:.3f} is not near 1 (misaligned FIFO?)")
    raw_gyro = np.array(struct.unpack(">3i", packet[16:28]), dtype=np.int64) >> 16
    gyro = raw_gyro.astype(float) / gyro_lsb_per_dps * math.pi / 180.0
    return quat / norm, gyro


class Mpu6050Dmp:
    """MPU-6050 DMP reader over an I2C transport.

    Args:
      transport: smbus2-like object.
      address: 0x68 (AD0 low) or 0x69.
      max_age_s: a sample older than this is stale (ImuError).
      gyro_lsb_per_dps: gyro sensitivity of the configured full scale.
    """

    def __init__(self, transport: I2CTransport, address: int = ADDRESS, *, max_age_s: float = 0.1,
                 gyro_lsb_per_dps: float = GYRO_LSB_PER_DPS) -> None:
        self.bus, self.address, self.max_age_s = transport, address, max_age_s
        self.gyro_lsb_per_dps = gyro_lsb_per_dps
        self.overflows = 0
        self.last: ImuSample | None = None

    def _rd(self, reg: int) -> int:
        return self.bus.read_byte_data(self.address, reg)

    def _wr(self, reg: int, value: int) -> None:
        self.bus.write_byte_data(self.address, reg, value)

    def check_identity(self) -> None:
        who = self._rd(WHO_AM_I)
        if who & 0x7E != WHO_AM_I_VALUE & 0x7E:
            raise ImuError(f"WHO_AM_I at {self.address:#04x} is {who:#04x}, expected {WHO_AM_I_VALUE:#04x}")

    def upload_dmp(self, image: bytes) -> None:
        """Write the DMP image bank by bank in 16-byte chunks and verify each chunk."""
        for start in range(0, len(image), MEM_CHUNK):
            chunk = list(image[start:start + MEM_CHUNK])
            bank, addr = divmod(start, BANK_SIZE)
            for write in (True, False):
                self._wr(BANK_SEL, bank)
                self._wr(MEM_START_ADDR, addr)
                if write:
                    self.bus.write_i2c_block_data(self.address, MEM_R_W, chunk)
                elif self.bus.read_i2c_block_data(self.address, MEM_R_W, len(chunk)) != chunk:
                    raise ImuError(f"DMP image verify failed at bank {bank} address {addr:#04x}")

    def configure(self, dmp_image: bytes, program_start: int = 0x0400) -> None:
        """Reset, upload the image and set up MotionApps 2.0 (200 Hz sensors, DLPF 42 Hz, ±2000 °/s)."""
        self.check_identity()
        self._wr(PWR_MGMT_1, 0x80)  # device reset
        self._wr(PWR_MGMT_1, 0x03)  # wake, clock PLL Z gyro
        self.upload_dmp(dmp_image)
        self._wr(DMP_CFG_1, program_start >> 8)
        self._wr(DMP_CFG_2, program_start & 0xFF)
        self._wr(SMPLRT_DIV, 4)
        self._wr(CONFIG, 0x03)
        self._wr(GYRO_CONFIG, 0x18)
        self._wr(INT_ENABLE, 0x12)
        self._wr(USER_CTRL, USER_FIFO_RESET | USER_DMP_RESET)
        self._wr(USER_CTRL, USER_DMP_EN | USER_FIFO_EN)

    def fifo_count(self) -> int:
        hi, lo = self.bus.read_i2c_block_data(self.address, FIFO_COUNT_H, 2)
        return (hi << 8) | lo

    def reset_fifo(self) -> None:
        self._wr(USER_CTRL, USER_DMP_EN | USER_FIFO_EN | USER_FIFO_RESET)

    def _read_fifo(self, n: int) -> bytes:
        out = bytearray()
        while len(out) < n:
            out += bytes(self.bus.read_i2c_block_data(self.address, FIFO_R_W, min(MAX_BLOCK, n - len(out))))
        return bytes(out)

    def poll(self, now: float) -> ImuSample | None:
        """Read all whole packets waiting; returns the newest, None when none is complete.

        On FIFO overflow (or a count that is not whole packets at a full FIFO) the FIFO is reset and
        None returned: the next packet starts aligned.
        """
        try:
            status = self._rd(INT_STATUS)
            count = self.fifo_count()
            if status & INT_FIFO_OFLOW or count >= FIFO_SIZE:
                self.overflows += 1
                log.warning("MPU-6050 FIFO overflow (%d bytes); resetting", count)
                self.reset_fifo()
                return None
            packets = count // PACKET_SIZE
            if packets == 0:
                return None
            data = self._read_fifo(packets * PACKET_SIZE)
        except OSError as exc:
            raise ImuError(f"I2C: {exc}") from exc
        quat, gyro = decode_dmp_packet(data[-PACKET_SIZE:], self.gyro_lsb_per_dps)
        self.last = ImuSample(quat, gyro, now)
        return self.last

    def read(self, now: float) -> ImuSample:
        sample = self.poll(now)
        if sample is not None:
            return sample
        if self.last is None or now - self.last.timestamp > self.max_age_s:
            raise ImuError(f"no IMU packet for more than {self.max_age_s * 1e3:.0f} ms")
        return self.last


class EmulatedImu:
    """An orientation source reading a plant's torso (for the emulator); `lost` simulates a dead IMU."""

    def __init__(self, imu_fn: Callable[[], tuple[np.ndarray, np.ndarray]]) -> None:
        self.imu_fn = imu_fn
        self.lost = False

    def read(self, now: float) -> ImuSample:
        if self.lost:
            raise ImuError("emulated IMU lost")
        quat, gyro = self.imu_fn()
        return ImuSample(np.asarray(quat, dtype=float), np.asarray(gyro, dtype=float), now)
