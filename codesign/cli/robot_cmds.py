"""`dogger robot check|run|sim`: verify a bundle, run it on the robot, or run it against emulated motors.

Only numpy, python-can and onnxruntime are needed (mujoco for `sim`); heavy imports stay inside the
commands.
"""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path
from typing import Optional

import typer

from codesign.cli._common import console, err_console, fail, refusals
from codesign.cli.robot_report_cmds import report as robot_report  # typer only at import


_CAN_HELP = "four channels FL,FR,RL,RR, e.g. can0,can1,can2,can3"
_SCHEDULE_HELP = ("velocity commands: a TOML [[schedule]] file (t, vx, vy, yaw), a task file "
                  "(codesign/tasks/*.toml) or a built-in task name (task1, task2)")


def _load(bundle: Path):
    from robot.bundle import load_bundle

    return load_bundle(bundle)


def _fmt(x: float | None, unit: str = "", digits: int = 3) -> str:
    if x is None:
        return "n/a"
    if math.isinf(x):
        return "inf (no distance)"
    return f"{x:.{digits}f}{unit}"


def _probe_table(bundle_cfg, legs) -> int:
    """Print which motors answer; returns how many are missing."""
    from rich.table import Table

    from robot.runtime import LEG_NAMES

    from robot.errors import MotorFault, MotorTimeout

    table = Table(title="motors")
    for col in ("leg", "bus", "motor id", "answers", "mechPos (rad)", "joint (rad)"):
        table.add_column(col)
    missing = 0
    for leg, bus in enumerate(legs):
        for k, (m, ok) in enumerate(bus.probe().items()):
            missing += not ok
            pos = joint = "n/a"
            if ok:
                try:
                    raw = float(bus.read_param(m, "mechPos"))
                    i = 3 * leg + k
                    pos = f"{raw:+.4f}"
                    joint = f"{bundle_cfg.can.motor_sign[i] * raw + bundle_cfg.can.zero_offset[i]:+.4f}"
                except (MotorTimeout, MotorFault):
                    pass
            answer = "[green]yes[/]" if ok else "[red]NO[/]"
            table.add_row(LEG_NAMES[leg], bus.name, str(m), answer, pos, joint)
    console.print(table)
    return missing


def check(
    bundle: Path = typer.Argument(..., help="bundle directory"),
    can_channels: Optional[str] = typer.Option(None, "--can", help=_CAN_HELP),
    interface: str = typer.Option("socketcan", help="python-can interface of --can"),
    emulate: bool = typer.Option(False, "--emulate", help="probe emulated motors (virtual CAN) instead"),
) -> None:
    """Verify a bundle (checksums, deploy.toml, ONNX vs layout) and that its motor ids answer."""
    from robot.hardware import open_legs, parse_channels

    with refusals():
        b = _load(bundle)
        cfg = b.config
        console.print(f"[green]ok[/] {len(b.manifest['files'])} files match manifest.json")
        design = list(cfg.design.vector)
        console.print(f"[green]ok[/] deploy.toml: design {design}, {cfg.control.rate_hz:g} Hz")
        console.print(f"[green]ok[/] policy.onnx: obs [N, {cfg.observation.size}] -> action [N, 12]")
        if can_channels is None and not emulate:
            console.print("motors not checked (give --can CHANNELS or --emulate)")
            return
        if can_channels is not None and emulate:
            fail("give either --can or --emulate, not both")
        if emulate:
            from robot.plant import FirstOrderPlant
            from robot.sim import build_emulated

            setup = build_emulated(cfg, FirstOrderPlant(12), _NullCommands(), power_board=False)
            legs, close = setup.hardware.legs, setup.close
        else:
            legs = open_legs(cfg, parse_channels(can_channels), interface)

            def close() -> None:
                for leg in legs:
                    leg.bus.shutdown()
        try:
            missing = _probe_table(cfg, legs)
        finally:
            close()
    if missing:
        fail(f"{missing} motor(s) of the bundle do not answer; "
             "check ids, wiring and deploy.toml can.motor_ids", 1)
    console.print("[green]ok[/] every motor answers")


