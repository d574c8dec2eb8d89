"""`dogger view`: MuJoCo's viewer on any design at its `home` keyframe, optionally walking under a policy.

    dogger view d1n                                   # the design standing at home (viewer window)
    dogger view --design d1n                          # the same (as `dogger export --design`)
    dogger view 1.1,0.8,1.2,30,5 --policy runs/quick  # the universal policy on this design; keys steer
    dogger view bundle/task1 --schedule task1         # a bundle walking a task's commands
    dogger view d1n --policy runs/quick --video d1n.gif --seconds 8   # offscreen: an animated GIF

The scene always starts at the model's `home` keyframe (`mj_resetDataKeyframe`: pose and the standing
controls), whatever the model's default pose. With a policy, the bundle's ONNX runs in the robot
runtime on emulated motors, as `dogger robot sim` runs it, and the viewer shows its physics. Keys
(viewer window): arrow up/down vx ±0.1 m/s, arrow left/right yaw ±0.2 rad/s, comma/period vy ±0.1 m/s,
space stops. Without a display (no DISPLAY/WAYLAND_DISPLAY) or with --video, it runs offscreen for
--seconds and writes a GIF (the report's renderer, MUJOCO_GL egl or osmesa) that plays in real time
(its frames' durations add up to the simulated seconds). Offscreen, a policy walks forward at
`DEFAULT_VX` unless --vx or --schedule says otherwise; without a policy the design stands, and the
command says so.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np
import typer

from codesign.cli._common import console, err_console, refusals

HOME_KEY = "home"
VX_STEP, VY_STEP, YAW_STEP = 0.1, 0.1, 0.2
VIDEO_FPS = 20
DEFAULT_VX = 0.5  # m/s: the offscreen walk when neither --vx nor --schedule is given (clipped to the bundle's bounds)


class ViewError(ValueError):
    """Bad input to `dogger view`."""


@dataclasses.dataclass
class ViewResult:
    """What an offscreen session measured (and the GIF it wrote, if any)."""

    seconds: float
    start_qpos: list[float]
    home_qpos: list[float]
    torso_height_m: float  # free joint z at the end
    displacement_m: tuple[float, float]  # torso x, y moved from the start
    video: str | None
    frames: int = 0  # in the GIF
    frame_ms: tuple[int, ...] = ()  # each GIF frame's duration; they add up to `seconds`


def has_display(environ: dict[str, str] | None = None) -> bool:
    env = os.environ if environ is None else environ
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def _is_bundle(path: Path) -> bool:
    return path.is_dir() and (path / "deploy.toml").is_file()


def resolve(target: str, policy: Optional[Path], work: Path) -> tuple[Path, Any]:
    """(scene.xml to show, loaded bundle or None) for the command's arguments; builds what is needed
    (the design's model folder, a bundle of a policy run for the design) in `work`."""
    from geometry import Design

    path = Path(target)
    bundle = None
    design = None
    if _is_bundle(path):
        from robot.bundle import load_bundle

        bundle = load_bundle(path)
        if policy is not None:
            raise ViewError(f"{path} is a bundle with its own policy; leave out --policy, or view a design "
                            "with --policy RUN")
        return Path(bundle.model_path).parent / "scene.xml", bundle
    if path.suffix == ".xml" or path.is_dir():
        scene = path / "scene.xml" if path.is_dir() else path
        if not scene.is_file():
            raise ViewError(f"{target}: no such model (give a design name, λ1,λ2,λ3,ø,o, a scene.xml, a model "
                            "folder or a bundle)")
        if policy is not None:
            raise ViewError(f"{target}: a policy runs on a design or a bundle, not on a bare scene file")
        return scene, None
    try:
        design = Design.parse(target)
    except ValueError as exc:
        raise ViewError(str(exc)) from None
    from mjcf_builder.writer import write_model_dir

    write_model_dir(design, work / "mjcf")
    if policy is None:
        return work / "mjcf" / "scene.xml", None
    if _is_bundle(policy):
        from robot.bundle import load_bundle

        bundle = load_bundle(policy)
        theirs = np.asarray(bundle.config.design.vector, float)
        if theirs.shape != design.space_vector().shape or not np.allclose(theirs, design.space_vector()):
            raise ViewError(f"bundle {policy} is built for design {', '.join(f'{x:g}' for x in theirs)}, not "
                            f"{design.label()}; view the bundle itself, or pass the policy's run folder")
        return Path(bundle.model_path).parent / "scene.xml", bundle
    from codesign.bundle import deploy_params_from_spec, training_env, write_bundle
    from codesign.evaluation import checkpoint_file
    from codesign.ppo.export import policy_arrays
    from robot.bundle import load_bundle

    arrays = policy_arrays(checkpoint_file(policy))
    out = write_bundle(arrays, design.space_vector(), deploy_params_from_spec(design, env=training_env(checkpoint_file(policy))),
                       work / "mjcf", work / "bundle", space=design.space)
    bundle = load_bundle(out)
    return Path(bundle.model_path).parent / "scene.xml", bundle


def home_reset(model, data) -> None:
    """Reset `data` to the model's home keyframe (pose and controls); refuse a model without one."""
    import mujoco

    key = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)
    if key < 0:
        raise ViewError(f"the model has no {HOME_KEY!r} keyframe to start from")
    mujoco.mj_resetDataKeyframe(model, data, key)
    mujoco.mj_forward(model, data)


