"""`dogger robot check|run|sim`: verify a bundle, run it on the robot, or run it against emulated motors.

Only numpy, python-can and onnxruntime are needed (mujoco for `sim`); heavy imports stay inside the
commands.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
from pathlib import Path
from typing import Optional

import typer
from rich.markup import escape as _h  # help text goes through rich markup: keep [[schedule]] as written

from codesign.cli._common import console, err_console, fail, refusals
from codesign.cli.robot_report_cmds import report as robot_report  # typer only at import


_CAN_HELP = "four channels FL,FR,RL,RR, e.g. can0,can1,can2,can3"
_SCHEDULE_HELP = _h("velocity commands: a TOML [[schedule]] file (t, vx, vy, yaw), a task file "
                    "(codesign/tasks/*.toml) or a built-in task name (task1, task2)")
_LEGS_FILE_HELP = "the legs record (default $DOGGER_LEGS_FILE, else ~/.config/dogger/legs.toml)"
_UNTRAINED_HELP = _h("run with gains or limits outside what the policy was trained with (deploy.toml [trained]), "
                     "on purpose")


def _untrained_line(cfg) -> str | None:
    """None when every setting is one the policy was trained with, else the one-line description."""
    from robot.trained import describe, untrained_settings

    found = untrained_settings(cfg)
    return None if found == [] else describe(found)


def _judge_training(cfg, accept: bool, command: str) -> None:
    """Refuse (exit 2) settings outside the policy's training unless `accept`; then say so on stderr."""
    line = _untrained_line(cfg)
    if line is None:
        return
    if not accept:
        fail(f"{line}; `robot {command}` refuses them: fix deploy.toml (re-run `dogger bundle`) or pass "
             "--accept-untrained-gains")
    err_console.print(f"[yellow]warning:[/] --accept-untrained-gains: {_h(line)}")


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

    limit = float(bundle_cfg.control.torque_limit)
    c = bundle_cfg.can
    counts = c.motor_timeout_counts if c.motor_timeout_s > 0 else None
    timeout_col = (f"CAN_TIMEOUT (run sets {counts} = {c.motor_timeout_s:g} s)" if counts is not None
                   else "CAN_TIMEOUT (run leaves it)")
    table = Table(title="motors")
    for col in ("leg", "bus", "motor id", "answers", "mechPos (rad)", "joint (rad)",
                f"limit_torque (N·m; run sets {limit:g})", timeout_col):
        table.add_column(col)
    missing = 0
    for leg, bus in enumerate(legs):
        for k, (m, ok) in enumerate(bus.probe().items()):
            missing += not ok
            pos = joint = torque = timeout = "n/a"
            if ok:
                try:
                    raw = float(bus.read_param(m, "mechPos"))
                    i = 3 * leg + k
                    pos = f"{raw:+.4f}"
                    joint = f"{bundle_cfg.can.motor_sign[i] * raw + bundle_cfg.can.zero_offset[i]:+.4f}"
                    value = float(bus.read_param(m, "limit_torque"))
                    torque = f"{value:g}" if abs(value - limit) <= 1e-3 else f"[yellow]{value:g}[/]"
                    now = int(bus.read_config(m, "CAN_TIMEOUT"))
                    timeout = f"{now}" if counts is None or now == counts else f"[yellow]{now}[/]"
                except (MotorTimeout, MotorFault):
                    pass
            answer = "[green]yes[/]" if ok else "[red]NO[/]"
            table.add_row(LEG_NAMES[leg], bus.name, str(m), answer, pos, joint, torque, timeout)
    console.print(table)
    return missing


