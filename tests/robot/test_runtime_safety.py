"""The runtime against emulated motors in simulated time: control law, coordinates, and every fault
ending in damping (Kp = 0, Kd > 0, τ = 0 to all motors) within 40 ms of simulated time."""

import socket
import time

import can
import numpy as np
import pytest

from robot import cybergear as cg
from robot import safety as sf
from robot.commands import CommandBounds, TcpCommandSource, VelocityCommand
from robot.spring import spring_torque

T_INJECT = 0.5
LIMIT = 0.040


def assert_damped_in_time(setup, t_fault, skip=()):
    motors = [m for m in setup.emulator.all_motors() if (m.leg, m.motor_id) not in skip]
    times = [m.damped_since for m in motors]
    assert all(t is not None for t in times), [(m.motor_id, m.damped_since) for m in motors]
    assert max(times) - t_fault <= LIMIT + 1e-9
    assert min(times) >= t_fault - 1e-9  # nothing damped before the fault
    for m in motors:  # the damping law itself
        assert m.command.kp == 0.0 and m.command.kd == pytest.approx(1.0, abs=1e-4)
        assert abs(m.command.torque) < 1e-3


def run_with_fault(runtime, setup, inject, seconds=1.0):
    setup.clock.at(T_INJECT, inject)
    return runtime.run(seconds, shutdown=False)


def test_no_fault_stands_and_sends_the_standing_pose(rig, kit):
    runtime, setup = rig()
    report = runtime.run(1.0, shutdown=False)
    assert report.trips == [] and report.ticks == 50
    assert np.allclose(setup.plant.q, kit.standing, atol=2e-3)
    assert all(m.damped_since is None and m.command.kp == pytest.approx(20.0, abs=0.01)
               for m in setup.emulator.all_motors())


def test_action_scaling_clipping_and_spring_feedforward(rig, kit):
    action = np.array([0.1, 0.1, 0.1] * 3 + [1.0, 1.0, 1.0])  # RR leg pushed into the bounds
    runtime, setup = rig(policy=lambda obs: action, design=(1.0, 1.0, 1.0, 50.0, 10.0))
    assert runtime.start()
    runtime.tick()
    standing, scale = np.array(kit.standing), np.array([0.4, 0.5, 1.2] * 4)
    want = np.clip(standing + scale * action, [-0.8, -0.6, -2.6] * 4, [0.8, 2.2, 0.6] * 4)
    got = np.array([m.command.position for m in setup.emulator.all_motors()])
    assert np.allclose(got, want, atol=4e-4)
    assert got[11] == pytest.approx(0.0, abs=4e-4)  # knee: -1.2 + 1.2 = 0
    tau_s = spring_torque(np, 0.6 - (-1.2), 50.0, 10.0)  # measured knee flexion 1.8 rad -> 5.75 N·m
    ff = np.array([m.command.torque for m in setup.emulator.all_motors()])
    assert np.allclose(ff, [0.0, tau_s, -tau_s] * 4, atol=1e-3)
    assert tau_s == pytest.approx(5.7475, abs=1e-3)


def test_default_stand_up_ramp_ends_on_a_clock_that_starts_at_zero(rig, kit):
    """The default 2 s ramp (what `dogger bundle` writes) hands over to the policy on a SimClock that
    starts at 0.0; a start time of 0 once read as "not started" and the policy never ran."""
    calls = []

    def policy(obs):
        calls.append(obs)
        return np.full(12, 0.1)

    runtime, setup = rig(policy=policy, control={"stand_up_s": 2.0})
    assert setup.clock.now() == 0.0
    runtime.run(1.9, shutdown=False)
    assert calls == []  # still ramping
    runtime.run(0.5, shutdown=False)
    assert 20 <= len(calls) <= 26  # the policy runs from t = 2 s at 50 Hz
    standing, scale = np.array(kit.standing), np.array([0.4, 0.5, 1.2] * 4)
    got = np.array([m.command.position for m in setup.emulator.all_motors()])
    assert np.allclose(got, standing + 0.1 * scale, atol=4e-4)


def test_motor_sign_and_zero_offset(rig, kit):
    sign = [1.0, -1.0, -1.0] * 2 + [-1.0, 1.0, 1.0] * 2
    offset = [0.0, 0.3, -0.2] * 4
    runtime, setup = rig(can={"motor_sign": sign, "zero_offset": offset})
    runtime.run(0.5, shutdown=False)
    assert np.allclose(setup.plant.q, kit.standing, atol=2e-3)  # joint space, as in training
    raw = np.array([m.command.position for m in setup.emulator.all_motors()])
    assert np.allclose(raw, np.array(sign) * (np.array(kit.standing) - np.array(offset)), atol=4e-4)


@pytest.mark.parametrize("kind, inject", [
    (sf.MOTOR_FAULT, lambda s: s.emulator.inject_fault(3, cg.FAULT_OVER_CURRENT)),
    (sf.MOTOR_FAULT, lambda s: s.emulator.send_fault_report(8, 1 << 4)),
    (sf.OVER_TEMPERATURE, lambda s: s.emulator.set_temperature(7, 78.0)),
    (sf.MOTOR_FAULT, lambda s: s.emulator.set_temperature(7, 85.0)),  # the firmware's own over-temp bit
    (sf.MOTOR_MODE, lambda s: setattr(s.emulator.motor(4), "mode", cg.Mode.RESET)),
    (sf.IMU_LOST, lambda s: setattr(s.imu, "lost", True)),
])
def test_fault_ends_in_damping_within_two_periods(rig, kind, inject):
    runtime, setup = rig()
    report = run_with_fault(runtime, setup, lambda: inject(setup))
    assert report.trips[0].kind == kind
    assert report.trips[0].time - T_INJECT <= LIMIT
    skip = {(1, 4)} if kind == sf.MOTOR_MODE else set()  # a motor in reset mode ignores type 1
    assert_damped_in_time(setup, T_INJECT, skip)
    assert report.ticks == 50  # the loop kept running, damping


