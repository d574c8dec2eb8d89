"""power_dist register frames and the MPU-6050 DMP reader against hand-built bytes."""

import itertools
import math
import struct

import can
import numpy as np
import pytest

from robot import imu as mi
from robot import power_board as pb
from robot.errors import ImuError, PowerBoardError

_n = itertools.count()


# ----- power board --------------------------------------------------------------------------
def test_query_bytes_and_ids():
    assert pb.QUERY == bytes([0x18, 0x04, 0x10])
    assert pb.query_id(32, 0) == 0x8020 and pb.reply_id(32, 0) == 0x2000
    assert pb.pad_fd(bytes(19)) == bytes(19) + b"\x50"
    assert len(pb.pad_fd(bytes(9))) == 12
    assert pb.encode_varuint(300) == bytes([0xAC, 0x02]) and pb.decode_varuint(bytes([0xAC, 0x02]), 0) == (300, 2)
    assert pb.encode_read("int8", 0x000, 1) == bytes([0x11, 0x00])


def test_decode_hand_built_reply():
    # 28 04 10 + LE int32: 24000 mV, 1500 mA, 35500 m°C, 123456 µWh, padded with 0x50 to 20 bytes
    data = bytes.fromhex("280410" "c05d0000" "dc050000" "ac8a0000" "40e20100" "50")
    reading = pb.decode_reading(pb.parse_frame(data))
    assert reading.voltage_v == pytest.approx(24.0)
    assert reading.current_a == pytest.approx(1.5)
    assert reading.temperature_c == pytest.approx(35.5)
    assert reading.energy_uwh == 123456
    assert reading.power_w == pytest.approx(36.0)


def test_state_subframe_nan_and_errors():
    regs = pb.parse_frame(bytes.fromhex("210002" "50" "50"))
    assert regs == {0x000: 2}
    nan = struct.pack("<i", pb.INT32_MIN)
    reading = pb.decode_reading(pb.parse_frame(bytes.fromhex("280410") + nan * 4))
    assert math.isnan(reading.voltage_v) and reading.energy_uwh is None
    with pytest.raises(PowerBoardError, match="read error 3"):
        pb.parse_frame(bytes.fromhex("311003"))
    with pytest.raises(PowerBoardError, match="truncated"):
        pb.parse_frame(bytes.fromhex("280410c05d"))
    with pytest.raises(PowerBoardError, match="lacks"):
        pb.decode_reading({0x010: 1})


def test_energy_counter_wrap_restart_and_missing():
    c = pb.EnergyCounter()
    assert c.update(1_000_000) == 0.0  # the first reading is the reference
    assert c.update(3_000_000) == pytest.approx(2.0)
    c2 = pb.EnergyCounter()
    c2.update(2_147_483_000)
    c2.update(-2_147_483_000)  # wrapped: 2^32 - 2*2147483000 = 1296 µWh
    assert c2.total_uwh == 1296 and c2.wraps == 1
    c.update(None)
    assert c.update(500_000) == pytest.approx(2.5)  # board restarted: 0.5 Wh since then
    assert c.restarts == 1


def test_emulated_board_round_trip_over_virtual_fd():
    ch = f"pb-test-{next(_n)}"
    board = pb.EmulatedPowerBoard(ch, lambda: 100.0).start()
    bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    try:
        reader = pb.PowerBoard(bus, timeout_s=0.2)
        first = reader.read()
        board.advance(36.0)  # 100 W for 36 s = 1 Wh
        second = reader.read()
        assert first.voltage_v == pytest.approx(24.0) and second.current_a == pytest.approx(100 / 24, abs=1e-3)
        assert reader.energy.total_wh == pytest.approx(1.0, abs=1e-6)
        board.silent = True
        with pytest.raises(PowerBoardError, match="did not answer"):
            reader.read()
    finally:
        board.stop()
        bus.shutdown()


# ----- MPU-6050 DMP -------------------------------------------------------------------------
def packet(quat=(1.0, 0.0, 0.0, 0.0), gyro_raw=(0, 0, 0)) -> bytes:
    q = struct.pack(">4i", *(int(round(v * (1 << 30))) for v in quat))
    g = struct.pack(">3i", *(v << 16 for v in gyro_raw))
    return q + g + bytes(12) + bytes(2)