def check(
    bundle: Path = typer.Argument(..., help="bundle directory"),
    can_channels: Optional[str] = typer.Option(None, "--can", help=_CAN_HELP),
    interface: str = typer.Option("socketcan", help="python-can interface of --can"),
    emulate: bool = typer.Option(False, "--emulate", help="probe emulated motors (virtual CAN) instead"),
    legs_file: Optional[Path] = typer.Option(None, "--legs-file", help=_LEGS_FILE_HELP),
    accept_untrained: bool = typer.Option(False, "--accept-untrained-gains", help=_UNTRAINED_HELP),
) -> None:
    """Verify a bundle (checksums, deploy.toml, ONNX vs layout, gains and limits vs the policy's training)
    and that its motor ids answer."""
    from robot.hardware import open_legs, parse_channels

    with refusals():
        b = _load(bundle)
        cfg = b.config
        m = b.manifest
        console.print(f"[green]ok[/] {len(m['files'])} files match manifest.json (its own digest too)")
        design = list(cfg.design.core)  # the legs record holds the five thesis quantities
        space = m["design_space"]
        named = f" {space['name']} (sha256 {space['sha256'][:12]})" if "name" in space else ""
        over = (f" over {', '.join(cfg.design.parameters)}, observed {cfg.design.observation} "
                f"(λ1, λ2, λ3, ø, o = {design})" if cfg.design.over_space else "")
        console.print(f"[green]ok[/] design {list(cfg.design.vector)}{over} inside the design space{named}, the same in "
                      f"manifest.json and deploy.toml; {cfg.control.rate_hz:g} Hz, torque limit "
                      f"{cfg.control.torque_limit:g} N·m")
        versions = ", ".join(f"{k} {v}" for k, v in m["versions"].items())
        console.print(f"[green]ok[/] observation {cfg.observation.version} ({cfg.observation.history} steps); "
                      f"bundled with {versions}")
        console.print(f"[green]ok[/] policy.onnx: contract dogger-policy-1, float32 obs [N, {cfg.observation.size}] "
                      f"(history newest first) -> action [N, 12] in [-1, 1]")
        _judge_training(cfg, accept_untrained, "check")
        if _untrained_line(cfg) is None:
            console.print("[green]ok[/] gains and limits within what the policy was trained with (deploy.toml "
                          + _h("[trained])"))
        _legs_line(legs_file, design)
        if can_channels is None and not emulate:
            console.print("motors not checked (give --can CHANNELS or --emulate)")
            return
        if can_channels is not None and emulate:
            fail("give either --can or --emulate, not both")
        if emulate:
            from robot.sim import build_emulated

            setup = build_emulated(cfg, _emulated_plant(b), _NullCommands(), power_board=False)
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


def _legs_line(legs_file: Optional[Path], design: list[float]) -> None:
    """What `robot run` will say about the legs record (a check never fails on it)."""
    from robot.legs import default_path, read_legs, same_design

    path = legs_file or default_path()
    try:
        fitted = read_legs(path)
    except ValueError as exc:
        err_console.print(f"[yellow]warning:[/] {_h(str(exc))}; `robot run` will refuse it")
        return
    if fitted is None:
        console.print(f"[yellow]no legs record[/] at {path}: `robot run` refuses until "
                      "`dogger robot legs --design D` (or --other-legs)")
    elif same_design(fitted, design):
        console.print(f"[green]ok[/] legs record {path}: the bundle's design is fitted")
    else:
        console.print(f"[yellow]legs record {path}: {fitted} fitted[/], the bundle is for other legs; "
                      "`robot run` refuses it without --other-legs")


