"""Issue 29 item 2: trips for what a person would stop the robot for, one injected fault each, on the real
runtime against emulated motors: torso tilt, a fall, a joint outside its range, board current or power,
motor temperature (the emulator's I²R thermal model), a tracking error that stays large. On a trip:
damping in the same control period, then every motor stopped, one line naming the cause, telemetry
kept."""

import logging
import math

import numpy as np
import pytest

from robot import emulator as em
from robot import safety as sf
from robot.cybergear import Mode
from robot.telemetry import MemorySink, Telemetry

T_INJECT = 0.5


def quat_about_x(deg):
    half = math.radians(deg) / 2
    return np.array([math.cos(half), math.sin(half), 0.0, 0.0])


def run_until_stopped(runtime, seconds=3.0):
    """`robot run`'s ending: damp after a trip (here 0.2 s), then stop every motor."""
    return runtime.run(seconds, stop_after_trip_s=0.2)


def assert_tripped_safely(report, setup, sink, caplog, kind, t_trip, words):
    """The first trip is `kind` at `t_trip`, every motor got damping in that very period, then a stop;
    one ERROR line names the cause; telemetry holds the damping state and its reason."""
    assert report.trips[0].kind == kind, report.trips
    assert report.trips[0].time == pytest.approx(t_trip)
    for w in words:
        assert w in report.trips[0].detail, report.trips[0].detail
    motors = setup.emulator.all_motors()
    assert [m.damped_since for m in motors] == pytest.approx([t_trip] * 12)  # the same control period
    assert all(m.mode == Mode.RESET and not m.enabled for m in motors)  # then stopped
    assert report.motors_not_stopped() == []
    assert report.duration_s == pytest.approx(t_trip + 0.2)  # damped 0.2 s, then stopped
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and f"{kind}: " in errors[0] and "\n" not in errors[0]
    after = [s for s in sink.samples if s["t"] >= t_trip]
    assert after and all(s["state"] == "damping" and s["reason"].startswith(f"{kind}: ") for s in after)
    assert [s["state"] for s in sink.samples if s["t"] < t_trip - 1e-9] == ["running"] * len(
        [s for s in sink.samples if s["t"] < t_trip - 1e-9])


@pytest.fixture
def traced(rig):
    """rig(...) with telemetry into a MemorySink: (runtime, setup, sink)."""
    def make(**kw):
        sink = MemorySink()
        runtime, setup = rig(telemetry=Telemetry([sink], 25.0, 0.2), **kw)
        return runtime, setup, sink
    return make


def test_torso_tilt(traced, caplog):
    runtime, setup, sink = traced(power_board=False)
    setup.clock.at(T_INJECT, lambda: setattr(setup.imu, "imu_fn", lambda: (quat_about_x(50.0), np.zeros(3))))
    with caplog.at_level(logging.INFO):
        report = run_until_stopped(runtime)
    assert_tripped_safely(report, setup, sink, caplog, sf.TILT, T_INJECT, ["tilted 50.0°", "max_tilt_deg 45"])


@pytest.mark.parametrize("tilt, rate_dps, kind", [
    (25.0, 120.0, sf.FALL),  # tilted and still rotating: falling
    (25.0, 10.0, None),  # leaning on a slope, not moving
    (3.0, 150.0, None),  # a foot's impact while walking upright
])
def test_a_fall_is_tilt_and_rotation_together(traced, caplog, tilt, rate_dps, kind):
    runtime, setup, sink = traced(power_board=False)
    gyro = np.array([math.radians(rate_dps), 0.0, 0.0])
    setup.clock.at(T_INJECT, lambda: setattr(setup.imu, "imu_fn", lambda: (quat_about_x(tilt), gyro)))
    with caplog.at_level(logging.INFO):
        report = run_until_stopped(runtime, seconds=1.0)
    if kind is None:
        assert report.trips == [] and report.peaks["tilt_deg"] == pytest.approx(tilt, abs=0.01)
        assert report.peaks["tilt_rate_dps"] == pytest.approx(rate_dps, abs=0.01)
    else:
        assert_tripped_safely(report, setup, sink, caplog, kind, T_INJECT, ["25.0°", "120°/s"])


def test_a_joint_outside_its_range(traced, caplog):
    """A motor zero lost at a power cycle (type 6 is RAM only): the joint reads 1 rad away."""
    runtime, setup, sink = traced(power_board=False)

    def lose_zero():
        setup.emulator.motor(1).zero += 1.0  # FL hip_abduction reads −1.0 rad; its range is ±0.8

    setup.clock.at(T_INJECT, lose_zero)
    with caplog.at_level(logging.INFO):
        report = run_until_stopped(runtime)
    assert_tripped_safely(report, setup, sink, caplog, sf.JOINT_RANGE, T_INJECT,
                          ["FL_hip_abduction at -1.000 rad", "[-0.800, +0.800] by 0.200 rad"])


@pytest.mark.parametrize("limits, words", [
    ({}, ["25.0 A, 600 W at 24.0 V"]),  # both limits (20 A, 480 W) passed
    ({"max_current_a": 100.0}, ["600 W", "max_power_w 480 W"]),  # the power limit alone
    ({"max_power_w": 1e4, "max_current_a": 22.0}, ["25.0 A", "max_current_a 22 A"]),  # the current alone
])
def test_board_current_or_power_above_its_limit(traced, caplog, limits, words):
    runtime, setup, sink = traced(safety=limits)
    setup.clock.at(T_INJECT, lambda: setattr(setup.board, "power_w", lambda: 600.0))  # 25 A at 24 V
    with caplog.at_level(logging.INFO):
        report = run_until_stopped(runtime)
    # the board is read at 25 Hz (t = 0, 0.04, ...): over from 0.52 on, for 0.1 s on 0.64's reading
    assert_tripped_safely(report, setup, sink, caplog, sf.BOARD_POWER, 0.64, words + ["for 0.12 s"])