class _NullCommands:
    def current(self, now: float):
        from robot.commands import VelocityCommand

        return VelocityCommand()

    def finished(self, now: float) -> bool:
        return False


def _is_task(schedule: str) -> bool:
    """A codesign task (built-in name, or a TOML with a [commands] table) rather than a [[schedule]]."""
    import tomllib

    from codesign.task import BUILTIN_TASKS

    if schedule in BUILTIN_TASKS:
        return True
    path = Path(schedule)
    if path.suffix != ".toml" or not path.is_file():
        return False
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError):
        return False
    return isinstance(data.get("commands"), dict) or "episode_steps" in data


def _schedule_source(schedule: str, cfg, seed: int):
    """(command source, task or None) from a [[schedule]] file, a task file or a built-in task name."""
    from robot.commands import ScheduleSource

    if not _is_task(schedule):
        return ScheduleSource.from_file(schedule, cfg.command_bounds), None
    from codesign.task import load_task

    task = load_task(schedule)
    source = ScheduleSource.from_steps(task.commands(seed), task.control_dt, cfg.command_bounds, task.name)
    return source, task


def _command_source(cfg, clock, schedule: Optional[str], tcp: Optional[int], seed: int = 0):
    from robot.commands import TcpCommandSource

    if (schedule is None) == (tcp is None):
        fail("give exactly one of --schedule FILE or --tcp PORT")
    if schedule is not None:
        return _schedule_source(schedule, cfg, seed)[0]
    c = cfg.commands
    return TcpCommandSource(cfg.command_bounds, c.timeout_s, clock, host="0.0.0.0", port=tcp,
                            first_message_s=c.first_message_s)


def run(
    bundle: Path = typer.Argument(..., help="bundle directory"),
    can_channels: str = typer.Option(..., "--can", help=_CAN_HELP),
    interface: str = typer.Option("socketcan", help="python-can interface of the leg buses"),
    schedule: Optional[str] = typer.Option(None, help=_SCHEDULE_HELP),
    tcp: Optional[int] = typer.Option(None, help="take JSON-line velocity commands on this TCP port"),
    seed: int = typer.Option(0, help="seed of a task's random commands"),
    seconds: Optional[float] = typer.Option(None, help="stop after this many seconds"),
    telemetry_port: Optional[int] = typer.Option(None, help="telemetry TCP port (default deploy.toml)"),
    telemetry_file: Optional[Path] = typer.Option(None, help="also append telemetry to this JSON-lines file"),
) -> None:
    """Run the bundle's policy on the robot at 50 Hz (Ctrl-C damps and stops the motors)."""
    import signal
    import threading

    from robot.bundle import OnnxPolicy
    from robot.clock import RealClock
    from robot.hardware import open_imu, open_legs, open_power_board, parse_channels
    from robot.runtime import Hardware, Runtime
    from robot.telemetry import FileSink, TcpTelemetrySink, Telemetry

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    with refusals():
        b = _load(bundle)
        cfg = b.config
        channels = parse_channels(can_channels)
        legs = open_legs(cfg, channels, interface)  # every bus opens before any motor is enabled
        clock = RealClock()
        commands = _command_source(cfg, clock, schedule, tcp, seed)
        imu = open_imu(cfg)
        sinks = [TcpTelemetrySink("0.0.0.0", telemetry_port or cfg.telemetry.port)]
        if telemetry_file is not None:
            sinks.append(FileSink(telemetry_file))
        telemetry = Telemetry(sinks, cfg.telemetry.rate_hz, cfg.telemetry.batch_s)
        hw = Hardware(legs, imu, commands, open_power_board(cfg), telemetry)
        runtime = Runtime(cfg, OnnxPolicy(b.policy_path), hw, clock)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        report = runtime.run(seconds, stop=stop)
    finally:
        telemetry.close()
        if hasattr(commands, "close"):
            commands.close()
    _print_run(report)
    if report.trips:
        raise typer.Exit(1)


