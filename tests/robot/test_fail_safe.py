"""Injected faults of issue 18 item 3, each ending in a safe state: enable failure, policy failure,
an intermittent motor, the power board's counter, the motors' own torque limit, a CAN error storm."""

import logging

import can
import numpy as np
import pytest

from robot import observation as ob
from robot import power_board as pb
from robot import safety as sf
from robot.cybergear import Mode
from robot.telemetry import MemorySink, Telemetry


def _errors(caplog):
    return [r for r in caplog.records if r.levelno >= logging.ERROR]


def test_a_motor_that_fails_to_enable_stops_every_motor_already_enabled(rig, caplog):
    runtime, setup = rig(power_board=False)
    setup.emulator.fail_enable(5)  # FR hip_pitch: motors 1-4 are enabled before it
    with caplog.at_level(logging.INFO):
        report = runtime.run(1.0)
    assert not report.started and report.ticks == 0
    assert [t.kind for t in report.trips] == [sf.MOTOR_FAULT]
    assert "FR" in report.trips[0].detail and "motor 5" in report.trips[0].detail
    motors = setup.emulator.all_motors()
    assert [m.motor_id for m in motors if m.enabled_at is not None] == [1, 2, 3, 4]  # they were enabled
    assert all(m.mode == Mode.RESET and m.command is None for m in motors)  # and are stopped now
    errors = _errors(caplog)
    assert len(errors) == 1 and "motor 5" in errors[0].getMessage() and errors[0].exc_info is None


class _FailingPolicy:
    """Zero actions, then one bad output on call `at` (and every call after)."""

    def __init__(self, bad, at=10):
        self.bad, self.at, self.calls = bad, at, 0

    def __call__(self, obs):
        self.calls += 1
        if self.calls < self.at:
            return np.full(12, 0.5)
        if self.bad == "raise":
            raise RuntimeError("onnxruntime: [ONNXRuntimeError] : 6 : RUNTIME_EXCEPTION")
        out = np.full(12, 0.5)
        out[4] = {"nan": np.nan, "inf": np.inf, "big": 3.0, "short": None}[self.bad]
        return out if self.bad != "short" else np.zeros(7)


