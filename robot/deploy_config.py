"""deploy.toml: the schema of a bundle's robot settings, parsed strictly (stdlib tomllib only).

Every table is a frozen dataclass; every key has a kind, and where it is a list, a length. Unknown
tables or keys, wrong types and wrong lengths are refused with `BundleError` naming the key. Keys with a
default may be left out; `DeployConfig.to_dict` always writes all of them. docs/robot.md lists the schema.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from typing import Any, Mapping

from robot import cybergear as cg
from robot.commands import CommandBounds
from robot.energy import PowerModel
from robot.errors import BundleError
from robot.observation import ACTUATOR_NAMES, NUM_JOINTS, ObsLayout, layout_for

BUNDLE_FORMAT = "dogger-bundle-1"
N = NUM_JOINTS


def _key(kind: str, default: Any = dataclasses.MISSING, n: int | None = None) -> Any:
    """A dataclass field with its TOML kind: float, int, str, bool, floats, ints, strs, ids, pair."""
    meta = {"kind": kind, "n": n}
    if isinstance(default, (list, tuple)):
        value = tuple(default)
        return dataclasses.field(default_factory=lambda: value, metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


DESIGN_OBSERVATIONS = ("box", "raw")  # geometry.space.OBSERVATIONS, which the runtime does not import


@dataclasses.dataclass(frozen=True)
class DesignTable:
    """The design the bundle's policy drives. A thesis bundle has `vector` alone: [λ1, λ2, λ3, ø mm, o mm],
    observed raw. A bundle of another design space also names the space, its parameters (the vector's
    order), the sampling box (`low`, `high`), how the policy observes the vector (`observation`: "box",
    (v - low) / (high - low); "raw", as it is) and the five thesis `quantities` [λ1, λ2, λ3, ø, o] the
    design sets (the spring feed-forward takes ø and o)."""

    vector: tuple[float, ...] = _key("floats")  # the design over its space (5 numbers for the thesis's)
    space: str = _key("str", "")
    parameters: tuple[str, ...] = _key("strs", ())
    low: tuple[float, ...] = _key("floats", ())
    high: tuple[float, ...] = _key("floats", ())
    observation: str = _key("str", "")
    quantities: tuple[float, ...] = _key("floats", ())

    @property
    def over_space(self) -> bool:
        """True for a design of another space than the thesis's (the keys beyond `vector` are set)."""
        return bool(self.parameters)

    @property
    def core(self) -> tuple[float, ...]:
        """The five thesis quantities [λ1, λ2, λ3, ø mm, o mm] the design sets."""
        return self.quantities if self.over_space else self.vector

    def observed(self) -> Any:
        """The policy's design observation (float64): the vector raw, or mapped by the box in float32
        the way the trainer computes it (codesign.env.quadruped `design_observation`)."""
        import numpy as np

        v = np.asarray(self.vector, dtype=np.float64)
        if not self.over_space or self.observation == "raw":
            return v
        low = np.asarray(self.low, dtype=np.float32)
        span = (np.asarray(self.high, dtype=np.float64) - np.asarray(self.low, dtype=np.float64)).astype(np.float32)
        return ((v.astype(np.float32) - low) / span).astype(np.float64)

    def written(self) -> dict[str, Any]:
        """The keys deploy.toml holds: `vector` alone for a thesis design."""
        if not self.over_space:
            return {"vector": list(self.vector)}
        return {f.name: _plain(getattr(self, f.name)) for f in dataclasses.fields(self)}


@dataclasses.dataclass(frozen=True)
class ActionTable:
    standing_pose: tuple[float, ...] = _key("floats", n=N)  # rad, joint coordinates
    scale: tuple[float, ...] = _key("floats", n=N)  # q_des = standing + scale * action
    lower: tuple[float, ...] = _key("floats", n=N)  # q_des bounds, rad
    upper: tuple[float, ...] = _key("floats", n=N)


@dataclasses.dataclass(frozen=True)
class ControlTable:
    kp: tuple[float, ...] = _key("floats", n=N)  # N·m/rad
    kd: tuple[float, ...] = _key("floats", n=N)  # N·m·s/rad
    rate_hz: float = _key("float", 50.0)
    damping_kd: float = _key("float", 1.0)  # Kd of the safe (damping) state, Kp = 0
    torque_limit: float = _key("float", 12.0)  # |τ_ff| clip, N·m
    stand_up_s: float = _key("float", 2.0)  # ramp from the measured pose to standing before the policy