def _sim_model(b, model: Optional[str], task) -> Path:
    """The MJCF to simulate: --model, else the payload scene for a payload task, else model.file."""
    if model is not None:
        path = b.root / model
        if not path.is_file():
            fail(f"--model {model}: no such file in {b.root}")
        return path
    payload = b.root / "model" / "scene_payload.xml"
    if task is not None and task.payload_kg > 0:
        if payload.is_file():
            console.print(f"task {task.name} carries {task.payload_kg:g} kg: simulating {payload.name}")
            return payload
        err_console.print(f"warning: task {task.name} carries {task.payload_kg:g} kg but the bundle has no "
                          "model/scene_payload.xml; simulating without payload")
    return b.model_path


def _print_run(report) -> None:
    console.print(f"ticks {report.ticks}, {report.duration_s:.2f} s, loop p50 {report.loop_ms_p50:.2f} ms, "
                  f"p99 {report.loop_ms_p99:.2f} ms, overruns {report.overruns}, "
                  f"refused commands {report.commands_refused}")
    for t in report.trips[:5]:
        err_console.print(f"[bold red]safety:[/] t={t.time:.3f} s {t.kind}: {t.detail}")


def sim(
    bundle: Path = typer.Argument(..., help="bundle directory"),
    schedule: str = typer.Option(..., help=_SCHEDULE_HELP),
    seconds: Optional[float] = typer.Option(None, help="simulated seconds (default: the schedule's length)"),
    seed: int = typer.Option(0, help="seed of a task's random commands"),
    model: Optional[str] = typer.Option(None, help="MJCF in the bundle to simulate (default deploy.toml "
                                        "model.file; model/scene_payload.xml for a payload task)"),
    as_json: bool = typer.Option(False, "--json", help="print the report as JSON"),
    telemetry_file: Optional[Path] = typer.Option(None, help="write telemetry (JSON lines) to this file"),
) -> None:
    """Run the real runtime against emulated motors on the bundle's MuJoCo model; report CoT."""
    from robot.sim import simulate
    from robot.telemetry import FileSink, Telemetry

    with refusals():
        b = _load(bundle)
        cfg = b.config
        commands, task = _schedule_source(schedule, cfg, seed)
        model_path = _sim_model(b, model, task)
        telemetry = None
        if telemetry_file is not None:
            telemetry = Telemetry([FileSink(telemetry_file)], cfg.telemetry.rate_hz, cfg.telemetry.batch_s)
        if seconds is not None and not seconds > 0:
            fail(f"--seconds must be positive, got {seconds}")
        report = simulate(b, commands, seconds, telemetry=telemetry, model_path=model_path)
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=2, default=str))
    else:
        console.print(f"simulated {report.seconds:.2f} s: distance {report.distance_m:.3f} m, "
                      f"energy {_fmt(report.energy_wh, ' Wh', 4)} (power board), "
                      f"{report.energy_model_wh:.4f} Wh (Eq. 2-4), mech {report.mech_energy_wh:.4f} Wh")
        cot, cot_mech = _fmt(report.cot_j_per_m, " J/m", 2), _fmt(report.cot_mech_j_per_m, " J/m", 2)
        console.print(f"CoT {cot}, CoT_mech {cot_mech}, torso height at end {report.base_height_m:.3f} m")
        console.print(f"CoT with E_mech sampled at the end of each period (Eq. 8, as the MJX evaluation sums "
                      f"it): {_fmt(report.cot_sampled_j_per_m, ' J/m', 2)}")
        if report.stand_up_s > 0:
            w = report.whole_run
            console.print(f"(after the {report.stand_up_s:g} s stand-up; with it: {w['seconds']:.2f} s, "
                          f"{w['distance_m']:.3f} m, CoT {_fmt(w['cot_j_per_m'], ' J/m', 2)})")
        _print_run(report.run)
    for reason in report.implausible:
        err_console.print(f"[bold red]implausible:[/] {reason}")
    if report.run.trips or report.implausible:
        raise typer.Exit(1)


def register(app: typer.Typer) -> None:
    robot_app = typer.Typer(help="Run a policy bundle on the robot, or against emulated motors.",
                            no_args_is_help=True)
    robot_app.command("check")(check)
    robot_app.command("run")(run)
    robot_app.command("sim")(sim)
    robot_app.command("report")(robot_report)
    app.add_typer(robot_app, name="robot")
