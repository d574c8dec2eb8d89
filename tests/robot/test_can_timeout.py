"""Issue 29 item 1: every motor stops by itself when the host goes quiet. The runtime writes each motor's
own CAN timeout (debugger table 0x200C CAN_TIMEOUT) and reads it back before enabling anything; the
emulator drops a running motor that hears nothing for that long to reset mode; the exit report names each
motor's last known mode."""

import logging

import pytest

from codesign.cli import robot_cmds
from robot import safety as sf
from robot.cybergear import Mode

T_SILENCE = 0.5
PERIOD = 0.02
TIMEOUT_S = 0.1  # deploy.toml can.motor_timeout_s default
COUNTS = 100  # at the default can.timeout_unit_s 1 ms


def short_waits(setup):
    """0.1 s for a reply instead of the emulator's 0.5 s: a silent motor costs it every period (wall
    clock; the simulated clock waits), and the emulator's threads still answer in time on a loaded CPU."""
    for leg in setup.hardware.legs:
        leg.reply_timeout_s = 0.1


def test_start_writes_and_reads_back_every_motors_can_timeout(rig):
    runtime, setup = rig(power_board=False)
    assert [m.config["CAN_TIMEOUT"] for m in setup.emulator.all_motors()] == [0] * 12  # factory default: off
    assert runtime.start()
    assert [m.config["CAN_TIMEOUT"] for m in setup.emulator.all_motors()] == [COUNTS] * 12
    report = runtime.report(0.0)
    assert report.can_timeout_counts == [COUNTS] * 12 and report.can_timeout_s == pytest.approx(TIMEOUT_S)
    runtime.shutdown(damp_s=0.0)


def test_a_motor_that_loses_its_bus_stops_by_itself_within_its_timeout(rig, capsys):
    runtime, setup = rig(power_board=False)
    short_waits(setup)
    lost = setup.emulator.motor(5)  # FR hip_pitch: hears nothing, says nothing from T_SILENCE on
    setup.clock.at(T_SILENCE, lambda: setup.emulator.set_silent(5))
    report = runtime.run(2.0, stop_after_trip_s=0.3)  # trips missing_feedback, damps, stops every motor
    assert report.trips[0].kind == sf.MISSING_FEEDBACK and "motor 5" in report.trips[0].detail
    assert lost.last_heard == pytest.approx(T_SILENCE - PERIOD)  # the last period it heard
    assert lost.timed_out_at == pytest.approx(lost.last_heard + TIMEOUT_S)  # stopped by itself, on time
    assert lost.mode == Mode.RESET and lost.command is None
    others = [m for m in setup.emulator.all_motors() if m is not lost]
    assert all(m.mode == Mode.RESET and m.timed_out_at is None for m in others)  # the runtime stopped them
    # the report says what the runtime knows: motor 5 was last seen running and never answered the stop
    name = "FR (FR:can1) motor 5"
    assert report.motors[name] == {"mode": "run", "t": pytest.approx(T_SILENCE - PERIOD), "stop_answered": False}
    assert report.motors_not_stopped() == [name]
    assert all(v["mode"] == "reset" and v["stop_answered"] for k, v in report.motors.items() if k != name)
    robot_cmds._print_run(report)
    out = capsys.readouterr()
    assert "motors at exit (last known mode): FL 1 reset, FL 2 reset, FL 3 reset, FR 4 reset, FR 5 run," in \
        " ".join(out.out.split())
    warning = " ".join(out.err.split())
    assert f"{name}: last known mode run (last answered at t=0.480 s; stop not answered)" in warning
    assert "its own CAN timeout (0.1 s, read back at start) stops it" in warning


def test_when_the_host_goes_quiet_every_motor_stops_within_its_timeout(rig):
    runtime, setup = rig(power_board=False)
    short_waits(setup)
    quiet = []

    def silence_host():  # the host's frames stop reaching the buses (a hung process, unplugged adapter)
        for leg in setup.hardware.legs:
            leg.bus.send = lambda msg, timeout=None: quiet.append(msg)

    setup.clock.at(T_SILENCE, silence_host)
    report = runtime.run(0.8, shutdown=False)
    runtime.shutdown(damp_s=0.1)
    assert quiet, "the runtime kept trying to talk"
    motors = setup.emulator.all_motors()
    assert [m.last_heard for m in motors] == pytest.approx([T_SILENCE - PERIOD] * 12)
    assert [m.timed_out_at for m in motors] == pytest.approx([T_SILENCE - PERIOD + TIMEOUT_S] * 12)
    assert all(m.mode == Mode.RESET and m.command is None for m in motors)
    assert report.trips[0].kind == sf.MISSING_FEEDBACK
    final = runtime.report(report.duration_s)
    assert len(final.motors_not_stopped()) == 12  # none answered a stop: the report does not pretend
    assert all(v["mode"] == "run" and not v["stop_answered"] for v in final.motors.values())


def test_without_the_timeout_a_lost_motor_keeps_its_last_command(rig):
    """The control for the two tests above: with can.motor_timeout_s = 0 nothing stops a lost motor."""
    runtime, setup = rig(power_board=False, can={"motor_timeout_s": 0.0})
    short_waits(setup)
    lost = setup.emulator.motor(5)
    setup.clock.at(T_SILENCE, lambda: setup.emulator.set_silent(5))
    report = runtime.run(2.0, stop_after_trip_s=0.3)
    assert report.can_timeout_counts is None and lost.config["CAN_TIMEOUT"] == 0
    assert lost.mode == Mode.RUN and lost.command.kp == pytest.approx(20.0, abs=0.01)  # issue 29's motor 5
    assert report.motors_not_stopped() == ["FR (FR:can1) motor 5"]


def test_firmware_that_ignores_the_write_is_never_enabled(rig, caplog):
    runtime, setup = rig(power_board=False)
    setup.emulator.ignore_config_writes = True  # python-cybergear found 0x20xx writes without effect
    with caplog.at_level(logging.INFO):
        report = runtime.run(1.0)
    assert not report.started and [t.kind for t in report.trips] == [sf.MOTOR_CONFIG]
    detail = report.trips[0].detail
    assert "FL (FL:can0) motor 1 reads back CAN_TIMEOUT 0 after 100 was written" in detail
    assert "set CAN_TIMEOUT = 100 with the Xiaomi debugger" in detail
    assert all(m.enabled_at is None and not m.enabled for m in setup.emulator.all_motors())
    assert len([r for r in caplog.records if r.levelno >= logging.ERROR]) == 1


def test_a_timeout_kept_in_flash_by_the_debugger_is_accepted(rig):
    runtime, setup = rig(power_board=False)
    setup.emulator.ignore_config_writes = True
    for m in setup.emulator.all_motors():
        m.config["CAN_TIMEOUT"] = COUNTS  # set with the Xiaomi debugger
    assert runtime.start() and runtime.report(0.0).can_timeout_counts == [COUNTS] * 12
    runtime.shutdown(damp_s=0.0)


@pytest.mark.parametrize("timeout, message", [(0.03, "at least two control periods"),
                                               (200.0, "200000 counts")])
def test_a_timeout_the_motor_cannot_hold_is_refused(kit, timeout, message):
    from codesign.bundle import deploy_config
    from robot.errors import BundleError

    with pytest.raises(BundleError, match=message):
        deploy_config((1.0, 1.0, 1.0, 0.0, 0.0), kit.deploy_params(can={"motor_timeout_s": timeout}))