@pytest.mark.parametrize("bad", ["raise", "nan", "inf", "big", "short"])
def test_a_bad_policy_output_damps_in_the_same_period_with_one_line(rig, caplog, bad):
    policy = _FailingPolicy(bad)
    runtime, setup = rig(policy=policy, power_board=False)
    with caplog.at_level(logging.INFO):
        report = runtime.run(1.0, shutdown=False)
    assert [t.kind for t in report.trips] == [sf.POLICY_OUTPUT]
    t_fault = report.trips[0].time
    assert t_fault == pytest.approx((policy.at - 1) * 0.02)
    damped = [m.damped_since for m in setup.emulator.all_motors()]
    assert all(t == pytest.approx(t_fault) for t in damped), damped  # the same control period
    errors = _errors(caplog)
    assert len(errors) == 1 and errors[0].exc_info is None and "\n" not in errors[0].getMessage()
    # the raw output never entered the observation: previous actions are the last good ones
    prev_actions = runtime.history.reshape(-1, ob.DEFAULT_LAYOUT.size // ob.DEFAULT_LAYOUT.history)[:, -12:]
    assert np.all(np.isfinite(prev_actions)) and np.max(np.abs(prev_actions)) <= 0.5 + 1e-9
    assert np.allclose(runtime.action, 0.5)


def test_an_intermittent_motor_is_counted_reported_and_trips_past_the_rate(rig):
    sink = MemorySink()
    runtime, setup = rig(telemetry=Telemetry([sink], 25.0, 0.2), power_board=False)
    for leg in setup.hardware.legs:
        leg.reply_timeout_s = 0.1  # each dropped reply costs this (wall clock), not the emulator's 0.5 s
    setup.clock.at(0.2, lambda: setup.emulator.set_intermittent(2, 20))  # FL hip_pitch: 5 %, under the rate
    setup.clock.at(0.6, lambda: setup.emulator.set_intermittent(7, 8))  # RL hip_abduction: 12.5 %
    report = runtime.run(3.0, shutdown=False)
    assert [t.kind for t in report.trips][:1] == [sf.MISSING_FEEDBACK]
    assert "motor 7" in report.trips[0].detail and "intermittently" in report.trips[0].detail
    assert report.trips[0].time > 0.6 + 0.4  # only after more than 5 of its last 50 were missed
    missed = report.missed_replies
    assert set(missed) == {"FL (FL:can0) motor 2", "RL (RL:can2) motor 7"} and missed["RL (RL:can2) motor 7"] > 5
    assert missed["FL (FL:can0) motor 2"] >= 2  # counted, never tripped on
    assert all("motor 2" not in t.detail for t in report.trips)
    last = sink.samples[-1]["missed"]
    assert last[1] > 0 and last[6] > 0 and sum(last) == last[1] + last[6]
    assert all(m.damped_since is not None for m in setup.emulator.all_motors())


def test_energy_counter_small_decrease_is_no_restart_and_never_counted_twice():
    c = pb.EnergyCounter()
    for raw in (1_000, 50_000, 48_000, 49_000, 60_000):  # regeneration: down 2 mWh, then up again
        c.update(raw)
    assert c.total_uwh == 59_000 and c.restarts == 0 and c.decreases == 1
    c.update(60_000 - 999_000)  # still regeneration (under 1 Wh below the high)
    c.update(61_000)
    assert c.total_uwh == 60_000 and c.restarts == 0
    c.update(2_000_000)
    c.update(500)  # 2 Wh drop: the board restarted, 500 µWh since then
    assert c.restarts == 1 and c.total_uwh == 60_000 + 1_939_000 + 500


def test_the_torque_limit_reaches_the_motors_own_parameter(rig):
    runtime, setup = rig(control={"torque_limit": 8.0}, power_board=False)
    assert runtime.start()
    assert all(m.params["limit_torque"] == pytest.approx(8.0) for m in setup.emulator.all_motors())
    assert runtime.report(0.0).torque_limit_nm == pytest.approx([8.0] * 12)


def test_a_motor_that_keeps_another_torque_limit_is_never_enabled(rig, caplog):
    runtime, setup = rig(control={"torque_limit": 8.0}, power_board=False)
    setup.emulator.freeze_param(4, "limit_torque")  # keeps the firmware default 12 N·m
    with caplog.at_level(logging.INFO):
        report = runtime.run(1.0)
    assert not report.started and [t.kind for t in report.trips] == [sf.MOTOR_CONFIG]
    assert "motor 4" in report.trips[0].detail and "12" in report.trips[0].detail
    assert all(m.enabled_at is None and not m.enabled for m in setup.emulator.all_motors())
    assert len(_errors(caplog)) == 1


def test_a_can_error_storm_is_logged_at_a_bounded_rate_and_counted(rig, caplog):
    sink = MemorySink()
    runtime, setup = rig(telemetry=Telemetry([sink], 25.0, 0.2), power_board=False)
    channel = setup.emulator.channels[1]
    noise = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)

    def storm():
        for _ in range(2000):
            noise.send(can.Message(arbitration_id=0, is_error_frame=True, data=bytes(8)))
        for _ in range(30):
            noise.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8)))

    setup.clock.at(0.3, storm)
    try:
        with caplog.at_level(logging.WARNING, logger="robot.driver"):
            report = runtime.run(1.0, shutdown=False)
    finally:
        noise.shutdown()
    counts = report.can["FR:can1"]
    assert counts["error_frames"] == 2000 and counts["dropped_frames"] >= 30
    logged = [r for r in caplog.records if r.name == "robot.driver"]
    assert 1 <= len(logged) <= 3  # at most one per ERROR_LOG_INTERVAL_S per bus
    assert sink.samples[-1]["error_frames"] == 2000 and sink.samples[-1]["dropped_frames"] >= 30
    assert report.trips == []  # error frames alone are counted, not a fault