def test_a_brief_power_peak_does_not_trip(traced):
    runtime, setup, _ = traced()
    setup.clock.at(T_INJECT, lambda: setattr(setup.board, "power_w", lambda: 600.0))
    setup.clock.at(T_INJECT + 0.08, lambda: setattr(setup.board, "power_w", lambda: 50.0))
    report = runtime.run(1.0, shutdown=False)
    assert report.trips == [] and report.peaks["power_w"] == pytest.approx(600.0, rel=1e-3)


def test_motor_temperature_from_its_own_heating(traced, caplog):
    """A motor still hot from an earlier run holds a 6 N·m load: the emulator's I²R model heats it past
    75 °C when the first-order model says, and the runtime trips on the reported temperature."""
    runtime, setup, sink = traced(power_board=False)
    motor = setup.emulator.motor(8)  # RL hip_pitch
    setup.emulator.set_winding_temperature(8, 74.0)
    setup.plant.load[motor.joint] = 6.0
    with caplog.at_level(logging.INFO):
        report = run_until_stopped(runtime, seconds=3.0)
    loss = (6.0 / em.TORQUE_CONSTANT) ** 2 * em.LINE_RESISTANCE_OHM  # 21.4 W
    steady = setup.emulator.ambient_c + em.THERMAL_RESISTANCE_K_PER_W * loss  # 244 °C
    reported_over = 75.05  # the feedback carries 0.1 °C: 75.1 is the first reading above 75
    t_model = -em.THERMAL_TIME_CONSTANT_S * math.log((steady - reported_over) / (steady - 74.0))
    assert t_model == pytest.approx(1.49, abs=0.01)
    t_trip = report.trips[0].time
    assert t_model - 0.02 <= t_trip <= t_model + 0.06  # one period, plus the load's first 30 ms
    assert_tripped_safely(report, setup, sink, caplog, sf.OVER_TEMPERATURE, t_trip,
                          ["motor 8 at 75.1 °C", "limit 75.0 °C"])
    cool = [m.temperature_c for m in setup.emulator.all_motors() if m is not motor]
    assert max(cool) < 30.0 + 0.01  # unloaded motors stay at ambient


def test_thermal_constants_follow_the_datasheet():
    """CyberGear datasheet (manual §1.3.15, 25 °C ambient, winding limit 120 °C): 4 N·m continuous,
    12 N·m for 28 s; the one-pole model reaches the limit sooner between (8 N·m: 160 s in the datasheet)."""
    from robot.plant import FirstOrderPlant

    def seconds_to_limit(torque):
        robot = em.EmulatedRobot(FirstOrderPlant(12), [f"thermal-{torque}-{i}" for i in range(4)],
                                 [[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12]], ambient_c=25.0)
        try:
            for step in range(1, 3001):  # 300 s
                robot._heat(np.full(12, torque), 0.1)
                if robot.motors[0][0].temperature_c >= 120.0:
                    return step * 0.1
            return math.inf
        finally:
            robot.stop()

    assert seconds_to_limit(12.0) == pytest.approx(28.0, abs=0.5)
    assert 60.0 < seconds_to_limit(8.0) < 160.0
    loss = (4.0 / em.TORQUE_CONSTANT) ** 2 * em.LINE_RESISTANCE_OHM  # continuous rating: settles at the limit
    assert 25.0 + em.THERMAL_RESISTANCE_K_PER_W * loss == pytest.approx(120.0, abs=0.5)


def test_a_tracking_error_that_stays_large(traced, caplog):
    """A jammed joint (11 N·m against Kp 20: 0.55 rad off) trips after 0.5 s; one jammed for 0.3 s does not."""
    runtime, setup, sink = traced(power_board=False)
    load = setup.plant.load
    setup.clock.at(0.1, lambda: load.__setitem__(3, 11.0))  # FR hip_abduction, briefly
    setup.clock.at(0.4, lambda: load.__setitem__(3, 0.0))
    setup.clock.at(T_INJECT, lambda: load.__setitem__(0, 11.0))  # FL hip_abduction, for good
    with caplog.at_level(logging.INFO):
        report = run_until_stopped(runtime)
    t_trip = report.trips[0].time
    # the first-order joint settles 0.55 rad off with time constant (b + Kd)/Kp; it passes 0.5 rad at
    # t_cross, seen at the next period, and trips 0.5 s later
    tau = (setup.plant.damping + 0.5) / 20.0
    t_cross = T_INJECT + tau * math.log(0.55 / 0.05)
    assert t_cross == pytest.approx(0.62, abs=0.001)
    assert t_trip == pytest.approx(math.ceil(round(t_cross / 0.02, 6)) * 0.02 + 0.5)
    assert_tripped_safely(report, setup, sink, caplog, sf.TRACKING_ERROR, t_trip,
                          ["FL_hip_abduction 0.55", "max_tracking_error_rad 0.5, tracking_error_s 0.5"])
    assert all("FR_hip" not in t.detail for t in report.trips)
