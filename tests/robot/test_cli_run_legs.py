"""`dogger robot legs|run|check` as a user meets them: the legs record, start failures that close what
they opened, the torque limit and real joint angles in `check`."""

import can
import pytest
from typer.testing import CliRunner

from codesign.cli import app
from robot import hardware

runner = CliRunner()
SCHEDULE = "[[schedule]]\nt = 0\nvx = 0\nvy = 0\nyaw = 0\n[[schedule]]\nt = 1.0\nvx = 0\nvy = 0\nyaw = 0\n"
VIRTUAL = ["--interface", "virtual", "--can", "vleg0,vleg1,vleg2,vleg3"]


def has(output: str, text: str) -> bool:
    return "".join(text.split()) in "".join(output.split())


@pytest.fixture
def opened(monkeypatch):
    """Every bus `robot run` opens, to check that each was shut down."""
    buses: list[can.BusABC] = []
    real = hardware.open_bus

    def recording(interface, channel, *, fd=False):
        bus = real(interface, channel, fd=fd)
        buses.append(bus)
        return bus

    monkeypatch.setattr(hardware, "open_bus", recording)
    return buses


@pytest.fixture
def sched(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(SCHEDULE)
    return path


def _run(bundle, sched, legs_file, *extra):
    return runner.invoke(app, ["robot", "run", str(bundle), *VIRTUAL, "--schedule", str(sched),
                               "--legs-file", str(legs_file), *extra])


def test_legs_record_then_run_refuses_a_bundle_for_other_legs(make_bundle, tmp_path, sched, opened):
    legs_file = tmp_path / "legs.toml"
    result = runner.invoke(app, ["robot", "legs", "--design", "d2n", "--legs-file", str(legs_file)])
    assert result.exit_code == 0, result.output
    assert "dogger-legs-1" in legs_file.read_text() and "25.0" in legs_file.read_text()
    bundle = make_bundle()  # trained for d1n
    result = _run(bundle, sched, legs_file)
    assert result.exit_code == 2 and has(result.output, "the bundle is for design [1.0, 1.0, 1.0, 0.0, 0.0]")
    assert has(result.output, "--other-legs") and "Traceback" not in result.output
    assert opened == []  # refused before any bus was opened
    result = _run(bundle, sched, tmp_path / "none.toml")
    assert result.exit_code == 2 and has(result.output, "no legs record") and opened == []
    # told explicitly: it goes on (and stops at the IMU, which this machine has not got)
    result = _run(bundle, sched, legs_file, "--other-legs")
    assert has(result.output, "--other-legs: not checking") and len(opened) == 4


def test_legs_takes_a_bundle_and_refuses_a_design_outside_the_box(make_bundle, tmp_path, sched, opened):
    legs_file = tmp_path / "legs.toml"
    bundle = make_bundle()
    assert runner.invoke(app, ["robot", "legs", "--design", str(bundle), "--legs-file", str(legs_file)]).exit_code == 0
    result = runner.invoke(app, ["robot", "legs", "--design", "2.0,1,1,0,0", "--legs-file", str(tmp_path / "x.toml")])
    assert result.exit_code == 2 and not (tmp_path / "x.toml").exists() and "Traceback" not in result.output
    result = _run(bundle, sched, legs_file)
    assert result.exit_code == 2 and has(result.output, "smbus2")  # past the legs check, at the IMU


def test_a_start_failure_closes_every_bus_already_opened(make_bundle, tmp_path, sched, opened):
    legs_file = tmp_path / "legs.toml"
    bundle = make_bundle()
    runner.invoke(app, ["robot", "legs", "--design", "d1n", "--legs-file", str(legs_file)])
    result = _run(bundle, sched, legs_file)  # the IMU cannot open (no smbus2 here)
    assert result.exit_code == 2 and has(result.output, "smbus2") and "Traceback" not in result.output
    assert len(opened) == 4 and all(bus._is_shutdown for bus in opened)


def test_a_failing_telemetry_port_closes_the_buses_and_the_imu(make_bundle, tmp_path, sched, opened, monkeypatch):
    import socket

    class FakeImu:
        closed = False

        def read(self, now):
            raise AssertionError("never read")

        def close(self):
            FakeImu.closed = True

    monkeypatch.setattr(hardware, "open_imu", lambda cfg: FakeImu())
    legs_file = tmp_path / "legs.toml"
    runner.invoke(app, ["robot", "legs", "--design", "d1n", "--legs-file", str(legs_file)])
    taken = socket.socket()
    taken.bind(("0.0.0.0", 0))
    taken.listen()
    try:
        result = _run(make_bundle(), sched, legs_file, "--telemetry-port", str(taken.getsockname()[1]))
    finally:
        taken.close()
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert FakeImu.closed and len(opened) == 4 and all(bus._is_shutdown for bus in opened)


def test_check_emulate_shows_the_motors_torque_limit_and_real_joint_angles(make_bundle, kit):
    bundle = make_bundle(control={"torque_limit": 9.0}, trained={"torque_limit": 9.0})  # trained at 9 N·m
    result = runner.invoke(app, ["robot", "check", str(bundle), "--emulate"], env={"COLUMNS": "220"})
    assert result.exit_code == 0, result.output
    assert "run sets 9" in result.output and "at its start pose" in result.output
    assert "CAN_TIMEOUT (run sets 100 = 0.1 s)" in result.output
    rows = [line for line in result.output.splitlines() if "FL:can0" in line]
    assert len(rows) == 3
    joints = [float(r.split("│")[6]) for r in rows]  # the test model starts at its standing pose
    assert joints == pytest.approx(kit.standing[:3], abs=2e-3)
    assert all(r.split("│")[7].strip() == "12" for r in rows)  # firmware default until run writes 9
    assert all(r.split("│")[8].strip() == "0" for r in rows)  # factory CAN_TIMEOUT (off) until run writes 100


def test_sim_runs_a_bundle_on_another_designs_plant_on_purpose(make_bundle, sched):
    import json

    bundle = make_bundle()
    mine = runner.invoke(app, ["robot", "sim", str(bundle), "--schedule", str(sched), "--seconds", "0.3", "--json"])
    result = runner.invoke(app, ["robot", "sim", str(bundle), "--schedule", str(sched), "--seconds", "0.3",
                                 "--plant-design", "d2n", "--json"])
    assert mine.exit_code == 0 and result.exit_code == 0, result.output
    assert has(result.output, "--plant-design: the bundle's policy (design [1.0, 1.0, 1.0, 0.0, 0.0]) runs on "
                              "the legs of design [1.0, 1.0, 1.0, 25.0, 5.0]")
    other = json.loads(result.stdout[result.stdout.index("{"):])
    assert other["run"]["ticks"] == 15
    assert other["base_height_m"] != pytest.approx(json.loads(mine.stdout)["base_height_m"], abs=1e-3)
    bad = runner.invoke(app, ["robot", "sim", str(bundle), "--schedule", str(sched), "--plant-design", "d9"])
    assert bad.exit_code == 2 and "unknown design" in bad.output and "Traceback" not in bad.output
    both = runner.invoke(app, ["robot", "sim", str(bundle), "--schedule", str(sched), "--plant-design", "d2n",
                               "--model", "model/scene.xml"])
    assert both.exit_code == 2 and has(both.output, "either --model or --plant-design")


def test_check_tells_what_run_will_say_about_the_legs_and_a_damaged_record_is_refused(make_bundle, tmp_path, sched,
                                                                                      opened):
    bundle, legs_file = make_bundle(), tmp_path / "legs.toml"
    result = runner.invoke(app, ["robot", "check", str(bundle), "--legs-file", str(legs_file)])
    assert result.exit_code == 0 and has(result.output, "no legs record")
    runner.invoke(app, ["robot", "legs", "--design", "d2n", "--legs-file", str(legs_file)])
    result = runner.invoke(app, ["robot", "check", str(bundle), "--legs-file", str(legs_file)])
    assert result.exit_code == 0 and has(result.output, "the bundle is for other legs")
    legs_file.write_text('format = "dogger-legs-1"\ndesign = [1, 1]\n')
    result = _run(bundle, sched, legs_file)
    assert result.exit_code == 2 and has(result.output, "design must be 5 numbers") and opened == []
    assert "Traceback" not in result.output


def test_run_trips_damps_stops_and_names_each_motors_last_mode(make_bundle, tmp_path, monkeypatch, kit):
    """`robot run` end to end on virtual CAN against emulated motors (real time): motor 5 loses its bus,
    the run trips, damps for safety.damping_s, stops every motor, and its summary names each motor's last
    known mode, motor 5's as run with a warning line."""
    import socket
    import threading

    import numpy as np

    from robot.emulator import EmulatedRobot
    from robot.imu import ImuSample
    from robot.plant import FirstOrderPlant

    class UprightImu:
        def read(self, now):
            return ImuSample(np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), now)

    monkeypatch.setattr(hardware, "open_imu", lambda cfg: UprightImu())
    channels = [f"vrun{i}" for i in range(4)]
    bundle = make_bundle(safety={"damping_s": 0.2}, power_board={"enabled": False},
                         can={"reply_timeout_s": 0.05})  # the emulator's threads on a loaded CPU
    legs_file = tmp_path / "legs.toml"
    runner.invoke(app, ["robot", "legs", "--design", "d1n", "--legs-file", str(legs_file)])
    sched = tmp_path / "long.toml"  # longer than the run will last: it ends on the trip
    sched.write_text(SCHEDULE.replace("t = 1.0", "t = 10.0"))
    free = socket.socket()
    free.bind(("127.0.0.1", 0))
    port = free.getsockname()[1]
    free.close()
    emulator = EmulatedRobot(FirstOrderPlant(12, q0=kit.standing), channels, [[1, 2, 3], [4, 5, 6], [7, 8, 9],
                                                                            [10, 11, 12]]).start()
    silence = threading.Timer(1.0, lambda: emulator.set_silent(5))
    try:
        silence.start()
        result = runner.invoke(app, ["robot", "run", str(bundle), "--interface", "virtual", "--can", ",".join(channels),
                                     "--schedule", str(sched), "--legs-file", str(legs_file),
                                     "--telemetry-port", str(port)])
    finally:
        silence.cancel()
        emulator.stop()
    assert result.exit_code == 1, result.output
    out, err = " ".join(result.stdout.split()), " ".join(result.stderr.split())
    assert "missing_feedback" in err and "motor 5" in err
    assert ("motors at exit (last known mode): FL 1 reset, FL 2 reset, FL 3 reset, FR 4 reset, FR 5 run, "
            "FR 6 reset, RL 7 reset, RL 8 reset, RL 9 reset, RR 10 reset, RR 11 reset, RR 12 reset") in out
    assert "FR (FR:vrun1) motor 5: last known mode run" in err and "stop not answered" in err
    assert "its own CAN timeout (0.1 s, read back at start) stops it" in err
    assert [m.config["CAN_TIMEOUT"] for m in emulator.all_motors()] == [100] * 12
    stopped = [m.motor_id for m in emulator.all_motors() if not m.enabled]
    assert stopped == [1, 2, 3, 4, 6, 7, 8, 9, 10, 11, 12]  # real time: the emulator's own clock never ran