def _emulated_plant(b):
    """The bundle's MuJoCo model at its start pose, so `check --emulate` shows real joint angles;
    without mujoco (the robot's base install) a plant at the standing pose, said so."""
    from robot.plant import FirstOrderPlant

    cfg = b.config
    try:
        import mujoco  # noqa: F401
    except ImportError:
        console.print("mujoco is not installed (pip install 'dogger-codesign[sim]'): the emulated "
                      "motors sit at the bundle's standing pose")
        return FirstOrderPlant(12, q0=cfg.action.standing_pose)
    from robot.mujoco_plant import MujocoPlant

    m = cfg.model
    plant = MujocoPlant(b.model_path, m.actuators, imu_quat_sensor=m.imu_quat_sensor,
                        imu_gyro_sensor=m.imu_gyro_sensor, torso_body=m.torso_body, power=cfg.power_model)
    console.print(f"emulated motors on {b.model_path.relative_to(b.root)} at its start pose")
    return plant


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
        if not Path(schedule).exists():
            from codesign.task import BUILTIN_TASKS

            fail(f"--schedule {schedule}: no such file and not a built-in task; built-in tasks: "
                 f"{', '.join(BUILTIN_TASKS)}; or give a [[schedule]] TOML file or a task file")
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
    legs_file: Optional[Path] = typer.Option(None, "--legs-file", help=_LEGS_FILE_HELP),
    other_legs: bool = typer.Option(False, "--other-legs",
                                    help="run a bundle trained for other legs than the record's (on purpose)"),
    accept_untrained: bool = typer.Option(False, "--accept-untrained-gains", help=_UNTRAINED_HELP),
) -> None:
    """Run the bundle's policy on the robot at 50 Hz (Ctrl-C damps and stops the motors).

    Refuses a bundle whose design is not the legs record's (dogger robot legs) unless --other-legs, and
    gains or limits outside the policy's training unless --accept-untrained-gains. A trip damps for
    deploy.toml safety.damping_s, then stops every motor.
    """
    import signal
    import threading

    from robot.bundle import OnnxPolicy
    from robot.clock import RealClock
    from robot.hardware import open_imu, open_legs, open_power_board, parse_channels
    from robot.legs import check_legs, default_path
    from robot.runtime import Hardware, Runtime
    from robot.telemetry import FileSink, TcpTelemetrySink, Telemetry

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    with contextlib.ExitStack() as opened:  # whatever was opened is closed, on any failure too
        with refusals():
            b = _load(bundle)
            cfg = b.config
            _judge_training(cfg, accept_untrained, "run")
            channels = parse_channels(can_channels)
            path = legs_file or default_path()
            if other_legs:
                err_console.print(f"warning: --other-legs: not checking the legs record {path}")
            else:
                check_legs(path, cfg.design.core)
            legs = open_legs(cfg, channels, interface)  # every bus opens before any motor is enabled
            for leg in legs:
                opened.callback(leg.bus.shutdown)
            clock = RealClock()
            commands = _command_source(cfg, clock, schedule, tcp, seed)
            if hasattr(commands, "close"):
                opened.callback(commands.close)
            imu = open_imu(cfg)
            if hasattr(imu, "close"):
                opened.callback(imu.close)
            power = open_power_board(cfg)
            if power is not None:
                opened.callback(power.bus.shutdown)
            sinks = []
            opened.callback(lambda: [sink.close() for sink in sinks])
            sinks.append(TcpTelemetrySink("0.0.0.0", telemetry_port or cfg.telemetry.port))
            if telemetry_file is not None:
                sinks.append(FileSink(telemetry_file))
            telemetry = Telemetry(list(sinks), cfg.telemetry.rate_hz, cfg.telemetry.batch_s)
            sinks.clear()  # telemetry.close closes them from now on
            opened.callback(telemetry.close)
            hw = Hardware(legs, imu, commands, power, telemetry)
            runtime = Runtime(cfg, OnnxPolicy(b.policy_path), hw, clock)
        stop = threading.Event()
        signal.signal(signal.SIGINT, lambda *_: stop.set())
        report = runtime.run(seconds, stop=stop, stop_after_trip_s=cfg.safety.damping_s)
    _print_run(report)
    if report.trips:
        raise typer.Exit(1)


def legs(
    design: str = typer.Option(..., "--design", help="the legs fitted: a name (d1n, d2n, d1star, d2star), "
                               "five numbers λ1,λ2,λ3,ø,o, or a bundle directory (its design)"),
    legs_file: Optional[Path] = typer.Option(None, "--legs-file", help=_LEGS_FILE_HELP),
    note: str = typer.Option("", help="free text kept in the record (who fitted them, print batch)"),
) -> None:
    """Record the legs fitted to this robot; `robot run` then refuses bundles for other legs."""
    from robot.legs import default_path, read_legs, same_design, write_legs

    with refusals():
        vector = _design_vector(design)
        path = legs_file or default_path()
        try:
            before = read_legs(path)
        except ValueError:
            before = None  # a damaged record is replaced
        write_legs(path, vector, note)
    change = "" if before is None or same_design(before, vector) else f" (was {before})"
    console.print(f"[green]ok[/] legs {vector} recorded in {path}{change}")