@dataclasses.dataclass(frozen=True)
class SpringTable:
    c_s: float = _key("float", 4180.0)  # N/m
    gain: float = _key("float", 1.0)  # 1 cancels the spring (Sec. III-C3)


@dataclasses.dataclass(frozen=True)
class CanTable:
    interface: str = _key("str", "socketcan")
    channels: tuple[str, ...] = _key("strs", ("can0", "can1", "can2", "can3"), n=4)  # FL, FR, RL, RR
    motor_ids: tuple[tuple[int, ...], ...] = _key("ids", ((1, 2, 3), (4, 5, 6), (7, 8, 9), (10, 11, 12)))
    host_id: int = _key("int", cg.DEFAULT_HOST_ID)
    position_range: float = _key("range", cg.POSITION_RANGE_12_5)  # 12.5 or "4pi" (HARDWARE.md §1.4)
    reply_timeout_s: float = _key("float", 0.005)
    motor_sign: tuple[float, ...] = _key("floats", (1.0,) * N, n=N)  # joint = sign * motor + offset
    zero_offset: tuple[float, ...] = _key("floats", (0.0,) * N, n=N)  # joint angle at motor zero, rad
    # The motors' own CAN timeout (debugger table 0x200C CAN_TIMEOUT), written and read back at start:
    # a running motor that hears nothing for this long drops to reset mode by itself (host crashed, cable
    # cut). 5 control periods: longer than any loop hiccup the runtime tolerates, short enough that a
    # walking robot does not keep stepping on a stale target. 0: leave the motors' setting alone.
    motor_timeout_s: float = _key("float", 0.1)
    # Seconds per count of CAN_TIMEOUT. Not documented; python-cybergear assumes 1 ms [?] (docs/robot.md
    # says how to measure it on a motor).
    timeout_unit_s: float = _key("float", 0.001)

    @property
    def motor_timeout_counts(self) -> int:
        """CAN_TIMEOUT to write: motor_timeout_s in counts of timeout_unit_s."""
        return int(round(self.motor_timeout_s / self.timeout_unit_s))


@dataclasses.dataclass(frozen=True)
class CommandsTable:
    vx: tuple[float, ...] = _key("pair", (-0.6, 0.6))
    vy: tuple[float, ...] = _key("pair", (-0.8, 0.6))
    yaw: tuple[float, ...] = _key("pair", (-1.0, 1.0))
    timeout_s: float = _key("float", 1.0)  # lost stream after this long without a valid message
    first_message_s: float = _key("float", 30.0)


@dataclasses.dataclass(frozen=True)
class SafetyTable:
    """What trips the runtime into damping. Defaults and their sources: docs/robot.md (Trips)."""

    max_temperature_c: float = _key("float", 75.0)  # the firmware warns at 75, faults at 80
    imu_timeout_s: float = _key("float", 0.1)
    max_missed_replies: int = _key("int", 1)  # consecutive missed replies of one motor before damping
    # an intermittent motor: more than this fraction of one motor's last MISSED_WINDOW replies missed
    max_missed_fraction: float = _key("float", 0.1)
    # Torso tilt from the IMU (angle between the torso's z axis and up). Training ends an episode when
    # the body flips (thesis Sec. III, "Termination": > 90°); the shipped policy walks within a few degrees.
    max_tilt_deg: float = _key("float", 45.0)
    # A fall: tilted more than fall_tilt_deg and still rolling/pitching faster than max_tilt_rate_dps
    # (IMU gyro, yaw excluded). A torso toppling over a foot from 10° passes 20° at ≈110°/s (inverted
    # pendulum of 0.23 m, derived); the shipped policy walking (robot sim, d1n, task1/task2) stays under
    # 5° while contacts bring brief rate peaks of 110-120°/s, so neither limit alone would do.
    fall_tilt_deg: float = _key("float", 20.0)
    max_tilt_rate_dps: float = _key("float", 90.0)
    # A measured joint further than this outside action.lower/upper (the joint ranges; training ends an
    # episode at a joint limit, thesis Sec. III, "Termination"), rad.
    joint_range_margin_rad: float = _key("float", 0.1)
    # Power board: battery current and power. The thesis's robot runs on a 2 Ah Li-ion drill battery: 10 C
    # = 20 A continuous, the usual rating of a 2 Ah power-tool pack [?]; 20 A at the motors' 24 V.
    max_current_a: float = _key("float", 20.0)
    max_power_w: float = _key("float", 480.0)
    power_over_s: float = _key("float", 0.1)  # over a limit on consecutive readings this long trips
    # Tracking: |q_des sent − q measured| of one joint above this for tracking_error_s trips.
    max_tracking_error_rad: float = _key("float", 0.5)
    tracking_error_s: float = _key("float", 0.5)
    # After a trip `robot run` damps this long, then stops every motor (type 4) and exits.
    damping_s: float = _key("float", 1.0)


