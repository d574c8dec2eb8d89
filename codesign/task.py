"""Tasks for design selection, as data (thesis Sec. III-B2, IV-A, IV-B).

A task is a TOML file (the built-in ones live in `codesign/tasks/`): episode length, payload,
friction, the velocity-command schedule, disturbances and the CoT penalty of a design that fails.
`Task.commands(seed)` turns the schedule into one command per control step, the same for every
design evaluated under that seed (common random numbers).

The schedule is either explicit segments or commands drawn from the seed:

    [[commands.segments]]            # or
    duration_s = 15.0                # [commands.random_commands]
    vx = 0.5                         # count = 16
    vy = 0.0                         # seed_offset = 0
    yaw = 0.0                        # bounds = { vx = [-0.6, 0.6], vy = [-0.8, 0.6], yaw = [-1, 1] }

Every command must lie within the bounds the policy was trained on (thesis Tab. VII). A malformed
file is refused with a `TaskError` naming the file, the line and the field.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.resources
import json
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from robot.measure import DEFAULT_ENERGY

# The policy's training command bounds (Tab. VII): vx, vy in m/s, yaw rate in rad/s.
COMMAND_BOUNDS: dict[str, tuple[float, float]] = {"vx": (-0.6, 0.6), "vy": (-0.8, 0.6), "yaw": (-1.0, 1.0)}
COMMAND_FIELDS = ("vx", "vy", "yaw")
BUILTIN_TASKS = ("task1", "task2", "task2_eval")
_RANGES: dict[str, tuple[float, float]] = {
    "control_dt": (1e-4, 0.1),
    "payload_kg": (0.0, 5.0),
    "friction": (0.05, 5.0),
    "penalty": (1e-9, 1e9),
    "kick_velocity_mps": (0.0, 2.0),
}


class TaskError(ValueError):
    """A task that cannot be loaded: unreadable, malformed TOML, or a field out of its schema."""

    def __init__(self, message: str, *, source: str = "", line: int | None = None, field: str = "") -> None:
        where = source + (f": line {line}" if line else "")
        super().__init__(f"{where}: {field + ': ' if field else ''}{message}" if where else message)
        self.source, self.line, self.field = source, line, field


@dataclasses.dataclass(frozen=True)
class Segment:
    """One constant command held for `duration_s` (vx, vy in m/s; yaw rate in rad/s)."""

    duration_s: float
    vx: float
    vy: float
    yaw: float


@dataclasses.dataclass(frozen=True)
class RandomCommands:
    """`count` commands drawn uniformly within `bounds`, each held for an equal share of the episode."""

    count: int
    seed_offset: int
    bounds: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]


@dataclasses.dataclass(frozen=True)
class Disturbances:
    """Pushes and noise during evaluation (the same as in training, Sec. III-C2).

    Attributes:
      kick_velocity_mps: size of the random horizontal velocity kick given to the torso, m/s.
      push_interval_steps: a kick every this many control steps.
      observation_noise: add the training observation noise (0.065) to all but the design.
      spring_offset_noise: add the spring-offset noise re-drawn every 100 steps.
      in_evaluation: apply them in `dogger evaluate` and `dogger robot sim` too. Selection always
        applies them (Sec. III-C2); the default evaluates as the hardware was tested, unpushed, so
        that the evaluation is comparable with Tab. XIII/XV and `robot sim` runs the same task.
    """

    kick_velocity_mps: float = 0.12
    push_interval_steps: int = 10
    observation_noise: bool = True
    spring_offset_noise: bool = True
    in_evaluation: bool = False


@dataclasses.dataclass(frozen=True)
class Measure:
    """How an episode becomes Δs and E (robot.measure; docs/selection.md "Distance and energy").

    Attributes:
      distance: "floor" (the route walked: the torso's track smoothed over 0.5 s) or "path" (raw
        path length, sway included).
      energy: "sampled" (Eq. 8: the power once per control step, the thesis's) or "integral" (Eq. 4
        over every physics step).
    """

    distance: str = "floor"
    energy: str = DEFAULT_ENERGY


@dataclasses.dataclass(frozen=True)
class Task:
    """A design-selection task. Build it with `load_task`; every field is validated there.

    Attributes:
      name, description: identification.
      episode_steps: control steps per evaluation episode.
      control_dt: control step, s (the policy runs at 50 Hz: 0.02).
      payload_kg: mass added to the torso, kg.
      friction: factor on the floor's nominal friction.
      penalty: CoT (J/m) given to a design that falls or turns NaN.
      segments, repeat: an explicit schedule, played once or repeated; or None.
      random_commands: a schedule drawn from the seed; or None.
      disturbances: pushes and noise.
      measure: the distance and energy definitions.
      evaluation: the task that evaluates this task's designs after selection (a built-in name or a
        path), or None to evaluate on this task itself. The thesis selects for task 2 on a 300 s
        random-command episode and evaluates on a 2-minute sequence of 16 chosen commands.
      source: the file the task came from.
    """

    name: str
    description: str
    episode_steps: int
    control_dt: float
    payload_kg: float
    friction: float
    penalty: float
    segments: tuple[Segment, ...] | None
    repeat: bool
    random_commands: RandomCommands | None
    disturbances: Disturbances
    evaluation: str | None = None
    measure: Measure = Measure()
    source: str = ""

    @property
    def duration_s(self) -> float:
        return self.episode_steps * self.control_dt

    def commands(self, seed: int) -> np.ndarray:
        """The command (vx, vy, yaw) of every control step, shape (episode_steps, 3).

        Args:
          seed: the evaluation seed (an integer >= 0); only random schedules depend on it.
        """
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise TaskError(f"seed = {seed!r} is out of range; allowed: an integer >= 0")
        if self.random_commands is not None:
            return _random_schedule(self.random_commands, self.episode_steps, int(seed))
        return _segment_schedule(self.segments or (), self.repeat, self.episode_steps, self.control_dt)

    def to_dict(self) -> dict[str, Any]:
        data = dataclasses.asdict(self)
        data.pop("source")
        return data

    def digest(self) -> str:
        """A short hash of everything that changes an evaluation (not the description or file)."""
        data = self.to_dict()
        data.pop("description")
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def _steps_of(duration_s: float, dt: float) -> int:
    return int(round(duration_s / dt))


def _segment_schedule(segments: tuple[Segment, ...], repeat: bool, steps: int, dt: float) -> np.ndarray:
    blocks = [np.tile([s.vx, s.vy, s.yaw], (_steps_of(s.duration_s, dt), 1)) for s in segments]
    one_pass = np.concatenate(blocks, axis=0)
    reps = math.ceil(steps / len(one_pass)) if repeat else 1
    return np.tile(one_pass, (reps, 1))[:steps].astype(np.float64)


def _random_schedule(spec: RandomCommands, steps: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(np.random.SeedSequence([seed, spec.seed_offset]))
    low = np.array([b[0] for b in spec.bounds])
    high = np.array([b[1] for b in spec.bounds])
    values = rng.uniform(low, high, size=(spec.count, 3))
    edges = np.linspace(0, steps, spec.count + 1).round().astype(int)
    return np.repeat(values, np.diff(edges), axis=0).astype(np.float64)


# ----- loading ---------------------------------------------------------------------------------


def load_task(name_or_path: str | Path) -> Task:
    """A built-in task by name ("task1", "task2", "task2_eval") or a task TOML file by path.

    Raises:
      TaskError: unknown name, unreadable file, malformed TOML or a schema violation.
    """
    text_name = str(name_or_path).strip()
    if text_name in BUILTIN_TASKS:
        resource = importlib.resources.files("codesign").joinpath("tasks", f"{text_name}.toml")
        return parse_task(resource.read_text(), source=f"codesign/tasks/{text_name}.toml")
    path = Path(text_name)
    if not text_name.endswith(".toml") and not path.exists():
        raise TaskError(
            f"unknown task {text_name!r}; built-in tasks: {', '.join(BUILTIN_TASKS)}, "
            "or give the path of a .toml task file"
        )
    try:
        text = path.read_text()
    except OSError as exc:
        raise TaskError(f"cannot read task file {path}: {exc.strerror or exc}") from None
    return parse_task(text, source=str(path))


def parse_task(text: str, *, source: str = "<task>") -> Task:
    """Parse and validate the text of a task file (see the module docstring for the schema)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TaskError(f"malformed TOML: {exc}", source=source) from None
    return _Schema(text, source).task(data)


