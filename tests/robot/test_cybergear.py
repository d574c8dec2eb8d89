"""CyberGear frames against hand-built frames from the protocol tables (HARDWARE.md §1)."""

import math
import struct

import pytest

from robot import cybergear as cg
from robot import cybergear_params as cgp


def test_type1_zero_torque_to_motor_1_has_the_documented_id():
    f = cg.encode_operation(1, cg.OperationCommand())
    assert f.arbitration_id == 0x017FFF01
    assert f.data == bytes.fromhex("7fff7fff00000000")


def test_type1_fields_big_endian_truncating():
    # pos 1.0 -> int(13.5*65535/25)=35388=0x8A3C; vel -2 -> 30583=0x7777; kp 20 -> 2621=0x0A3D;
    # kd 0.5 -> 6553=0x1999; torque 1.5 -> int(13.5*65535/24)=36863=0x8FFF (in the id).
    cmd = cg.OperationCommand(position=1.0, velocity=-2.0, kp=20.0, kd=0.5, torque=1.5)
    f = cg.encode_operation(5, cmd)
    assert f.arbitration_id == 0x018FFF05
    assert f.data == bytes.fromhex("8a3c77770a3d1999")
    motor, back = cg.decode_operation(f)
    assert motor == 5
    assert back.position == pytest.approx(1.0, abs=25 / 65535)
    assert back.torque == pytest.approx(1.5, abs=24 / 65535)
    assert back.kp == pytest.approx(20.0, abs=500 / 65535)


def test_feedback_running_no_fault_id():
    fb = cg.Feedback(1, 0xFD, cg.Mode.RUN, cg.FaultFlags(), 0.0, 0.0, 0.0, 25.0)
    assert cg.encode_feedback(fb).arbitration_id == 0x028001FD


def test_feedback_decode_hand_built_frame_with_faults():
    # mode 2 (bits 23..22), under-voltage (16) + over-temp (18), motor 1, host 0xFD
    frame = cg.Frame(0x028501FD, bytes.fromhex("8000ffff" "ffff" "0113"))
    fb = cg.decode_feedback(frame)
    assert (fb.motor_id, fb.host_id, fb.mode) == (1, 0xFD, 2)
    assert fb.faults.names() == ["under_voltage", "over_temperature"]
    assert fb.faults.bits == 0b101
    assert fb.position == pytest.approx(32768 * 25 / 65535 - 12.5)
    assert fb.velocity == pytest.approx(30.0)
    assert fb.torque == pytest.approx(12.0)
    assert fb.temperature_c == pytest.approx(27.5)


def test_uint16_mapping_edges():
    assert cg.float_to_uint(-12.5, -12.5, 12.5) == 0
    assert cg.float_to_uint(12.5, -12.5, 12.5) == 65535
    assert cg.float_to_uint(99.0, -12.5, 12.5) == 65535  # clamped
    assert cg.float_to_uint(-99.0, -12.5, 12.5) == 0
    assert cg.float_to_uint(0.0, -12.0, 12.0) == 32767  # 32767.5 truncated
    assert cg.uint_to_float(32767, -12.0, 12.0) == pytest.approx(-12.0 / 65535)  # decoded zero is negative
    assert cg.uint_to_float(0, 0.0, 5.0) == 0.0 and cg.uint_to_float(65535, 0.0, 5.0) == 5.0
    with pytest.raises(ValueError):
        cg.float_to_uint(math.nan, -1.0, 1.0)
    with pytest.raises(ValueError):
        cg.uint_to_float(65536, -1.0, 1.0)


def test_position_range_switch():
    assert cg.position_range("4pi") == pytest.approx(4 * math.pi)
    assert cg.position_range(12.5) == 12.5
    with pytest.raises(ValueError):
        cg.position_range(10.0)
    wide = cg.Ranges(position=cg.POSITION_RANGE_4PI)
    cmd = cg.OperationCommand(position=4 * math.pi)
    assert struct.unpack(">H", cg.encode_operation(1, cmd, wide).data[:2])[0] == 65535
    # +12.5 rad is not full scale under ±4π: the same number means a different raw value.
    raw_default = struct.unpack(">H", cg.encode_operation(1, cg.OperationCommand(position=2.0)).data[:2])[0]
    raw_wide = struct.unpack(">H", cg.encode_operation(1, cg.OperationCommand(position=2.0), wide).data[:2])[0]
    assert raw_default == int(14.5 * 65535 / 25) and raw_wide == int((2 + 4 * math.pi) * 65535 / (8 * math.pi))


def test_simple_requests():
    assert cg.encode_enable(127).arbitration_id == 0x0300FD7F
    stop = cg.encode_stop(127, clear_faults=True)
    assert stop.arbitration_id == 0x0400FD7F and stop.data == bytes([1, 0, 0, 0, 0, 0, 0, 0])
    assert cg.encode_stop(1, host_id=0x00).arbitration_id == 0x04000001
    assert cg.encode_set_zero(1).data[0] == 1 and cg.encode_set_zero(1).arbitration_id == 0x0600FD01
    assert cg.encode_set_can_id(127, 5).arbitration_id == 0x0705FD7F
    assert cg.encode_get_id(3).arbitration_id == 0x0000FD03
    assert cg.encode_set_bitrate(1, 500_000).data[0] == 2
    with pytest.raises(ValueError):
        cg.encode_enable(128)
    with pytest.raises(ValueError):
        cg.encode_enable(1, host_id=256)


def test_parameter_frames_little_endian():
    read = cgp.encode_read_param(1, cgp.param("run_mode"))
    assert read.arbitration_id == 0x1100FD01 and read.data == bytes.fromhex("0570000000000000")
    write = cgp.encode_write_param(1, cgp.param("limit_spd"), 2.0)  # 2.0f = 0x40000000
    assert write.arbitration_id == 0x1200FD01 and write.data == bytes.fromhex("1770000000000040")
    with pytest.raises(ValueError, match="read-only"):
        cgp.encode_write_param(1, cgp.param("VBUS"), 24.0)
    with pytest.raises(ValueError, match="outside"):
        cgp.encode_write_param(1, cgp.param("limit_torque"), 13.0)
    with pytest.raises(ValueError, match="known"):
        cgp.param("no_such")


def test_parameter_reply_decode():
    motor, index, value = cgp.decode_param_reply(cg.Frame(0x110001FD, bytes.fromhex("1c7000000000c041")))
    assert (motor, index, value) == (1, 0x701C, 24.0)
    motor, index, value = cgp.decode_param_reply(cg.Frame(0x110002FD, bytes.fromhex("0570000002000000")))
    assert (motor, index, value) == (2, 0x7005, 2)


def test_fault_report_decode():
    frame = cg.Frame(0x150001FD, struct.pack("<II", (1 << 16) | (1 << 0) | (0x03 << 8), 1))
    rep = cgp.decode_fault_report(frame)
    assert rep.motor_candidates == (1, 0xFD)
    assert rep.overload == 3
    assert rep.names() == ["over_temperature", "phase_a_over_current", "overload(0x03)", "over_temperature_warning"]


def test_uid_reply():
    f = cg.encode_uid_reply(7, bytes(range(8)))
    assert f.arbitration_id == 0x000007FE
    assert cg.decode_uid_reply(f) == (7, bytes(range(8)))