@dataclasses.dataclass(frozen=True)
class TrainedTable:
    """What the bundle's policy was trained with (written by `codesign.bundle.deploy_params_from_spec`):
    per joint the range of Kp and Kd it saw (Tab. V: nominal + U(kp_offset), nominal + U(kd_offset)),
    the torque limit, control rate, action scale, q_des bounds (joint ranges) and spring gain.
    `robot check`/`run` refuse settings outside it (robot.trained)."""

    kp_low: tuple[float, ...] = _key("floats", n=N)
    kp_high: tuple[float, ...] = _key("floats", n=N)
    kd_low: tuple[float, ...] = _key("floats", n=N)
    kd_high: tuple[float, ...] = _key("floats", n=N)
    torque_limit: float = _key("float")
    rate_hz: float = _key("float")
    action_scale: tuple[float, ...] = _key("floats", n=N)
    action_lower: tuple[float, ...] = _key("floats", n=N)
    action_upper: tuple[float, ...] = _key("floats", n=N)
    spring_gain: float = _key("float")
    source: str = _key("str", "")


@dataclasses.dataclass(frozen=True)
class TelemetryTable:
    rate_hz: float = _key("float", 25.0)
    batch_s: float = _key("float", 2.5)
    port: int = _key("int", 9100)


@dataclasses.dataclass(frozen=True)
class PowerBoardTable:
    enabled: bool = _key("bool", True)
    interface: str = _key("str", "socketcan")
    channel: str = _key("str", "can4")
    board_id: int = _key("int", 32)
    host_id: int = _key("int", 0)


@dataclasses.dataclass(frozen=True)
class ImuTable:
    i2c_bus: int = _key("int", 1)
    address: int = _key("int", 0x68)
    dmp_image: str = _key("str", "/opt/dogger/mpu6050_dmp20.bin")


@dataclasses.dataclass(frozen=True)
class ModelTable:
    file: str = _key("str", "model/scene.xml")  # relative to the bundle
    actuators: tuple[str, ...] = _key("strs", ACTUATOR_NAMES, n=N)
    imu_quat_sensor: str = _key("str", "imu_quat")
    imu_gyro_sensor: str = _key("str", "imu_gyro")
    torso_body: str = _key("str", "torso")


@dataclasses.dataclass(frozen=True)
class EnergyTable:
    resistance_ohm: float = _key("float", 0.45)
    torque_constant: float = _key("float", 0.87)
    velocity_constant: float = _key("float", 0.53)
    system_power_w: float = _key("float", 16.2)


_TABLES: dict[str, type] = {
    "design": DesignTable, "action": ActionTable, "control": ControlTable, "spring": SpringTable,
    "can": CanTable, "commands": CommandsTable, "safety": SafetyTable, "telemetry": TelemetryTable,
    "power_board": PowerBoardTable, "imu": ImuTable, "model": ModelTable, "energy": EnergyTable,
    "trained": TrainedTable,
}
_REQUIRED_TABLES = ("design", "observation", "action", "control")


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _value(kind: str, n: int | None, v: Any, where: str) -> Any:
    if kind == "float":
        if not _is_num(v):
            raise BundleError(f"{where} must be a finite number, got {v!r}")
        return float(v)
    if kind == "int":
        if not _is_int(v):
            raise BundleError(f"{where} must be an integer, got {v!r}")
        return v
    if kind == "str":
        if not isinstance(v, str):
            raise BundleError(f"{where} must be a string, got {v!r}")
        return v
    if kind == "bool":
        if not isinstance(v, bool):
            raise BundleError(f"{where} must be true or false, got {v!r}")
        return v
    if kind == "range":
        try:
            return cg.position_range(v)
        except (ValueError, TypeError) as exc:
            raise BundleError(f"{where}: {exc}") from None
    if not isinstance(v, (list, tuple)):
        raise BundleError(f"{where} must be a list, got {v!r}")
    want = 2 if kind == "pair" else n
    if want is not None and len(v) != want:
        raise BundleError(f"{where} must have {want} values, got {len(v)}")
    if kind in ("floats", "pair"):
        if not all(_is_num(x) for x in v):
            raise BundleError(f"{where} must hold finite numbers, got {v!r}")
        return tuple(float(x) for x in v)
    if kind == "strs":
        if not all(isinstance(x, str) for x in v):
            raise BundleError(f"{where} must hold strings, got {v!r}")
        return tuple(v)
    if kind == "ids":
        rows_ok = all(isinstance(r, (list, tuple)) and len(r) == 3 and all(map(_is_int, r)) for r in v)
        if len(v) != 4 or not rows_ok:
            raise BundleError(f"{where} must be 4 lists (FL, FR, RL, RR) of 3 integer motor ids, got {v!r}")
        return tuple(tuple(r) for r in v)
    raise ValueError(f"unknown key kind {kind!r}")