def _design_vector(text: str) -> list[float]:
    """A design name, five numbers or a bundle directory -> the 5-vector (checked against the box)."""
    from geometry.design import Design

    path = Path(text)
    if path.is_dir():
        d = _load(path).config.design
        if d.over_space:
            fail(f"{text}: a bundle of design space {d.space} ({', '.join(d.parameters)}); give its five "
                 "numbers λ1, λ2, λ3, ø, o or a thesis design instead")
        vector = list(d.vector)
        Design.from_vector(vector)  # refuses a design outside the box
        return vector
    return [float(v) for v in Design.parse(text).as_vector()]


def _sim_model(b, model: Optional[str], task, out=console) -> Path:
    """The MJCF to simulate: --model, else the payload scene for a payload task, else model.file."""
    if model is not None:
        path = b.root / model
        if not path.is_file():
            fail(f"--model {model}: no such file in {b.root}")
        return path
    payload = b.root / "model" / "scene_payload.xml"
    if task is not None and task.payload_kg > 0:
        if payload.is_file():
            out.print(f"task {task.name} carries {task.payload_kg:g} kg: simulating {payload.name}")
            return payload
        err_console.print(f"warning: task {task.name} carries {task.payload_kg:g} kg but the bundle has no "
                          "model/scene_payload.xml; simulating without payload")
    return b.model_path


def _other_plant(text: str, cfg, task, stack: contextlib.ExitStack) -> Path:
    """The MJCF of another design, built in a temporary folder (removed after the run)."""
    import tempfile

    from geometry.design import Design
    from mjcf_builder.writer import write_model_dir

    vector = _design_vector(text)
    folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="dogger-plant-"))) / "model"
    write_model_dir(Design.from_vector(vector), folder, meshes=False)
    payload = task is not None and task.payload_kg > 0
    path = folder / ("scene_payload.xml" if payload else "scene.xml")
    err_console.print(f"warning: --plant-design: the bundle's policy (design {list(cfg.design.vector)}) runs "
                      f"on the legs of design {vector} ({path.name}), on purpose")
    return path


def _print_run(report, out=None) -> None:
    out = console if out is None else out
    out.print(f"ticks {report.ticks}, {report.duration_s:.2f} s, loop p50 {report.loop_ms_p50:.2f} ms, "
              f"p99 {report.loop_ms_p99:.2f} ms, overruns {report.overruns}, "
              f"refused commands {report.commands_refused}")
    missed = ", ".join(f"{k}: {v}" for k, v in report.missed_replies.items()) or "none"
    errors = sum(c.get("error_frames", 0) for c in report.can.values())
    dropped = sum(c.get("dropped_frames", 0) for c in report.can.values())
    failed = sum(c.get("send_failures", 0) for c in report.can.values())
    out.print(f"missed replies: {missed}; CAN error frames {errors}, dropped frames {dropped}, "
              f"failed sends {failed}")
    if report.peaks:
        p = report.peaks
        out.print(f"closest to the trips: tilt {p.get('tilt_deg', 0):.1f}°, roll/pitch rate "
                  f"{p.get('tilt_rate_dps', 0):.0f}°/s, joint outside range {p.get('joint_outside_rad', 0):+.3f} rad, "
                  f"tracking error {p.get('tracking_error_rad', 0):.3f} rad (held {p.get('tracking_error_held_s', 0):.2f} s "
                  f"over the limit), board {p.get('current_a', 0):.1f} A / {p.get('power_w', 0):.0f} W, "
                  f"motors {p.get('temperature_c', 0):.1f} °C")
    if report.motors:
        modes = ", ".join(f"{k.split(' motor ')[0].split(' ')[0]} {k.split(' motor ')[1]} {v['mode']}"
                          for k, v in report.motors.items())
        out.print(f"motors at exit (last known mode): {modes}")
    for name in report.motors_not_stopped():
        v = report.motors[name]
        when = "never answered" if v["t"] is None else f"last answered at t={v['t']:.3f} s"
        why = (f"its own CAN timeout ({report.can_timeout_s:g} s, read back at start) stops it"
               if report.can_timeout_counts is not None else "no motor-side CAN timeout was set: check it by hand")
        err_console.print(f"[bold yellow]warning:[/] {name}: last known mode {v['mode']} ({when}; stop "
                          f"{'answered' if v['stop_answered'] else 'not answered'}); {why}")
    for t in report.trips[:5]:
        err_console.print(f"[bold red]safety:[/] t={t.time:.3f} s {t.kind}: {_h(t.detail)}")