_KEY_RE = re.compile(r'^\s*([A-Za-z0-9_\-."]+)\s*=')
_HEADER_RE = re.compile(r'^\s*(\[\[?)\s*([A-Za-z0-9_\-." ]+?)\s*\]\]?\s*(#.*)?$')


def _line_index(text: str) -> dict[tuple, int]:
    """Best-effort map from key paths (tables, array-of-table indices, keys) to 1-based lines."""
    index: dict[tuple, int] = {}
    counts: dict[tuple, int] = {}
    section: tuple = ()
    for no, line in enumerate(text.splitlines(), start=1):
        header = _HEADER_RE.match(line)
        if header:
            parts = tuple(p.strip().strip('"') for p in header.group(2).split("."))
            if header.group(1) == "[[":
                counts[parts] = counts.get(parts, -1) + 1
                index.setdefault(parts, no)
                section = parts + (counts[parts],)
            else:
                section = parts
            index.setdefault(section, no)
            continue
        key = _KEY_RE.match(line)
        if key:
            parts = tuple(p.strip().strip('"') for p in key.group(1).split("."))
            index.setdefault(section + parts, no)
    return index


class _Schema:
    """Validates parsed TOML into a `Task`, naming file, line and field in every refusal."""

    def __init__(self, text: str, source: str) -> None:
        self.source = source
        self.lines = _line_index(text)

    def fail(self, path: tuple, message: str) -> TaskError:
        line = None
        for cut in range(len(path), 0, -1):
            if path[:cut] in self.lines:
                line = self.lines[path[:cut]]
                break
        name = "".join(f"[{p}]" if isinstance(p, int) else ("." if i else "") + p for i, p in enumerate(path))
        return TaskError(message, source=self.source, line=line, field=name)

    def table(self, data: Any, path: tuple, allowed: tuple[str, ...], required: tuple[str, ...] = ()) -> dict:
        if not isinstance(data, dict):
            raise self.fail(path, f"must be a table, got {type(data).__name__}")
        for key in data:
            if key not in allowed:
                raise self.fail(path + (key,), f"unknown key; allowed keys here: {', '.join(allowed)}")
        for key in required:
            if key not in data:
                where = ".".join(map(str, path)) or "the top level"
                raise self.fail(path + (key,), f"missing required key in {where}")
        return data

    def number(self, value: Any, path: tuple, low: float, high: float) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(path, f"must be a number, got {value!r} ({type(value).__name__})")
        x = float(value)
        if not math.isfinite(x) or not low <= x <= high:
            raise self.fail(path, f"= {x:g} is out of range; allowed: {low:g} to {high:g}")
        return x

    def integer(self, value: Any, path: tuple, low: int, high: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(path, f"must be an integer, got {value!r} ({type(value).__name__})")
        if value < low or (high is not None and value > high):
            allowed = f"{low} to {high}" if high is not None else f">= {low}"
            raise self.fail(path, f"= {value} is out of range; allowed: {allowed}")
        return value

    def flag(self, value: Any, path: tuple) -> bool:
        if not isinstance(value, bool):
            raise self.fail(path, f"must be true or false, got {value!r}")
        return value

    def text(self, value: Any, path: tuple, *, nonempty: bool) -> str:
        if not isinstance(value, str) or (nonempty and not value.strip()):
            raise self.fail(path, f"must be a{' non-empty' if nonempty else ''} string, got {value!r}")
        return value

    def task(self, data: dict) -> Task:
        top = (
            "name",
            "description",
            "episode_steps",
            "control_dt",
            "payload_kg",
            "friction",
            "penalty",
            "commands",
            "disturbances",
            "evaluation",
            "measure",
        )
        self.table(data, (), top, required=("name", "episode_steps", "control_dt", "penalty", "commands"))
        steps = self.integer(data["episode_steps"], ("episode_steps",), 1)
        dt = self.number(data["control_dt"], ("control_dt",), *_RANGES["control_dt"])
        segments, repeat, random_commands = self.commands(data["commands"], steps, dt)
        return Task(
            name=self.text(data["name"], ("name",), nonempty=True),
            description=self.text(data.get("description", ""), ("description",), nonempty=False),
            episode_steps=steps,
            control_dt=dt,
            payload_kg=self.number(data.get("payload_kg", 0.0), ("payload_kg",), *_RANGES["payload_kg"]),
            friction=self.number(data.get("friction", 1.0), ("friction",), *_RANGES["friction"]),
            penalty=self.number(data["penalty"], ("penalty",), *_RANGES["penalty"]),
            segments=segments,
            repeat=repeat,
            random_commands=random_commands,
            disturbances=self.disturbances(data.get("disturbances", {})),
            evaluation=self.evaluation(data.get("evaluation")),
            measure=self.measure(data.get("measure", {})),
            source=self.source,
        )

    def evaluation(self, value: Any) -> str | None:
        """A built-in task name or a task file (relative to this task's file), or None."""
        if value is None:
            return None
        ref = self.text(value, ("evaluation",), nonempty=True).strip()
        if ref in BUILTIN_TASKS:
            return ref
        path = Path(ref)
        if not path.is_absolute() and self.source and Path(self.source).parent != Path("codesign/tasks"):
            path = Path(self.source).parent / path
        if path.suffix != ".toml" or not path.is_file():
            raise self.fail(("evaluation",), f"= {ref!r} is neither a built-in task "
                            f"({', '.join(BUILTIN_TASKS)}) nor an existing .toml task file")
        return str(path)

    def commands(
        self, data: Any, steps: int, dt: float
    ) -> tuple[tuple[Segment, ...] | None, bool, RandomCommands | None]:
        path = ("commands",)
        self.table(data, path, ("segments", "repeat", "random_commands"))
        if ("segments" in data) == ("random_commands" in data):
            raise self.fail(path, "give exactly one of [[commands.segments]] or [commands.random_commands]")
        if "random_commands" in data:
            if "repeat" in data:
                raise self.fail(path + ("repeat",), "only applies to [[commands.segments]]")
            return None, False, self.random_commands(data["random_commands"], steps)
        repeat = self.flag(data.get("repeat", False), path + ("repeat",))
        raw = data["segments"]
        if not isinstance(raw, list) or not raw:
            raise self.fail(path + ("segments",), "must be a non-empty array of tables")
        segments = tuple(self.segment(s, path + ("segments", i), dt) for i, s in enumerate(raw))
        total = sum(_steps_of(s.duration_s, dt) for s in segments)
        if not repeat and total != steps:
            raise self.fail(
                path + ("segments",),
                f"the durations add up to {total * dt:g} s but the episode lasts {steps * dt:g} s "
                f"({steps} steps of {dt:g} s); make them equal or set commands.repeat = true",
            )
        return segments, repeat, None

    def segment(self, data: Any, path: tuple, dt: float) -> Segment:
        self.table(data, path, ("duration_s",) + COMMAND_FIELDS, required=("duration_s",) + COMMAND_FIELDS)
        duration = self.number(data["duration_s"], path + ("duration_s",), -1e7, 1e7)
        if duration <= 0.0:
            raise self.fail(path + ("duration_s",), f"= {duration:g} is out of range; allowed: > 0 s")
        if abs(duration / dt - round(duration / dt)) > 1e-6:
            raise self.fail(
                path + ("duration_s",), f"= {duration:g} s is not a multiple of control_dt {dt:g} s"
            )
        values = {f: self.number(data[f], path + (f,), *COMMAND_BOUNDS[f]) for f in COMMAND_FIELDS}
        return Segment(duration_s=duration, **values)

    def random_commands(self, data: Any, steps: int) -> RandomCommands:
        path = ("commands", "random_commands")
        self.table(data, path, ("count", "seed_offset", "bounds"), required=("count",))
        count = self.integer(data["count"], path + ("count",), 1, steps)
        offset = self.integer(data.get("seed_offset", 0), path + ("seed_offset",), 0)
        raw = self.table(data.get("bounds", {}), path + ("bounds",), COMMAND_FIELDS)
        bounds = []
        for f in COMMAND_FIELDS:
            pair = raw.get(f, list(COMMAND_BOUNDS[f]))
            where = path + ("bounds", f)
            if not isinstance(pair, list) or len(pair) != 2:
                raise self.fail(where, f"must be [low, high], got {pair!r}")
            low, high = (self.number(v, where, *COMMAND_BOUNDS[f]) for v in pair)
            if low > high:
                raise self.fail(where, f"low {low:g} is above high {high:g}")
            bounds.append((low, high))
        return RandomCommands(count=count, seed_offset=offset, bounds=tuple(bounds))  # type: ignore[arg-type]

    def measure(self, data: Any) -> Measure:
        from robot.measure import DISTANCE_MODES, ENERGY_MODES

        path = ("measure",)
        self.table(data, path, ("distance", "energy"))
        default = Measure()
        out = {}
        for key, allowed in (("distance", DISTANCE_MODES), ("energy", ENERGY_MODES)):
            value = data.get(key, getattr(default, key))
            if value not in allowed:
                raise self.fail(path + (key,), f"= {value!r} is not known; allowed: {', '.join(map(repr, allowed))}")
            out[key] = value
        return Measure(**out)

    def disturbances(self, data: Any) -> Disturbances:
        path = ("disturbances",)
        fields = ("kick_velocity_mps", "push_interval_steps", "observation_noise", "spring_offset_noise",
                  "in_evaluation")
        self.table(data, path, fields)
        default = Disturbances()
        return Disturbances(
            kick_velocity_mps=self.number(
                data.get("kick_velocity_mps", default.kick_velocity_mps),
                path + ("kick_velocity_mps",),
                *_RANGES["kick_velocity_mps"],
            ),
            push_interval_steps=self.integer(
                data.get("push_interval_steps", default.push_interval_steps),
                path + ("push_interval_steps",),
                1,
            ),
            observation_noise=self.flag(
                data.get("observation_noise", default.observation_noise), path + ("observation_noise",)
            ),
            spring_offset_noise=self.flag(
                data.get("spring_offset_noise", default.spring_offset_noise), path + ("spring_offset_noise",)
            ),
            in_evaluation=self.flag(data.get("in_evaluation", default.in_evaluation), path + ("in_evaluation",)),
        )