def _table(cls: type, data: Any, name: str) -> Any:
    if not isinstance(data, Mapping):
        raise BundleError(f"deploy.toml: [{name}] must be a table")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise BundleError(
            f"deploy.toml: unknown key(s) {', '.join(unknown)} in [{name}]; keys: {', '.join(fields)}")
    values = {}
    for key, f in fields.items():
        where = f"deploy.toml: {name}.{key}"
        if key not in data:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                raise BundleError(f"{where} is missing")
            continue
        values[key] = _value(f.metadata["kind"], f.metadata["n"], data[key], where)
    return cls(**values)


@dataclasses.dataclass(frozen=True)
class DeployConfig:
    """All of deploy.toml."""

    design: DesignTable
    observation: ObsLayout
    action: ActionTable
    control: ControlTable
    spring: SpringTable = SpringTable()
    can: CanTable = CanTable()
    commands: CommandsTable = CommandsTable()
    safety: SafetyTable = SafetyTable()
    telemetry: TelemetryTable = TelemetryTable()
    power_board: PowerBoardTable = PowerBoardTable()
    imu: ImuTable = ImuTable()
    model: ModelTable = ModelTable()
    energy: EnergyTable = EnergyTable()
    trained: TrainedTable | None = None  # absent in bundles written before it existed
    format: str = BUNDLE_FORMAT

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "DeployConfig":
        """Parse and validate; BundleError names the table and key."""
        allowed = set(_TABLES) | {"observation", "format"}
        unknown = sorted(set(data) - allowed)
        if unknown:
            raise BundleError(
                f"deploy.toml: unknown table(s) {', '.join(unknown)}; tables: {', '.join(sorted(allowed))}")
        if data.get("format") != BUNDLE_FORMAT:
            raise BundleError(f"deploy.toml: format must be {BUNDLE_FORMAT!r}, got {data.get('format')!r}")
        for name in _REQUIRED_TABLES:
            if name not in data:
                raise BundleError(f"deploy.toml: table [{name}] is missing")
        try:
            layout = ObsLayout.from_dict(data["observation"])
        except ValueError as exc:
            raise BundleError(f"deploy.toml: [observation]: {exc}") from None
        tables = {name: _table(cls_, data[name], name) for name, cls_ in _TABLES.items() if name in data}
        config = cls(observation=layout, **tables)
        _check(config)
        return config

    @classmethod
    def from_toml(cls, text: str) -> "DeployConfig":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise BundleError(f"deploy.toml: malformed TOML: {exc}") from None
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        """Plain lists/scalars for a TOML writer; `from_dict(to_dict())` round-trips."""
        out: dict[str, Any] = {"format": self.format, "observation": self.observation.to_dict()}
        for name in _TABLES:
            table = getattr(self, name)
            if isinstance(table, DesignTable):
                out[name] = table.written()
            elif table is not None:
                out[name] = {f.name: _plain(getattr(table, f.name)) for f in dataclasses.fields(table)}
        return out

    def to_toml(self) -> str:
        """deploy.toml text (compact inline arrays); `from_toml(to_toml())` round-trips."""
        data = self.to_dict()
        lines = ["# Dogger policy bundle settings; schema in docs/robot.md",
                 f"format = {_toml_value(data.pop('format'))}"]
        for name, table in data.items():
            lines += ["", f"[{name}]"] + [f"{k} = {_toml_value(v)}" for k, v in table.items()]
        return "\n".join(lines) + "\n"

    # ----- views the runtime uses ------------------------------------------------------------
    @property
    def ranges(self) -> cg.Ranges:
        return cg.Ranges(position=self.can.position_range)

    @property
    def command_bounds(self) -> CommandBounds:
        c = self.commands
        return CommandBounds(vx=tuple(c.vx), vy=tuple(c.vy), yaw=tuple(c.yaw))  # type: ignore[arg-type]

    @property
    def power_model(self) -> PowerModel:
        e = self.energy
        return PowerModel(e.resistance_ohm, e.torque_constant, e.velocity_constant, e.system_power_w)