def test_missing_feedback_ends_in_damping(rig):
    runtime, setup = rig()
    for leg in setup.hardware.legs:
        leg.reply_timeout_s = 0.1  # the silent motor costs this every period (wall clock), not 0.5 s
    silent = setup.emulator.motor(5)
    report = run_with_fault(runtime, setup, lambda: setup.emulator.set_silent(5))
    assert report.trips[0].kind == sf.MISSING_FEEDBACK and "motor 5" in report.trips[0].detail
    assert_damped_in_time(setup, T_INJECT, skip={(silent.leg, 5)})


def test_can_error_ends_in_damping(rig):
    runtime, setup = rig()
    bus = setup.hardware.legs[2].bus
    real_send, failures = bus.send, []

    def flaky(msg, timeout=None):
        if not failures and setup.clock.now() >= T_INJECT:
            failures.append(msg)
            raise can.CanOperationError("Transmit buffer full")
        return real_send(msg, timeout)

    bus.send = flaky
    report = runtime.run(1.0, shutdown=False)
    assert report.trips[0].kind == sf.CAN_ERROR and "Transmit buffer full" in report.trips[0].detail
    assert_damped_in_time(setup, T_INJECT)


def test_policy_output_nan_ends_in_damping(rig):
    clock_box = []
    runtime, setup = rig(policy=lambda obs: np.full(12, np.nan) if clock_box[0].now() >= T_INJECT else np.zeros(12))
    clock_box.append(setup.clock)
    report = runtime.run(1.0, shutdown=False)
    assert report.trips[0].kind == sf.POLICY_OUTPUT
    assert_damped_in_time(setup, T_INJECT)


def _send_and_wait(src, line: bytes, port: int, count: int) -> None:
    with socket.create_connection(("127.0.0.1", port)) as c:
        c.sendall(line)
        t0 = time.monotonic()
        while src.accepted + src.refused < count:
            if time.monotonic() - t0 > 2.0:
                raise AssertionError("command not processed")
            time.sleep(0.002)


def test_lost_command_stream_ends_in_damping(rig):
    holder = {}

    def factory(clock):
        holder["src"] = TcpCommandSource(CommandBounds(), timeout_s=0.5, clock=clock, first_message_s=5.0)
        return holder["src"]

    runtime, setup = rig(commands=factory)
    src = holder["src"]
    _send_and_wait(src, b'{"vx": 0.2, "vy": 0.0, "yaw": 0.0}\n', src.port, 1)  # at t = 0, then silence
    report = runtime.run(1.2, shutdown=False)
    assert report.trips[0].kind == sf.COMMAND_LOST
    assert 0.5 < report.trips[0].time <= 0.5 + LIMIT
    assert_damped_in_time(setup, 0.5)


def test_malformed_and_out_of_bound_commands_refused_runtime_keeps_running(rig):
    holder = {}

    def factory(clock):
        holder["src"] = TcpCommandSource(CommandBounds(), timeout_s=0.5, clock=clock)
        return holder["src"]

    runtime, setup = rig(commands=factory)
    src = holder["src"]
    lines = [b'{"vx": 0.1, "vy": 0.0, "yaw": 0.0}\n', b"{broken\n", b'{"vx": 3.0, "vy": 0.0, "yaw": 0.0}\n',
             b'{"vx": 0.1}\n', b'{"vx": 0.1, "vy": 0.0, "yaw": "left"}\n', b'{"vx": 0.3, "vy": 0.2, "yaw": -0.5}\n']
    for k, line in enumerate(lines):
        setup.clock.at(0.05 * (k + 1), lambda line=line, k=k: _send_and_wait(src, line, src.port, k + 1))
    report = runtime.run(0.6, shutdown=False)
    assert (src.accepted, src.refused) == (2, 4)
    assert report.trips == [] and report.commands_refused == 4 and report.ticks == 30
    assert runtime.command == VelocityCommand(0.3, 0.2, -0.5)
    obs_cmd = runtime.history[0, 5:8]
    assert np.allclose(obs_cmd, [0.3, 0.2, -0.5])
    assert all(m.damped_since is None for m in setup.emulator.all_motors())


def test_bundle_not_matching_the_motors_enables_nothing(rig):
    ids = [[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 99]]
    runtime, setup = rig(emulated_ids=ids)
    report = runtime.run(1.0)
    assert not report.started and report.ticks == 0
    assert report.trips[0].kind == sf.MOTOR_MISMATCH and "RR" in report.trips[0].detail
    assert "motor 12" in report.trips[0].detail
    assert not any(m.enabled for m in setup.emulator.all_motors())


def test_shutdown_damps_then_stops_every_motor(rig):
    runtime, setup = rig()
    runtime.run(0.2)
    assert not any(m.enabled for m in setup.emulator.all_motors())
    assert all(m.damped_since is not None for m in setup.emulator.all_motors())


def test_real_clock_keeps_the_50hz_period(rig):
    from robot.clock import RealClock

    runtime, setup = rig()
    runtime.clock = RealClock()
    t0 = time.monotonic()
    report = runtime.run(0.4, shutdown=False)
    elapsed = time.monotonic() - t0
    assert report.trips == []
    assert elapsed >= 0.38
    assert 10 <= report.ticks <= 21  # 0.4 s at 50 Hz, never faster (fewer if the machine is loaded)
