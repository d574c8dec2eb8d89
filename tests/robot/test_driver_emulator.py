"""Driver <-> emulated motors over python-can's virtual bus."""

import itertools
import threading
import time

import can
import pytest

from robot import cybergear as cg
from robot.driver import CyberGearBus
from robot.emulator import EmulatedRobot
from robot.errors import BusError, MotorFault, MotorTimeout
from robot.plant import FirstOrderPlant

_n = itertools.count()


@pytest.fixture
def rig():
    """One leg: 3 emulated motors (ids 1, 2, 3) on a fresh virtual channel, and a driver for them."""
    ch = f"drv-test-{next(_n)}"
    plant = FirstOrderPlant(3)
    emu = EmulatedRobot(plant, [ch], [[1, 2, 3]], signs=[1, -1, 1], offsets=[0.0, 0.2, 0.0]).start()
    bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    drv = CyberGearBus(bus, [1, 2, 3], reply_timeout_s=0.1, name="FL:test")
    yield drv, emu, plant
    emu.stop()
    bus.shutdown()


def test_enable_sets_run_mode(rig):
    drv, emu, _ = rig
    fb = drv.enable(1)
    assert fb.mode == cg.Mode.RUN and fb.motor_id == 1 and fb.host_id == 0xFD
    assert emu.motor(1).enabled and not emu.motor(2).enabled


def test_operation_command_moves_the_plant(rig):
    drv, emu, plant = rig
    drv.enable(1)
    drv.command(1, cg.OperationCommand(position=0.5, kp=20.0, kd=0.5))
    emu.advance(1.0)
    fb = drv.command(1, cg.OperationCommand(position=0.5, kp=20.0, kd=0.5))
    assert fb.position == pytest.approx(0.5, abs=0.005)
    assert plant.q[0] == pytest.approx(0.5, abs=0.005)


def test_sign_and_offset_map_motor_to_joint(rig):
    drv, emu, plant = rig
    plant.q[1] = 0.5
    fb = drv.enable(2)  # joint = -motor + 0.2 -> motor = -(0.5 - 0.2)
    assert fb.position == pytest.approx(-0.3, abs=1e-3)


def test_set_zero_makes_present_position_read_zero(rig):
    drv, emu, plant = rig
    plant.q[0] = 0.3
    drv.enable(1)
    assert drv.set_zero(1).position == pytest.approx(0.0, abs=4e-4)
    drv.command(1, cg.OperationCommand(position=0.0, kp=20.0, kd=0.5))
    emu.advance(0.5)
    assert plant.q[0] == pytest.approx(0.3, abs=0.005)  # holding "zero" holds the old pose


def test_parameters_round_trip(rig):
    drv, emu, plant = rig
    drv.write_param(1, "limit_spd", 5.0)
    assert drv.read_param(1, "limit_spd") == pytest.approx(5.0)
    assert drv.read_param(1, "VBUS") == pytest.approx(24.0)
    assert drv.read_param(1, "run_mode") == 0
    plant.q[0] = 1.25
    assert drv.read_param(1, "mechPos") == pytest.approx(1.25)


def test_run_mode_write_refused_while_running(rig):
    drv, emu, _ = rig
    drv.enable(1)
    drv.write_param(1, "run_mode", 2)
    assert drv.read_param(1, "run_mode") == 0


def test_fault_bits_raise_motor_fault_and_stop_clears_them(rig):
    drv, emu, _ = rig
    drv.enable(1)
    emu.inject_fault(1, cg.FAULT_ENCODER)
    with pytest.raises(MotorFault, match="encoder") as info:
        drv.command(1, cg.OperationCommand())
    assert info.value.motor_id == 1 and info.value.bits == cg.FAULT_ENCODER
    assert drv.stop(1).faults.encoder  # a stop without clear keeps the fault
    assert not drv.stop(1, clear_faults=True).faults.any
    assert drv.enable(1).mode == cg.Mode.RUN


def test_silent_motor_times_out(rig):
    drv, emu, _ = rig
    emu.set_silent(2)
    t0 = time.monotonic()
    with pytest.raises(MotorTimeout) as info:
        drv.enable(2)
    assert info.value.motor_id == 2
    assert 0.1 <= time.monotonic() - t0 < 0.5


def test_probe_reports_missing_ids(rig):
    drv, emu, _ = rig
    assert drv.probe([1, 2, 3, 9]) == {1: True, 2: True, 3: True, 9: False}
    assert drv.device_uid(3) == emu.motor(3).uid


def test_emulator_rejects_standard_ids_and_short_frames(rig):
    drv, emu, _ = rig
    drv.bus.send(can.Message(arbitration_id=0x301, data=bytes(8), is_extended_id=False))
    drv.bus.send(can.Message(arbitration_id=0x0300FD01, data=bytes(4), is_extended_id=True))
    assert drv.receive(0.05) is None
    assert emu.invalid_frames == 2
    assert not emu.motor(1).enabled


def test_exchange_collects_all_replies_and_reports_missing(rig):
    drv, emu, _ = rig
    for m in (1, 2, 3):
        drv.enable(m)
    emu.set_silent(3)
    result = drv.exchange({m: cg.OperationCommand(kp=1.0) for m in (1, 2, 3)})
    assert sorted(result.feedback) == [1, 2]
    assert result.missing == [3]


def test_fault_report_arriving_during_collection_is_returned(rig):
    drv, emu, _ = rig
    drv.enable(1)
    drv.send_commands({1: cg.OperationCommand()})
    emu.send_fault_report(1, fault_word=1 << 3)  # over-voltage
    result = drv.collect_feedback([1], time.monotonic() + 0.5)
    assert 1 in result.feedback
    assert [r.names() for r in result.fault_reports] == [["over_voltage"]]


def test_fault_report_instead_of_a_reply_raises_motor_fault(rig):
    drv, emu, _ = rig
    emu.set_silent(1)
    timer = threading.Timer(0.005, lambda: emu.send_fault_report(1, fault_word=1 << 1))
    timer.start()
    with pytest.raises(MotorFault, match="driver_chip"):
        drv.enable(1)
    timer.join()


def test_error_frames_are_dropped_and_counted(rig):
    drv, emu, _ = rig
    emu.buses[0].send(can.Message(is_error_frame=True, arbitration_id=0, data=bytes(8)))
    assert drv.receive(0.05) is None
    assert drv.error_frames == 1


def test_closed_bus_is_a_bus_error(rig):
    drv, emu, _ = rig
    drv.bus.shutdown()
    with pytest.raises(BusError, match="FL:test"):
        drv.enable(1)


def test_status_bits_are_masked_when_matching(rig):
    drv, emu, _ = rig
    drv.enable(1)
    emu.inject_fault(1, cg.FAULT_HALL | cg.FAULT_UNDER_VOLTAGE)
    drv.send_commands({1: cg.OperationCommand()})
    result = drv.collect_feedback([1], time.monotonic() + 0.5)
    assert result.feedback[1].faults.hall and result.missing == []
