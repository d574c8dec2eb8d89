"""Opening the real robot's devices: the four CyberGear buses, the power board, the MPU-6050.

Every bus is opened before any motor is enabled, so an unknown or absent channel ends the start with
a `ChannelError` naming it and no motor powered.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Sequence

import can

from robot.deploy_config import DeployConfig
from robot.driver import CyberGearBus
from robot.errors import ChannelError, ImuError
from robot.imu import Mpu6050Dmp
from robot.power_board import PowerBoard
from robot.runtime import LEG_NAMES

log = logging.getLogger(__name__)


def parse_channels(text: str, count: int = len(LEG_NAMES)) -> list[str]:
    """'can0,can1,can2,can3' -> the list; ChannelError unless exactly `count` distinct names."""
    channels = [c.strip() for c in text.split(",") if c.strip()]
    if len(channels) != count or len(set(channels)) != count:
        raise ChannelError(f"--can needs {count} distinct channels (FL, FR, RL, RR), got {text!r}")
    return channels


def open_bus(interface: str, channel: str, *, fd: bool = False) -> can.BusABC:
    """One python-can bus; ChannelError with the channel's name when it cannot be opened."""
    linux = sys.platform.startswith("linux")
    if interface == "socketcan" and linux and not Path("/sys/class/net", channel).exists():
        raise ChannelError(
            f"CAN channel {channel!r} does not exist (no /sys/class/net/{channel}); bring it up with: "
            f"ip link set {channel} up type can bitrate 1000000 restart-ms 100")
    try:
        return can.Bus(interface=interface, channel=channel, fd=fd)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise ChannelError(f"cannot open CAN channel {channel!r} ({interface}): {exc}") from None


def open_legs(config: DeployConfig, channels: Sequence[str], interface: str) -> list[CyberGearBus]:
    """Open all four leg buses (closing those already opened if one fails)."""
    opened: list[can.BusABC] = []
    try:
        for ch in channels:
            opened.append(open_bus(interface, ch))
    except ChannelError:
        for bus in opened:
            bus.shutdown()
        raise
    c = config.can
    return [CyberGearBus(bus, c.motor_ids[leg], host_id=c.host_id, ranges=config.ranges,
                         reply_timeout_s=c.reply_timeout_s, name=f"{LEG_NAMES[leg]}:{channels[leg]}")
            for leg, bus in enumerate(opened)]


def open_power_board(config: DeployConfig) -> PowerBoard | None:
    """The power board, or None (logged) when it is disabled or cannot be opened: energy is telemetry,
    not a safety input."""
    p = config.power_board
    if not p.enabled:
        return None
    try:
        bus = open_bus(p.interface, p.channel, fd=True)
    except ChannelError as exc:
        log.warning("power board unavailable, running without energy readings: %s", exc)
        return None
    return PowerBoard(bus, p.board_id, p.host_id)


def open_imu(config: DeployConfig) -> Mpu6050Dmp:
    """The MPU-6050 on I2C via smbus2, DMP image uploaded and configured."""
    try:
        import smbus2  # type: ignore[import-not-found]
    except ImportError:
        raise ChannelError("the MPU-6050 reader needs smbus2 on the robot: pip install smbus2") from None
    image_path = Path(config.imu.dmp_image)
    if not image_path.is_file():
        raise ChannelError(f"DMP image {image_path} not found (deploy.toml imu.dmp_image)")
    try:
        bus = smbus2.SMBus(config.imu.i2c_bus)
    except OSError as exc:
        raise ChannelError(f"cannot open I2C bus {config.imu.i2c_bus}: {exc}") from None
    imu = Mpu6050Dmp(bus, config.imu.address, max_age_s=config.safety.imu_timeout_s)
    try:
        imu.configure(image_path.read_bytes())
    except (OSError, ImuError) as exc:
        where = f"MPU-6050 at {config.imu.address:#04x} on I2C {config.imu.i2c_bus}"
        raise ChannelError(f"{where}: {exc}") from None
    return imu