class KeyCommands:
    """A command source steered by the viewer's keys (and readable by the runtime)."""

    def __init__(self, bounds, start=(0.0, 0.0, 0.0)) -> None:
        self.bounds = bounds
        self.cmd = list(start)
        self.lock = threading.Lock()

    def key(self, keycode: int) -> None:
        steps = {265: (0, VX_STEP), 264: (0, -VX_STEP), 263: (2, YAW_STEP), 262: (2, -YAW_STEP),
                 44: (1, VY_STEP), 46: (1, -VY_STEP)}  # GLFW: up, down, left, right, comma, period
        with self.lock:
            if keycode == 32:
                self.cmd = [0.0, 0.0, 0.0]
            elif keycode in steps:
                axis, step = steps[keycode]
                self.cmd[axis] = round(self.cmd[axis] + step, 3)
        console.print(f"command vx {self.cmd[0]:+.2f} m/s, vy {self.cmd[1]:+.2f} m/s, yaw {self.cmd[2]:+.2f} rad/s")

    def current(self, now: float):
        from robot.commands import validate_command

        with self.lock:
            return validate_command({"vx": self.cmd[0], "vy": self.cmd[1], "yaw": self.cmd[2]}, self.bounds)

    def finished(self, now: float) -> bool:
        return False


def _schedule(bundle, schedule: Optional[str], vx: float, seconds: float):
    """The commands of an offscreen or scheduled session: a task's (by name or file), else vx."""
    from robot.commands import ScheduleSource

    if schedule:
        from codesign.task import load_task

        task = load_task(schedule)
        return ScheduleSource.from_steps(task.commands(0), task.control_dt, bundle.config.command_bounds)
    steps = max(1, int(round(seconds / 0.02)))
    return ScheduleSource.from_steps(np.tile([vx, 0.0, 0.0], (steps, 1)), 0.02, bundle.config.command_bounds)


