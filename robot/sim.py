"""The real runtime against emulated hardware: emulated motors (virtual CAN), IMU and power board on a
plant, all in simulated time. `simulate` is what `dogger robot sim` runs.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import os
from pathlib import Path
from typing import Any, Callable

import can

from robot.bundle import Bundle, OnnxPolicy
from robot.clock import SimClock
from robot.commands import CommandSource
from robot.deploy_config import DeployConfig
from robot.driver import CyberGearBus
from robot.emulator import EmulatedRobot
from robot import measure
from robot.energy import cost_of_transport
from robot.imu import EmulatedImu
from robot.plant import Plant
from robot.power_board import EmulatedPowerBoard, PowerBoard
from robot.runtime import LEG_NAMES, Hardware, RunReport, Runtime
from robot.telemetry import Telemetry

log = logging.getLogger(__name__)
_COUNTER = itertools.count()
# The emulated motors answer from Python threads: on a loaded machine a reply can take longer than a
# real motor's (0.05 s missed replies on a loaded 2-core machine). Simulated time does not move while the
# loop waits, so a longer timeout costs nothing but the wait for a motor that really is silent.
EMULATED_REPLY_TIMEOUT_S = 0.5


class PlantPower:
    """Total electrical power over the last advance: ΔE_mech/dt of the plant + P_system."""

    def __init__(self, plant: Plant, system_power_w: float) -> None:
        self.plant, self.system_power_w = plant, system_power_w
        self._last_j = plant.metrics().mech_energy_j
        self.watts = system_power_w

    def update(self, dt: float) -> None:
        e = self.plant.metrics().mech_energy_j
        self.watts = (e - self._last_j) / dt + self.system_power_w if dt > 0 else self.system_power_w
        self._last_j = e


@dataclasses.dataclass
class EmulatedSetup:
    """Everything a simulated run needs; `close()` stops the threads and buses."""

    clock: SimClock
    plant: Plant
    emulator: EmulatedRobot
    imu: EmulatedImu
    board: EmulatedPowerBoard | None
    hardware: Hardware
    _buses: list[can.BusABC]

    def close(self) -> None:
        commands = self.hardware.commands
        if hasattr(commands, "close"):
            commands.close()
        if self.hardware.telemetry is not None:
            self.hardware.telemetry.close()
        self.emulator.stop()
        if self.board is not None:
            self.board.stop()
        for bus in self._buses:
            bus.shutdown()


def build_emulated(config: DeployConfig, plant: Plant,
                   commands: CommandSource | Callable[[SimClock], CommandSource], *,
                   telemetry: Telemetry | None = None, power_board: bool = True,
                   emulated_motor_ids: Any = None) -> EmulatedSetup:
    """Wire the runtime's hardware to emulators on fresh virtual channels.

    Reply timeouts are at least `EMULATED_REPLY_TIMEOUT_S` (wall clock).

    Args:
      config: the bundle's deploy.toml.
      plant: the physics.
      commands: a command source, or a factory taking the clock (for TCP sources).
      telemetry: where samples go (None: none).
      power_board: emulate the power board too.
      emulated_motor_ids: the ids the emulated motors really have (default: the bundle's), to test a
        bundle that does not match the robot.
    """
    prefix = f"dogger-sim-{os.getpid()}-{next(_COUNTER)}"
    channels = [f"{prefix}-{ch}" for ch in config.can.channels]
    clock = SimClock()
    c = config.can
    emulator = EmulatedRobot(plant, channels, emulated_motor_ids or c.motor_ids, host_id=c.host_id,
                             ranges=config.ranges, signs=c.motor_sign, offsets=c.zero_offset)
    emulator.start()
    clock.add_listener(emulator.advance)
    buses: list[can.BusABC] = []
    legs = []
    for leg, ch in enumerate(channels):
        bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
        buses.append(bus)
        legs.append(CyberGearBus(bus, c.motor_ids[leg], host_id=c.host_id, ranges=config.ranges,
                                 reply_timeout_s=max(c.reply_timeout_s, EMULATED_REPLY_TIMEOUT_S),
                                 name=f"{LEG_NAMES[leg]}:{c.channels[leg]}"))
    board, reader = None, None
    if power_board:
        power = PlantPower(plant, config.energy.system_power_w)
        board = EmulatedPowerBoard(f"{prefix}-power", lambda: power.watts,
                                   board_id=config.power_board.board_id)
        clock.add_listener(power.update)
        clock.add_listener(board.advance)
        board.start()
        pbus = can.Bus(interface="virtual", channel=f"{prefix}-power", receive_own_messages=False)
        buses.append(pbus)
        reader = PowerBoard(pbus, config.power_board.board_id, config.power_board.host_id, timeout_s=0.02)
    imu = EmulatedImu(plant.imu)
    source = commands(clock) if callable(commands) and not hasattr(commands, "current") else commands
    hw = Hardware(legs=legs, imu=imu, commands=source, power=reader, telemetry=telemetry)
    return EmulatedSetup(clock, plant, emulator, imu, board, hw, buses)


@dataclasses.dataclass
class SimReport:
    """What `dogger robot sim` prints.

    Distance, energies and CoT cover the policy's run: from the end of the stand-up ramp
    (deploy.toml `control.stand_up_s`, when the schedule's clock starts) to the end, the window the
    MJX evaluation measures. `whole_run` has the same figures with the stand-up included.
    """

    seconds: float
    distance_m: float  # Δs by `distance_mode` (robot.measure: "floor", the route walked)
    energy_wh: float | None  # from the emulated power board, as measured on the robot
    energy_model_wh: float  # Eq. 2-4 integrated in the physics
    mech_energy_wh: float  # Eq. 4 integrated at every physics step
    mech_energy_sampled_wh: float  # Eq. 8: Eq. 4 at the end of each 20 ms period (as MJX sums it)
    cot_j_per_m: float  # the headline: (E_mech by `energy_mode` + P_system·T) / Δs, as `dogger evaluate`
    cot_mech_j_per_m: float  # E_mech by `energy_mode` / Δs
    cot_sampled_j_per_m: float  # (Eq. 8 sampled E_mech + P_system·T) / Δs
    cot_integral_j_per_m: float  # (Eq. 4 integrated + P_system·T) / Δs: what a power board measures
    path_distance_m: float  # the raw path length of the torso, sway included
    energy_mode: str
    distance_mode: str
    base_height_m: float
    stand_up_s: float
    commanded_m: float | None  # ∫|v_cmd| dt over the window (None: not a schedule)
    implausible: list[str]
    whole_run: dict[str, Any]
    run: RunReport

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["run"] = self.run.to_dict()
        return d


def _window(before, after, power_wh: tuple[float | None, float | None], system_power_w: float, *,
            track=None, dt: float = 0.02, energy_mode: str = measure.ENERGY_MODES[0],
            distance_mode: str = "floor") -> dict[str, Any]:
    """Distance, energies and CoT between two `PlantMetrics`, by the definitions of robot.measure:
    Δs from the torso's ground `track` over the window (one row per control period; without one, the
    plant's path length), E_mech by `energy_mode`."""
    seconds = after.time_s - before.time_s
    path = after.distance_m - before.distance_m
    distance = path
    if track is not None and len(track) >= 2:
        distance = measure.distance(track, dt, distance_mode)
    mech_j = after.mech_energy_j - before.mech_energy_j
    sampled_j = (after.mech_energy_sampled_j or 0.0) - (before.mech_energy_sampled_j or 0.0)
    headline_j = sampled_j if measure.check_mode("energy", energy_mode, measure.ENERGY_MODES) == "sampled" else mech_j
    total_j = mech_j + system_power_w * seconds
    board = None if power_wh[1] is None else power_wh[1] - (power_wh[0] or 0.0)
    return {"seconds": seconds, "distance_m": distance, "path_distance_m": path, "energy_wh": board,
            "energy_model_wh": total_j / 3600.0,
            "mech_energy_wh": mech_j / 3600.0, "mech_energy_sampled_wh": sampled_j / 3600.0,
            "cot_j_per_m": cost_of_transport(headline_j + system_power_w * seconds, distance),
            "cot_integral_j_per_m": cost_of_transport(total_j, distance),
            "cot_sampled_j_per_m": cost_of_transport(sampled_j + system_power_w * seconds, distance),
            "cot_mech_j_per_m": cost_of_transport(headline_j, distance)}


def _commanded(commands: CommandSource, seconds: float, dt: float) -> float | None:
    """∫|(vx, vy)| dt of a schedule over its first `seconds` (None for a stream)."""
    entries = getattr(commands, "entries", None)
    if entries is None:
        return None
    from robot.plausibility import commanded_distance

    steps = int(round(seconds / dt))
    cmds, k = [], 0
    for i in range(steps):
        t = i * dt
        while k + 1 < len(entries) and entries[k + 1].t <= t + 1e-9:
            k += 1
        cmds.append(entries[k].command.as_tuple() if entries[k].t <= t + 1e-9 else (0.0, 0.0, 0.0))
    return commanded_distance(cmds, dt)


def simulate(bundle: Bundle, commands: CommandSource, seconds: float | None = None, *,
             telemetry: Telemetry | None = None, plant: Plant | None = None,
             model_path: Path | None = None, energy_mode: str | None = None,
             distance_mode: str = "floor") -> SimReport:
    """Run the bundle's policy in the real runtime against the MuJoCo model of its design.

    Args:
      bundle: a loaded bundle.
      commands: the velocity commands (a schedule starts when the stand-up ramp ends and ends the
        run when it runs out).
      seconds: simulated time limit, the stand-up ramp included (None: until the schedule ends).
      telemetry: where samples go.
      plant: the physics (default: MuJoCo on `model_path`).
      model_path: the MJCF (default: the bundle's model.file).
      energy_mode, distance_mode: the headline's definitions (robot.measure; a task's `[measure]`;
        default: the built-in tasks' energy accounting).
    """
    if energy_mode is None:
        from robot.measure import DEFAULT_ENERGY as energy_mode
    measure.check_mode("energy", energy_mode, measure.ENERGY_MODES)
    measure.check_mode("distance", distance_mode, measure.DISTANCE_MODES)
    config = bundle.config
    if plant is None:
        from robot.mujoco_plant import MujocoPlant

        m = config.model
        plant = MujocoPlant(model_path or bundle.model_path, m.actuators, imu_quat_sensor=m.imu_quat_sensor,
                            imu_gyro_sensor=m.imu_gyro_sensor, torso_body=m.torso_body,
                            power=config.power_model)
    setup = build_emulated(config, plant, commands, telemetry=telemetry)
    stand_up = config.control.stand_up_s
    start = plant.metrics()
    track = getattr(plant, "track", None)  # the torso's ground track per control period, if the plant keeps it
    marks = {"policy": (start, 0.0, 0)}

    def mark() -> None:  # the policy takes over: the evaluation's window starts here
        power = setup.hardware.power
        marks["policy"] = (plant.metrics(), None if power is None else power.energy.total_wh,
                           0 if track is None else len(track) - 1)

    if stand_up > 0:
        setup.clock.at(setup.clock.now() + stand_up, mark)
    try:
        runtime = Runtime(config, OnnxPolicy(bundle.policy_path), setup.hardware, setup.clock)
        report = runtime.run(seconds, stop_after_trip_s=0.5, shutdown=False)
        metrics = plant.metrics()
        runtime.shutdown(damp_s=0.0)
        report.motors = runtime.report(report.duration_s).motors  # the modes the stops brought back
    finally:
        setup.close()
    system_w = config.energy.system_power_w
    before, board_before, first = marks["policy"]
    if metrics.time_s < stand_up - 1e-9:  # the run ended inside the ramp: no policy window
        before, board_before = metrics, report.energy_wh
        first = None if track is None else len(track) - 1
    period = 1.0 / config.control.rate_hz
    modes = {"dt": period, "energy_mode": energy_mode, "distance_mode": distance_mode}
    window = _window(before, metrics, (board_before, report.energy_wh), system_w,
                     track=None if track is None else track[first:], **modes)
    whole = _window(start, metrics, (0.0, report.energy_wh), system_w, track=track, **modes)
    commanded = _commanded(commands, window["seconds"], period)
    from robot.plausibility import implausible

    fell = report.started and metrics.base_height_m < 0.5 * start.base_height_m
    reasons = implausible(distance_m=window["distance_m"], commanded_m=commanded, cot=window["cot_j_per_m"],
                          mech_energy_j=window["mech_energy_wh"] * 3600.0, fell=fell)
    return SimReport(
        seconds=window["seconds"], distance_m=window["distance_m"], energy_wh=window["energy_wh"],
        energy_model_wh=window["energy_model_wh"], mech_energy_wh=window["mech_energy_wh"],
        mech_energy_sampled_wh=window["mech_energy_sampled_wh"], cot_j_per_m=window["cot_j_per_m"],
        cot_mech_j_per_m=window["cot_mech_j_per_m"], cot_sampled_j_per_m=window["cot_sampled_j_per_m"],
        cot_integral_j_per_m=window["cot_integral_j_per_m"], path_distance_m=window["path_distance_m"],
        energy_mode=energy_mode, distance_mode=distance_mode,
        base_height_m=metrics.base_height_m,
        stand_up_s=min(stand_up, metrics.time_s), commanded_m=commanded, implausible=reasons,
        whole_run=whole, run=report,
    )