def _toml_value(v: Any) -> str:
    """A TOML literal for the kinds deploy.toml uses (JSON strings are valid TOML basic strings)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to deploy.toml")


def _plain(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_plain(x) for x in v]
    return v


def _check(c: DeployConfig) -> None:
    """Cross-field checks (ranges, bounds, ids)."""
    def bad(msg: str) -> None:
        raise BundleError(f"deploy.toml: {msg}")

    _check_design(c.design, bad)
    layout = layout_for(len(c.design.vector))
    if c.observation != layout:
        bad(f"[observation] {c.observation.to_dict()} differs from this runtime's layout for a design of "
            f"{len(c.design.vector)} numbers {layout.to_dict()}")
    a = c.action
    for i in range(N):
        if not a.lower[i] < a.upper[i]:
            bad(f"action.lower[{i}] = {a.lower[i]} must be below action.upper[{i}] = {a.upper[i]}")
        if not a.lower[i] <= a.standing_pose[i] <= a.upper[i]:
            bad(f"action.standing_pose[{i}] = {a.standing_pose[i]} outside [{a.lower[i]}, {a.upper[i]}]")
        if a.scale[i] < 0:
            bad(f"action.scale[{i}] must be >= 0")
    r = c.ranges
    k = c.control
    if not 1.0 <= k.rate_hz <= 1000.0:
        bad(f"control.rate_hz = {k.rate_hz} outside 1..1000")
    for name, values, top in (("kp", k.kp, r.kp_max), ("kd", k.kd, r.kd_max)):
        for i, v in enumerate(values):
            if not 0 <= v <= top:
                bad(f"control.{name}[{i}] = {v:g} ({ACTUATOR_NAMES[i]}) outside 0..{top:g}, the range the motor "
                    f"protocol carries")
    if not 0 < k.damping_kd <= r.kd_max:
        bad(f"control.damping_kd = {k.damping_kd} must lie in (0, {r.kd_max}]")
    if not 0 < k.torque_limit <= r.torque:
        bad(f"control.torque_limit = {k.torque_limit} must lie in (0, {r.torque}]")
    if k.stand_up_s < 0:
        bad("control.stand_up_s must be >= 0")
    ids = c.can.motor_ids
    for leg, row in enumerate(ids):
        if len(set(row)) != len(row) or any(not 0 <= m <= cg.MAX_MOTOR_ID for m in row):
            bad(f"can.motor_ids[{leg}] = {list(row)}: ids must be distinct and in 0..{cg.MAX_MOTOR_ID}")
    if len(set(c.can.channels)) != len(c.can.channels):
        bad(f"can.channels {list(c.can.channels)} repeat a channel")
    if not 0 <= c.can.host_id <= 0xFF or c.can.host_id == cg.UID_REPLY_DEST:
        bad(f"can.host_id = {c.can.host_id} must be 0..255 and not 0xFE")
    if any(s not in (-1.0, 1.0) for s in c.can.motor_sign):
        bad("can.motor_sign values must be 1 or -1")
    positive = {"can.reply_timeout_s": c.can.reply_timeout_s, "commands.timeout_s": c.commands.timeout_s,
                "safety.imu_timeout_s": c.safety.imu_timeout_s, "telemetry.rate_hz": c.telemetry.rate_hz,
                "telemetry.batch_s": c.telemetry.batch_s, "spring.c_s": c.spring.c_s}
    if not 0.0 <= c.safety.max_missed_fraction < 1.0:
        bad(f"safety.max_missed_fraction = {c.safety.max_missed_fraction} must lie in [0, 1)")
    sf = c.safety
    positive.update({"safety.max_tilt_deg": sf.max_tilt_deg, "safety.max_tilt_rate_dps": sf.max_tilt_rate_dps,
                     "safety.fall_tilt_deg": sf.fall_tilt_deg,
                     "safety.max_current_a": sf.max_current_a, "safety.max_power_w": sf.max_power_w,
                     "safety.max_tracking_error_rad": sf.max_tracking_error_rad,
                     "safety.max_temperature_c": sf.max_temperature_c})
    for name, value in positive.items():
        if value <= 0:
            bad(f"{name} = {value} must be positive")
    non_negative = {"safety.joint_range_margin_rad": sf.joint_range_margin_rad,
                    "safety.power_over_s": sf.power_over_s, "safety.tracking_error_s": sf.tracking_error_s,
                    "safety.damping_s": sf.damping_s, "can.motor_timeout_s": c.can.motor_timeout_s}
    for name, value in non_negative.items():
        if value < 0:
            bad(f"{name} = {value} must be >= 0")
    if sf.max_tilt_deg > 180:
        bad(f"safety.max_tilt_deg = {sf.max_tilt_deg} must be at most 180")
    if c.can.timeout_unit_s <= 0:
        bad(f"can.timeout_unit_s = {c.can.timeout_unit_s} must be positive")
    if c.can.motor_timeout_s > 0:
        periods = 2.0 / k.rate_hz
        counts = c.can.motor_timeout_counts
        if c.can.motor_timeout_s < periods - 1e-12:
            bad(f"can.motor_timeout_s = {c.can.motor_timeout_s:g} must be 0 (off) or at least two control "
                f"periods ({periods:g} s): a motor would stop between the runtime's frames")
        if not 1 <= counts <= 100_000:
            bad(f"can.motor_timeout_s = {c.can.motor_timeout_s:g} is {counts} counts of can.timeout_unit_s = "
                f"{c.can.timeout_unit_s:g} s; CAN_TIMEOUT takes 1..100000")
    t = c.trained
    if t is not None:
        for low, high in (("kp_low", "kp_high"), ("kd_low", "kd_high"), ("action_lower", "action_upper")):
            lo, hi = getattr(t, low), getattr(t, high)
            for i in range(N):
                if not lo[i] <= hi[i]:
                    bad(f"trained.{low}[{i}] = {lo[i]:g} must not exceed trained.{high}[{i}] = {hi[i]:g}")
    try:
        c.command_bounds
    except ValueError as exc:
        bad(f"[commands]: {exc}")
    core = c.design.core
    if core[3] < 0 or core[4] < 0:
        bad(f"design.{'quantities' if c.design.over_space else 'vector'}: ø and o must be >= 0")


def _check_design(d: DesignTable, bad: Any) -> None:
    """The [design] table: 5 numbers alone (the thesis's), or a vector over a named space with its box."""
    n = len(d.vector)
    extra = {"space": d.space, "parameters": d.parameters, "low": d.low, "high": d.high,
             "observation": d.observation, "quantities": d.quantities}
    if not d.over_space:
        given = sorted(k for k, v in extra.items() if v)
        if given:
            bad(f"design: {', '.join(given)} given without design.parameters (the space's parameter names)")
        if n != 5:
            bad(f"design.vector must have 5 values [λ1, λ2, λ3, ø, o] (or name its space's parameters in "
                f"design.parameters), got {n}")
        return
    if n < 1:
        bad("design.vector must have at least one value")
    if not d.space:
        bad("design.space must name the design space")
    if len(d.parameters) != n or len(set(d.parameters)) != n or not all(d.parameters):
        bad(f"design.parameters must be {n} distinct names (one per design.vector value), got {list(d.parameters)}")
    for key in ("low", "high"):
        if len(getattr(d, key)) != n:
            bad(f"design.{key} must have {n} values (one per design.vector value), got {len(getattr(d, key))}")
    if d.observation not in DESIGN_OBSERVATIONS:
        bad(f"design.observation = {d.observation!r}; allowed: {', '.join(DESIGN_OBSERVATIONS)}")
    if len(d.quantities) != 5:
        bad(f"design.quantities must have 5 values [λ1, λ2, λ3, ø, o], got {len(d.quantities)}")
    for i, (v, lo, hi) in enumerate(zip(d.vector, d.low, d.high)):
        if not lo < hi:
            bad(f"design.low[{i}] = {lo:g} must be below design.high[{i}] = {hi:g} ({d.parameters[i]})")
        if not lo <= v <= hi:
            bad(f"design.vector[{i}] = {v:g} ({d.parameters[i]}) outside the box [{lo:g}, {hi:g}]")