def run_offscreen(scene: Path, bundle, *, seconds: float, vx: float = 0.0, schedule: Optional[str] = None,
                  video: Optional[Path] = None) -> ViewResult:
    """Simulate `seconds` from `home` (under the bundle's policy when given) and write `video`."""
    import mujoco

    frames: list[np.ndarray] = []
    times: list[float] = []
    if bundle is None:
        model = mujoco.MjModel.from_xml_path(str(scene))
        data = mujoco.MjData(model)
        home_reset(model, data)
        home = data.qpos.copy()
        start = data.qpos.copy()
        n = int(round(seconds / model.opt.timestep))
        for i in range(n + 1):
            if float(data.time) >= len(times) / VIDEO_FPS - 1e-9 and i < n:
                frames.append(data.qpos.copy())
                times.append(float(data.time))
            if i < n:
                mujoco.mj_step(model, data)
        end = data.qpos.copy()
        end_time = float(data.time)
    else:
        from robot.mujoco_plant import MujocoPlant
        from robot.sim import simulate

        class Recording(MujocoPlant):
            """Keeps the first state at or after each 1/VIDEO_FPS s of simulated time."""

            t = 0.0

            def step(self, step_dt: float) -> None:
                super().step(step_dt)
                self.t += step_dt
                if self.t >= len(times) / VIDEO_FPS - 1e-9:
                    frames.append(self.data.qpos.copy())
                    times.append(self.t)

        m = bundle.config.model
        plant = Recording(bundle.model_path, m.actuators, imu_quat_sensor=m.imu_quat_sensor,
                          imu_gyro_sensor=m.imu_gyro_sensor, torso_body=m.torso_body, power=bundle.config.power_model)
        home = plant.model.key_qpos[mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_KEY, HOME_KEY)].copy()
        start = plant.data.qpos.copy()
        frames.append(start.copy())
        times.append(0.0)
        simulate(bundle, _schedule(bundle, schedule, vx, seconds), seconds, plant=plant)
        end = plant.data.qpos.copy()
        end_time = plant.t
        if times[-1] >= end_time - 1e-9 and len(times) > 1:  # the last state closes the last frame
            frames.pop()
            times.pop()
    from codesign.study.render import gif_durations_ms

    durations = gif_durations_ms(times, end_time)
    written = None
    if video is not None:
        written = _write_video(scene, frames, times, durations, Path(video).resolve())
    return ViewResult(seconds=end_time, start_qpos=start.tolist(), home_qpos=home.tolist(),
                      torso_height_m=float(end[2]), displacement_m=(float(end[0] - start[0]), float(end[1] - start[1])),
                      video=written, frames=len(frames), frame_ms=tuple(durations))


def _write_video(scene: Path, frames, times, durations: list[int], video: Path) -> str:
    from codesign.study.render import render_all

    if video.suffix.lower() != ".gif":
        raise ViewError(f"--video {video}: write a .gif (Pillow; no video encoder is installed)")
    job = {"items": [{"scene": str(scene), "frames": [frames[0].tolist()], "out": str(video.with_suffix(".png")),
                      "width": 480, "height": 360, "gif": str(video), "gif_frames": [f.tolist() for f in frames],
                      "gif_labels": [f"t = {t:.1f} s" for t in times], "gif_fps": VIDEO_FPS,
                      "gif_durations_ms": durations,
                      "gif_width": 480, "gif_height": 360}]}
    with tempfile.TemporaryDirectory() as tmp:
        backend, errors = render_all(job, Path(tmp) / "job.json")
    video.with_suffix(".png").unlink(missing_ok=True)
    if backend is None:
        raise ViewError("no offscreen OpenGL backend of MuJoCo works here (" + "; ".join(errors)
                        + "); install libegl1 or libosmesa6")
    return str(video.name if video.parent == Path.cwd() else video)


def run_window(scene: Path, bundle, *, schedule: Optional[str], vx: float, seconds: Optional[float]) -> None:
    """MuJoCo's passive viewer, in real time, until the window closes (or `seconds`)."""
    import mujoco
    import mujoco.viewer

    if bundle is None:
        model = mujoco.MjModel.from_xml_path(str(scene))
        data = mujoco.MjData(model)
        home_reset(model, data)
        with mujoco.viewer.launch_passive(model, data) as v:
            t0 = time.monotonic()
            while v.is_running() and (seconds is None or data.time < seconds):
                mujoco.mj_step(model, data)
                v.sync()
                lag = data.time - (time.monotonic() - t0)
                if lag > 0:
                    time.sleep(lag)
        return
    from robot.mujoco_plant import MujocoPlant
    from robot.sim import simulate

    keys = KeyCommands(bundle.config.command_bounds, (vx, 0.0, 0.0))
    source = _schedule(bundle, schedule, vx, seconds or 0.0) if schedule else keys
    m = bundle.config.model
    holder: dict[str, Any] = {}

    class Shown(MujocoPlant):
        def step(self, step_dt: float) -> None:
            super().step(step_dt)
            v = holder["viewer"]
            if not v.is_running():
                raise KeyboardInterrupt
            v.sync()
            lag = self.t - (time.monotonic() - holder["t0"])
            if lag > 0:
                time.sleep(lag)

        t = property(lambda self: float(self.data.time))

    plant = Shown(bundle.model_path, m.actuators, imu_quat_sensor=m.imu_quat_sensor, imu_gyro_sensor=m.imu_gyro_sensor,
                  torso_body=m.torso_body, power=bundle.config.power_model)
    with mujoco.viewer.launch_passive(plant.model, plant.data, key_callback=keys.key) as v:
        holder.update(viewer=v, t0=time.monotonic() - float(plant.data.time))
        try:
            simulate(bundle, source, seconds, plant=plant)
        except KeyboardInterrupt:
            pass


