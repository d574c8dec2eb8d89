"""The emulator is as strict as a motor and never dies (issue 18 item 5): malformed frames and bad
parameter or id requests cost at most one reply, its threads survive anything, and a third-party
CyberGear driver written for real motors (python-cybergear, a dev dependency) works against it."""

import itertools
import struct
import threading
import time

import can
import pytest

from robot import cybergear as cg
from robot import cybergear_params as cgp
from robot.emulator import EmulatedRobot
from robot.plant import FirstOrderPlant

_n = itertools.count()
IDS = [[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12]]


@pytest.fixture
def emu(kit):
    channels = [f"strict-{next(_n)}-{leg}" for leg in range(4)]
    robot = EmulatedRobot(FirstOrderPlant(12, q0=kit.standing), channels, IDS).start()
    host = can.Bus(interface="virtual", channel=channels[0], receive_own_messages=False)
    yield robot, host
    host.shutdown()
    robot.stop()


def _ask(host, arbitration_id, data=None, timeout=0.2, **kw):
    """Send one frame; the replies within `timeout`."""
    host.send(can.Message(arbitration_id=arbitration_id, data=data, **kw))
    replies, deadline = [], time.monotonic() + timeout
    while (msg := host.recv(max(deadline - time.monotonic(), 0))) is not None:
        replies.append(msg)
    return replies


def _probe_answered(host, motor_id=1):
    replies = _ask(host, cg.make_id(cg.CommType.GET_ID, 0xFD, motor_id), bytes(8), timeout=0.1)
    return [cg.split_id(r.arbitration_id) for r in replies] == [(0, motor_id, 0xFE)]


BAD_FRAMES = [
    ("standard id", dict(arbitration_id=0x301, data=bytes(8), is_extended_id=False)),
    ("remote frame", dict(arbitration_id=cg.make_id(cg.CommType.ENABLE, 0xFD, 1), is_remote_frame=True, dlc=8)),
    ("error frame", dict(arbitration_id=0, is_error_frame=True, data=bytes(8))),
    ("FD frame", dict(arbitration_id=cg.make_id(cg.CommType.ENABLE, 0xFD, 1), data=bytes(8), is_fd=True)),
    ("type 1 with DLC 3", dict(arbitration_id=cg.make_id(cg.CommType.OPERATION, 0x7FFF, 1), data=bytes(3))),
    ("type 3 with DLC 0", dict(arbitration_id=cg.make_id(cg.CommType.ENABLE, 0xFD, 1), data=b"")),
    ("unknown type 11", dict(arbitration_id=cg.make_id(11, 0xFD, 1), data=bytes(8))),
    ("type 9 read of a string entry (Name)", dict(arbitration_id=cg.make_id(cg.CommType.READ_CONFIG, 0xFD, 1),
                                                  data=bytes(8))),
    ("type 2 sent to a motor", dict(arbitration_id=cg.make_id(cg.CommType.FEEDBACK, 0xFD, 1), data=bytes(8))),
    ("read of an unknown parameter", dict(arbitration_id=cg.make_id(cg.CommType.READ_PARAM, 0xFD, 1),
                                          data=struct.pack("<HHI", 0x7FFF, 0, 0))),
    ("CAN id 200", dict(arbitration_id=cg.make_id(cg.CommType.SET_CAN_ID, (200 << 8) | 0xFD, 1), data=bytes(8))),
    ("CAN id taken on the bus", dict(arbitration_id=cg.make_id(cg.CommType.SET_CAN_ID, (2 << 8) | 0xFD, 1),
                                     data=bytes(8))),
    ("frame to motor id 127 (not on the bus)", dict(arbitration_id=cg.make_id(cg.CommType.ENABLE, 0xFD, 127),
                                                    data=bytes(8))),
]


@pytest.mark.parametrize("name, frame", BAD_FRAMES, ids=[b[0] for b in BAD_FRAMES])
def test_a_malformed_frame_gets_no_reply_changes_nothing_and_the_next_is_answered(emu, name, frame):
    robot, host = emu
    before = [(m.motor_id, m.mode, m.command) for m in robot.all_motors()]
    assert _ask(host, **frame, timeout=0.05) == []
    assert [(m.motor_id, m.mode, m.command) for m in robot.all_motors()] == before
    assert _probe_answered(host)
    assert all(t.is_alive() for t in robot._threads)


@pytest.mark.parametrize("name, value", [("limit_torque", 50.0), ("limit_torque", float("nan")),
                                         ("limit_torque", -1.0), ("limit_cur", 40.0), ("run_mode", 9),
                                         ("mechPos", 1.0)])