def sim(
    bundle: Path = typer.Argument(..., help="bundle directory"),
    schedule: str = typer.Option(..., help=_SCHEDULE_HELP),
    seconds: Optional[float] = typer.Option(None, help="simulated seconds (default: the schedule's length)"),
    seed: int = typer.Option(0, help="seed of a task's random commands"),
    model: Optional[str] = typer.Option(None, help="MJCF in the bundle to simulate (default deploy.toml "
                                        "model.file; model/scene_payload.xml for a payload task)"),
    as_json: bool = typer.Option(False, "--json", help="print the report as JSON"),
    telemetry_file: Optional[Path] = typer.Option(None, help="write telemetry (JSON lines) to this file"),
    plant_design: Optional[str] = typer.Option(None, "--plant-design",
                                               help="simulate the bundle on the legs of another design, on "
                                               "purpose (a name or λ1,λ2,λ3,ø,o; its MJCF is built)"),
) -> None:
    """Run the real runtime against emulated motors on the bundle's MuJoCo model; report CoT."""
    from robot.sim import simulate
    from robot.telemetry import FileSink, Telemetry

    info = err_console if as_json else console  # with --json, stdout carries the JSON only
    with contextlib.ExitStack() as stack, refusals():
        b = _load(bundle)
        cfg = b.config
        untrained = _untrained_line(cfg)
        if untrained is not None:  # said first: what follows is the policy outside its training
            err_console.print(f"[bold yellow]warning:[/] {_h(untrained)}; `robot check` and `robot run` refuse "
                              "them without --accept-untrained-gains")
        commands, task = _schedule_source(schedule, cfg, seed)
        if plant_design is not None and model is not None:
            fail("give either --model or --plant-design, not both")
        model_path = (_sim_model(b, model, task, info) if plant_design is None
                      else _other_plant(plant_design, cfg, task, stack))
        telemetry = None
        if telemetry_file is not None:
            telemetry = Telemetry([FileSink(telemetry_file)], cfg.telemetry.rate_hz, cfg.telemetry.batch_s)
        if seconds is not None and not seconds > 0:
            fail(f"--seconds must be positive, got {seconds}")
        modes = {} if task is None else {"energy_mode": task.measure.energy, "distance_mode": task.measure.distance}
        if task is not None and task.disturbances.in_evaluation:
            err_console.print(f"[bold yellow]warning:[/] {task.name} applies its pushes and noise in evaluation "
                              "([disturbances] in_evaluation = true); robot sim does not push its plant, so its "
                              "figures are of the unpushed task")
        report = simulate(b, commands, seconds, telemetry=telemetry, model_path=model_path, **modes)
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=2, default=str))
        _print_run(report.run, out=err_console)
    else:
        console.print(f"simulated {report.seconds:.2f} s: distance {report.distance_m:.3f} m "
                      f"({report.distance_mode}; raw path {report.path_distance_m:.3f} m), "
                      f"energy {_fmt(report.energy_wh, ' Wh', 4)} (power board), "
                      f"E_mech {report.mech_energy_sampled_wh:.4f} Wh sampled (Eq. 8), "
                      f"{report.mech_energy_wh:.4f} Wh integrated (Eq. 4)")
        cot, cot_mech = _fmt(report.cot_j_per_m, " J/m", 2), _fmt(report.cot_mech_j_per_m, " J/m", 2)
        console.print(f"CoT {cot}, CoT_mech {cot_mech} (energy {report.energy_mode}, as dogger evaluate), "
                      f"torso height at end {report.base_height_m:.3f} m")
        other = ("integrated over the physics steps (what the power board measures)"
                 if report.energy_mode == "sampled" else "sampled once per period (Eq. 8)")
        value = report.cot_integral_j_per_m if report.energy_mode == "sampled" else report.cot_sampled_j_per_m
        console.print(f"CoT with E_mech {other}: {_fmt(value, ' J/m', 2)}")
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
    robot_app.command("legs")(legs)
    robot_app.command("sim")(sim)
    robot_app.command("report")(robot_report)
    app.add_typer(robot_app, name="robot")