def test_decode_packet_hand_built():
    raw = bytes.fromhex("40000000" "00000000" "00000000" "00000000") + bytes.fromhex("00000000" "00000000" "00a40000") + bytes(14)
    quat, gyro = mi.decode_dmp_packet(raw)
    assert np.allclose(quat, [1, 0, 0, 0])
    assert gyro[2] == pytest.approx(10.0 * math.pi / 180)  # 164 LSB / 16.4 LSB/(°/s) = 10 °/s
    c = math.cos(0.3)
    quat, _ = mi.decode_dmp_packet(packet((c, math.sin(0.3), 0, 0), (-164, 0, 0)))
    assert np.allclose(quat, [c, math.sin(0.3), 0, 0], atol=1e-8)
    with pytest.raises(ImuError, match="42"):
        mi.decode_dmp_packet(raw[:28])
    with pytest.raises(ImuError, match="norm"):
        mi.decode_dmp_packet(bytes(42))


class FakeMpu:
    """An smbus2-like transport with a FIFO; records writes and block-read sizes."""

    def __init__(self):
        self.fifo = bytearray()
        self.status = 0
        self.writes = []
        self.block_sizes = []
        self.mem = {}
        self.bank = self.addr = 0
        self.corrupt_verify = False

    def read_byte_data(self, address, register):
        return {mi.INT_STATUS: self.status, mi.WHO_AM_I: 0x68}.get(register, 0)

    def write_byte_data(self, address, register, value):
        self.writes.append((register, value))
        if register == mi.USER_CTRL and value & mi.USER_FIFO_RESET:
            self.fifo.clear()
            self.status = 0
        if register == mi.BANK_SEL:
            self.bank = value
        if register == mi.MEM_START_ADDR:
            self.addr = value

    def read_i2c_block_data(self, address, register, length):
        self.block_sizes.append(length)
        if register == mi.FIFO_COUNT_H:
            return [len(self.fifo) >> 8, len(self.fifo) & 0xFF]
        if register == mi.MEM_R_W:
            data = self.mem[(self.bank, self.addr)][:length]
            return [b ^ 1 for b in data] if self.corrupt_verify else data
        out, self.fifo[:] = list(self.fifo[:length]), self.fifo[length:]
        return out

    def write_i2c_block_data(self, address, register, data):
        self.mem[(self.bank, self.addr)] = list(data)


def test_reader_takes_whole_packets_only_newest_wins():
    dev = FakeMpu()
    reader = mi.Mpu6050Dmp(dev)
    dev.fifo += packet((1, 0, 0, 0)) + packet((0, 1, 0, 0)) + packet()[:8]  # two and a bit
    s = reader.poll(1.0)
    assert np.allclose(s.quat_wxyz, [0, 1, 0, 0])
    assert len(dev.fifo) == 8  # the partial packet stays for next time
    assert max(dev.block_sizes) <= 32
    assert reader.poll(1.01) is None


def test_reader_resets_fifo_on_overflow_then_resyncs():
    dev = FakeMpu()
    reader = mi.Mpu6050Dmp(dev)
    dev.fifo += bytes(1024)
    dev.status = mi.INT_FIFO_OFLOW
    assert reader.poll(0.0) is None and reader.overflows == 1
    assert dev.fifo == bytearray()
    dev.fifo += packet()
    assert np.allclose(reader.poll(0.01).quat_wxyz, [1, 0, 0, 0])


def test_reader_stale_sample_raises():
    dev = FakeMpu()
    reader = mi.Mpu6050Dmp(dev, max_age_s=0.1)
    with pytest.raises(ImuError, match="no IMU packet"):
        reader.read(0.0)
    dev.fifo += packet()
    reader.read(1.0)
    assert reader.read(1.05).timestamp == 1.0  # recent enough: reuse
    with pytest.raises(ImuError):
        reader.read(1.2)


def test_dmp_upload_verifies_every_chunk():
    dev = FakeMpu()
    image = bytes(range(256)) * 2 + bytes(40)
    mi.Mpu6050Dmp(dev).upload_dmp(image)
    assert dev.mem[(1, 0x00)] == list(image[256:272]) and dev.mem[(2, 0x20)] == list(image[544:552])
    dev.corrupt_verify = True
    with pytest.raises(ImuError, match="verify failed at bank 0"):
        mi.Mpu6050Dmp(dev).upload_dmp(image)


def test_emulated_imu_lost():
    imu = mi.EmulatedImu(lambda: (np.array([1.0, 0, 0, 0]), np.zeros(3)))
    assert imu.read(0.0).quat_wxyz[0] == 1.0
    imu.lost = True
    with pytest.raises(ImuError):
        imu.read(0.02)