def test_a_bad_parameter_write_is_answered_and_refused(emu, name, value):
    robot, host = emu
    p = cgp.param(name)
    raw = struct.pack("<f", value) if p.kind == "f32" else struct.pack("<I", value)
    before = robot.motor(1).params[name]
    replies = _ask(host, cg.make_id(cg.CommType.WRITE_PARAM, 0xFD, 1), struct.pack("<HH", p.index, 0) + raw)
    assert [cg.split_id(r.arbitration_id)[0] for r in replies] == [cg.CommType.FEEDBACK]  # one reply
    assert robot.motor(1).params[name] == before and robot.refused_writes == 1


def _write(host, motor_id, index, raw: bytes):
    return _ask(host, cg.make_id(cg.CommType.WRITE_PARAM, 0xFD, motor_id), struct.pack("<HH", index, 0) + raw)


def test_a_write_to_an_unknown_index_is_answered_and_changes_nothing(emu):
    robot, host = emu
    before = (dict(robot.motor(1).params), dict(robot.motor(1).config))
    replies = _write(host, 1, 0x7FFF, struct.pack("<f", 1.0))
    assert [cg.split_id(r.arbitration_id) for r in replies] == [(cg.CommType.FEEDBACK, (0 << 14) | 1, 0xFD)]
    assert (robot.motor(1).params, robot.motor(1).config) == before and robot.refused_writes == 1


@pytest.mark.parametrize("name, value, kept", [("cur_kp", 1e38, True), ("cur_kp", -0.1, True),
                                               ("spd_ki", 250.0, True), ("cur_kp", 0.5, False)])
def test_gains_outside_the_firmware_range_are_refused(emu, name, value, kept):
    robot, host = emu
    p = cgp.param(name)
    before = robot.motor(1).params[name]
    replies = _write(host, 1, p.index, struct.pack("<f", value))
    assert [cg.split_id(r.arbitration_id)[0] for r in replies] == [cg.CommType.FEEDBACK]  # answered
    assert robot.motor(1).params[name] == (before if kept else pytest.approx(value))
    assert robot.refused_writes == int(kept)
    if kept:
        with pytest.raises(ValueError, match="outside"):  # the host side never sends it either
            p.pack(value)


def test_the_mcu_uid_is_fixed_not_the_motor_id(emu, kit):
    robot, host = emu
    uids = [m.uid for m in robot.all_motors()]
    assert len(set(uids)) == 12 and all(len(u) == 8 for u in uids)
    uid = robot.motor(1).uid
    replies = _ask(host, cg.make_id(cg.CommType.SET_CAN_ID, (20 << 8) | 0xFD, 1), bytes([1]) + bytes(7))
    assert [cg.decode_uid_reply(cg.Frame(r.arbitration_id, bytes(r.data))) for r in replies] == [(20, uid)]
    replies = _ask(host, cg.make_id(cg.CommType.GET_ID, 0xFD, 20), bytes(8))
    assert [bytes(r.data) for r in replies] == [uid]  # the id changed, the UID did not
    other = EmulatedRobot(FirstOrderPlant(12, q0=kit.standing), [f"uid-{next(_n)}-{i}" for i in range(4)],
                          [[21, 22, 23], [24, 25, 26], [27, 28, 29], [30, 31, 32]])
    try:
        assert [m.uid for m in other.all_motors()] == uids  # other ids, the same MCUs
    finally:
        other.stop()


def test_can_timeout_is_read_with_type_9_and_written_with_type_18(emu):
    robot, host = emu
    p = cgp.config_param("CAN_TIMEOUT")
    assert [cg.split_id(r.arbitration_id)[0] for r in _write(host, 2, p.index, struct.pack("<I", 250))] == [2]
    replies = _ask(host, cg.make_id(cg.CommType.READ_CONFIG, 0xFD, 2), struct.pack("<H", p.index) + bytes(6))
    assert [cg.split_id(r.arbitration_id) for r in replies] == [(cg.CommType.READ_CONFIG, 2, 0xFD)]
    assert bytes(replies[0].data) == struct.pack("<HBBI", 0x200C, 0x04, 0, 250)  # index, u32 type code, value
    assert robot.motor(2).config["CAN_TIMEOUT"] == 250 and robot.motor(2).can_timeout_s == pytest.approx(0.25)
    assert [cg.split_id(r.arbitration_id)[0] for r in _write(host, 2, p.index, struct.pack("<I", 100_001))] == [2]
    assert robot.motor(2).config["CAN_TIMEOUT"] == 250 and robot.refused_writes == 1  # above 100000: refused
    robot.ignore_config_writes = True
    _write(host, 2, p.index, struct.pack("<I", 500))
    assert robot.motor(2).config["CAN_TIMEOUT"] == 250 and robot.refused_writes == 2