def view(
    target: Optional[str] = typer.Argument(None, help="A design (d1n, d2n, d1star, d2star or λ1,λ2,λ3,ø,o), a "
                                                      "scene.xml, a model folder or a bundle."),
    design: Optional[str] = typer.Option(None, "--design", "-d", help="The same as TARGET (as `dogger export "
                                                                      "--design` takes it)."),
    policy: Optional[Path] = typer.Option(None, "--policy", help="A policy run folder or checkpoint (or a bundle "
                                                                 "built for this design): it walks the design."),
    schedule: Optional[str] = typer.Option(None, "--schedule", help="Commands from a task (task1, task2 or a task "
                                                                    "TOML) instead of the keys."),
    vx: Optional[float] = typer.Option(None, "--vx", help="Forward command, m/s: the start (window: keys steer "
                                                          "from 0) or the whole run (offscreen: default "
                                                          f"{DEFAULT_VX:g}, a walk)."),
    seconds: Optional[float] = typer.Option(None, "--seconds", help="Simulated seconds (default: until the window "
                                                                    "closes; offscreen 5 s)."),
    video: Optional[Path] = typer.Option(None, "--video", help="Run offscreen and write this animated .gif."),
) -> None:
    """MuJoCo's viewer on a design at its home keyframe, optionally walking under a policy."""
    with refusals():
        if target is not None and design is not None:
            raise ViewError(f"give the design once: {target!r} or --design {design!r}, not both")
        target = target if target is not None else design
        if target is None:
            raise ViewError("give a design to view: dogger view D, or dogger view --design D (D: d1n, d2n, d1star, "
                            "d2star, λ1,λ2,λ3,ø,o, a scene.xml, a model folder or a bundle)")
        if seconds is not None and not 0 < seconds <= 600:
            raise ViewError(f"--seconds = {seconds} is out of range; allowed: 0 to 600")
        if video is not None and video.suffix.lower() != ".gif":
            raise ViewError(f"--video {video}: write a .gif (Pillow; no video encoder is installed)")
        if schedule is not None and policy is None and not _is_bundle(Path(target)):
            raise ViewError("--schedule commands a policy: give --policy (or view a bundle)")
        with tempfile.TemporaryDirectory() as tmp:
            scene, bundle = resolve(target, policy, Path(tmp))
            offscreen = video is not None or not has_display()
            if offscreen:
                out = video or Path(f"view_{Path(target).name.replace(',', '_')}.gif")
                if video is None:
                    err_console.print(f"no display (DISPLAY and WAYLAND_DISPLAY unset): running offscreen, "
                                      f"writing {out}")
                walk = offscreen_command(bundle, vx, schedule)
                console.print(walk[1])
                r = run_offscreen(scene, bundle, seconds=seconds or 5.0, vx=walk[0], schedule=schedule, video=out)
                console.print(f"{r.seconds:.1f} s from home: torso at {r.torso_height_m:.3f} m, moved "
                              f"{r.displacement_m[0]:+.2f} m in x, {r.displacement_m[1]:+.2f} m in y → {r.video} "
                              f"({r.frames} frames, {sum(r.frame_ms) / 1000:.2f} s at real time)")
                return
            run_window(scene, bundle, schedule=schedule, vx=vx or 0.0, seconds=seconds)


def offscreen_command(bundle, vx: Optional[float], schedule: Optional[str]) -> tuple[float, str]:
    """(forward command, the line saying what the offscreen run does)."""
    if bundle is None:
        return 0.0, ("no policy: the design stands at its home keyframe (give --policy RUN, or view a bundle, "
                     "to walk it)")
    if schedule:
        return 0.0, f"walking the commands of {schedule}"
    if vx is None:
        hi = float(bundle.config.command_bounds.vx[1])
        vx = min(DEFAULT_VX, hi)
        return vx, f"walking forward at vx {vx:.2f} m/s (the offscreen default; --vx V to change, --vx 0 to stand)"
    if vx == 0:
        return 0.0, "vx 0: the policy holds the design standing"
    return vx, f"walking at vx {vx:+.2f} m/s"


def register(app: typer.Typer) -> None:
    app.command("view")(view)