def test_a_handler_bug_costs_one_reply_never_the_thread(emu, monkeypatch):
    robot, host = emu
    real, calls = robot._feedback, []

    def once_broken(m, host_id=None):
        calls.append(m.motor_id)
        if len(calls) == 1:
            raise ZeroDivisionError("injected")
        return real(m, host_id)

    monkeypatch.setattr(robot, "_feedback", once_broken)
    enable = cg.make_id(cg.CommType.ENABLE, 0xFD, 1)
    assert _ask(host, enable, bytes(8), timeout=0.05) == []
    assert robot.handler_errors == 1 and all(t.is_alive() for t in robot._threads)
    assert len(_ask(host, enable, bytes(8))) == 1


def test_a_bus_error_does_not_end_the_serving_thread(emu, monkeypatch):
    robot, host = emu
    bus = robot.buses[0]
    real, failures = bus.recv, []

    def flaky(timeout=None):
        if len(failures) < 3:
            failures.append(1)
            raise can.CanOperationError("injected: bus off")
        return real(timeout)

    monkeypatch.setattr(bus, "recv", flaky)
    time.sleep(0.1)
    assert len(failures) == 3 and all(t.is_alive() for t in robot._threads)
    assert _probe_answered(host)


def test_replies_go_to_the_host_id_of_the_request(emu):
    _robot, host = emu
    index = cgp.param("limit_torque").index
    for host_id in (0x00, 0xFD, 0x42):
        replies = _ask(host, cg.make_id(cg.CommType.READ_PARAM, host_id, 3), struct.pack("<HHI", index, 0, 0))
        assert [cg.split_id(r.arbitration_id) for r in replies] == [(cg.CommType.READ_PARAM, 3, host_id)]


def test_duplicate_ids_on_one_bus_are_refused_when_built(kit):
    with pytest.raises(ValueError, match="repeat an id"):
        EmulatedRobot(FirstOrderPlant(12), [f"dup-{next(_n)}-{i}" for i in range(4)], [[1, 1, 3]] + IDS[1:])


# ----- python-cybergear (grrodre/cybergear on PyPI), written against real motors ----------------------------
def test_python_cybergear_scans_probes_configures_and_drives_the_emulator(emu):
    from cybergear import CyberGearMotor

    robot, host = emu
    host.shutdown()  # the library opens its own bus on the channel
    config = {"interface": "virtual", "channel": robot.channels[0]}
    found = CyberGearMotor.scan(bus_config=config, timeout=0.3)  # type 0 with DLC 1 to ids 1..127
    assert [cid for cid, _uid in found] == [1, 2, 3]
    assert found[1][1] == robot.motor(2).uid

    motor = CyberGearMotor(bus_config=config, can_id=2, poll_interval=None)  # its own DLC-1 probe
    try:
        assert motor.device_id == robot.motor(2).uid.hex()
        params = threading.Event()
        motor.add_parameter_listener(lambda name, value: params.set() if name == "limit_torque" else None)
        motor.limit_torque = 7.5
        motor._fetch_parameter_list()  # what its poller sends: a type-17 read of every parameter
        assert params.wait(1.0)
        deadline = time.monotonic() + 1.0
        while motor.mech_pos is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert motor.limit_torque == pytest.approx(7.5) and robot.motor(2).params["limit_torque"] == 7.5
        assert motor.mech_pos == pytest.approx(kit_standing(robot, 2), abs=1e-4)

        motor.enable()  # type 4 then type 3
        _wait(lambda: robot.motor(2).enabled)
        motor.motor_control(torque=0.5, position=0.3, velocity=0.0, kp=20.0, kd=0.5)
        _wait(lambda: robot.motor(2).command is not None)
        cmd = robot.motor(2).command
        assert cmd.position == pytest.approx(0.3, abs=1e-3) and cmd.kp == pytest.approx(20.0, abs=0.01)
        assert cmd.torque == pytest.approx(0.5, abs=1e-3)
        _wait(lambda: motor.feedback.mode == cg.Mode.RUN)

        motor.run_mode = "speed"  # refused by a running motor: stop first
        motor.limit_torque = 7.5
        time.sleep(0.05)
        assert robot.motor(2).params["run_mode"] == 0
        motor.emergency_brake()  # type 20, reverse-engineered
        _wait(lambda: not robot.motor(2).enabled)
        motor.enable()
        _wait(lambda: robot.motor(2).enabled)
        motor.disable()
        _wait(lambda: not robot.motor(2).enabled)
        motor.set_watchdog_timeout(500)  # its type-18 write of 0x200C CAN_TIMEOUT, in its milliseconds
        _wait(lambda: robot.motor(2).config["CAN_TIMEOUT"] == 500)
    finally:
        motor.close()
    assert all(t.is_alive() for t in robot._threads) and robot.handler_errors == 0


def kit_standing(robot, motor_id):
    m = robot.motor(motor_id)
    return (robot.plant.state().q[m.joint] - m.offset) / m.sign - m.zero


def _wait(cond, timeout=1.0):
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.005)
