"""The study file: one `[study]` table (plus optional `[ppo]`/`[env]` training overrides), strict.

    [study]
    name = "smoke"
    preset = "smoke"                  # smoke | quick | paper (codesign/ppo/presets)
    policy = "train"                  # "train" | "packaged" | the path of a trained run folder
    seed = 0
    tasks = ["task1"]                 # built-in names or task .toml paths
    trials = 4                        # COMPLETE selection trials per task
    batch = 4                         # designs per selection round (one MJX compile per task)
    startup_trials = 4                # random designs before TPE models (Tab. IX: 100)
    episode_steps = 50                # optional: every task's episode shortened/lengthened to this
    train_steps = 512                 # optional, policy = "train" only: total PPO env steps
    designs_to_compare = ["d1n", "d2n"]   # optional; the first is the baseline of every change

    [ppo]                             # optional, policy = "train" only: keys of the PPO preset
    eval_every = 0
    [env]                             # optional, policy = "train" only: keys of codesign.env.EnvConfig
    design_bank_size = 64

Everything is checked by `parse_study` before any stage runs: unknown keys, wrong types, a budget
that cannot be met (`trials < startup_trials`, `batch > trials`, values < 1), tasks that do not load
or do not fit `episode_steps`, designs out of range, a policy folder without a checkpoint, training
overrides the trainer refuses. Every refusal names the file, the key and the reason (`StudyError`).

Relative paths (tasks, policy) are relative to the study file's folder.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import re
import tempfile
import tomllib
from pathlib import Path
from typing import Any

PRESETS = ("smoke", "quick", "paper")
POLICY_TRAIN = "train"
POLICY_PACKAGED = "packaged"
DEFAULT_COMPARE = ("d1n", "d2n")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")

KEYS: dict[str, str] = {  # key -> what it must be (used in refusals and docs)
    "name": "a name of letters, digits, '_', '.', '-' (at most 64, starting with a letter or digit)",
    "preset": "one of " + ", ".join(PRESETS),
    "policy": '"train", "packaged" or the path of a trained run folder (or checkpoint file)',
    "seed": "an integer >= 0",
    "tasks": "a non-empty list of task names (task1, task2) or task .toml paths",
    "trials": "an integer >= 1",
    "batch": "an integer >= 1",
    "startup_trials": "an integer >= 1",
    "episode_steps": "an integer >= 1 (optional)",
    "train_steps": "an integer >= 1 (optional; only with policy = \"train\")",
    "designs_to_compare": "a non-empty list of designs of the policy's design space (d1n, d2n, d1star, d2star, "
                          "\"λ1,λ2,λ3,ø,o\" or name=value pairs)",
}
REQUIRED = ("name", "preset", "policy", "seed", "tasks", "trials", "batch", "startup_trials")
TABLES = ("study", "ppo", "env")


class StudyError(ValueError):
    """A study file, folder or policy that cannot be used; the message names the key and the reason."""


@dataclasses.dataclass(frozen=True)
class StudySpec:
    """A validated study (see the module docstring for the keys).

    Attributes:
      tasks: the task references as given, made absolute where they are paths.
      task_names: the loaded tasks' names (unique; they name the study's sub-folders).
      policy: "train", "packaged" or an absolute path.
      designs_to_compare: (label, values over the policy's design space) pairs (thesis: [λ1, λ2, λ3, ø, o]);
        labels are unique.
      ppo, env: the training override tables (empty unless given).
      source: the file it was read from (not part of the spec's identity).
    """

    name: str
    preset: str
    policy: str
    seed: int
    tasks: tuple[str, ...]
    task_names: tuple[str, ...]
    trials: int
    batch: int
    startup_trials: int
    episode_steps: int | None = None
    train_steps: int | None = None
    designs_to_compare: tuple[tuple[str, tuple[float, ...]], ...] = ()
    ppo: dict = dataclasses.field(default_factory=dict, hash=False)
    env: dict = dataclasses.field(default_factory=dict, hash=False)
    task_digests: tuple[str, ...] = ()
    evaluation_digests: tuple[str, ...] = ()
    source: str = dataclasses.field(default="<study>", compare=False)

    @property
    def trains(self) -> bool:
        return self.policy == POLICY_TRAIN

    @property
    def baseline(self) -> str:
        return self.designs_to_compare[0][0]

    def identity(self) -> dict[str, Any]:
        """Everything that changes a study's results, as JSON-safe data (what the hash covers)."""
        return {
            "name": self.name, "preset": self.preset, "policy": self.policy, "seed": self.seed,
            "tasks": list(self.task_names), "task_digests": list(self.task_digests),
            "evaluation_digests": list(self.evaluation_digests),
            "trials": self.trials, "batch": self.batch, "startup_trials": self.startup_trials,
            "episode_steps": self.episode_steps, "train_steps": self.train_steps,
            "designs_to_compare": [[label, list(v)] for label, v in self.designs_to_compare],
            "ppo": self.ppo, "env": self.env,
        }

    def digest(self) -> str:
        return hashlib.sha256(json.dumps(self.identity(), sort_keys=True).encode()).hexdigest()

    def load_tasks(self) -> list:
        """The tasks, with `episode_steps` applied."""
        return [_load_task(ref, self.episode_steps, self.seed, self.source)[0] for ref in self.tasks]

    def load_evaluation_tasks(self) -> list:
        """Per task, the task its designs are evaluated on after selection (its `evaluation`, or
        itself), with `episode_steps` applied."""
        return [_evaluation_task(t, self.episode_steps, self.seed, self.source) for t in self.load_tasks()]

    def training_overrides(self) -> dict[str, Any] | None:
        return {"num_timesteps": self.train_steps} if self.train_steps is not None else None

    def training_tables(self) -> dict[str, dict]:
        return {k: v for k, v in (("ppo", self.ppo), ("env", self.env)) if v}

    def to_toml(self, task_refs: list[str] | None = None) -> str:
        """The study as a TOML file (absolute paths), e.g. the copy kept in the study folder."""
        import tomli_w

        study: dict[str, Any] = {
            "name": self.name, "preset": self.preset, "policy": self.policy, "seed": self.seed,
            "tasks": list(task_refs if task_refs is not None else self.tasks), "trials": self.trials,
            "batch": self.batch, "startup_trials": self.startup_trials,
        }
        if self.episode_steps is not None:
            study["episode_steps"] = self.episode_steps
        if self.train_steps is not None:
            study["train_steps"] = self.train_steps
        study["designs_to_compare"] = [_design_text(label, v) for label, v in self.designs_to_compare]
        return tomli_w.dumps({"study": study, **self.training_tables()})


def _design_text(label: str, vector: tuple[float, ...]) -> str:
    from geometry.design import NAMED

    if label in NAMED:
        return label
    return ",".join(f"{x:.17g}" for x in vector)


class _Checker:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, reason: str) -> StudyError:
        return StudyError(f"{self.source}: study.{key}: {reason}")

    def integer(self, data: dict, key: str, low: int = 1) -> int:
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"must be {KEYS[key]}, got {v!r} ({type(v).__name__})")
        if v < low:
            raise self.fail(key, f"= {v} is out of range; allowed: {KEYS[key]}")
        return v

    def text(self, data: dict, key: str) -> str:
        v = data[key]
        if not isinstance(v, str) or not v.strip():
            raise self.fail(key, f"must be {KEYS[key]}, got {v!r}")
        return v.strip()

    def strings(self, data: dict, key: str) -> list[str]:
        v = data[key]
        if not isinstance(v, list) or not v or not all(isinstance(x, str) and x.strip() for x in v):
            raise self.fail(key, f"must be {KEYS[key]}, got {v!r}")
        return [x.strip() for x in v]


def _resolve(ref: str, base: Path) -> str:
    path = Path(ref).expanduser()
    return str(path if path.is_absolute() else (base / path).resolve())


def _task_ref(ref: str, base: Path) -> str:
    from codesign.task import BUILTIN_TASKS

    looks_like_path = ref.endswith(".toml") or "/" in ref or (base / ref).exists()
    return _resolve(ref, base) if ref not in BUILTIN_TASKS and looks_like_path else ref


def _load_task(ref: str, episode_steps: int | None, seed: int, source: str):
    """(task with episode_steps applied, original task); StudyError when it does not load or fit."""
    from codesign.task import TaskError, load_task

    try:
        task = load_task(ref)
    except TaskError as exc:
        raise StudyError(f"{source}: study.tasks: {ref}: {exc}") from None
    if episode_steps is None or episode_steps == task.episode_steps:
        return task, task
    if task.random_commands is not None and task.random_commands.count > episode_steps:
        raise StudyError(
            f"{source}: study.episode_steps: = {episode_steps} is shorter than the "
            f"{task.random_commands.count} random commands of task {task.name!r}; "
            f"allowed: >= {task.random_commands.count}")
    shortened = dataclasses.replace(task, episode_steps=episode_steps)
    commands = shortened.commands(seed)
    if commands.shape != (episode_steps, 3):
        raise StudyError(
            f"{source}: study.episode_steps: = {episode_steps} is longer than the command segments of "
            f"task {task.name!r} ({len(commands)} steps, commands.repeat = false); "
            f"allowed: <= {len(commands)}")
    return shortened, task


def _evaluation_task(task, episode_steps: int | None, seed: int, source: str):
    """The task that evaluates `task`'s designs (named by its `evaluation`), named after `task` so that
    the study's files stay per task; `task` itself when it names none."""
    if task.evaluation is None:
        return task
    evaluation, _ = _load_task(task.evaluation, episode_steps, seed, source)
    return evaluation


def _check_policy(policy: str, chk: _Checker) -> str:
    if policy == POLICY_TRAIN:
        return policy
    if policy == POLICY_PACKAGED:
        packaged_policy_dir(chk.source)  # refuses while the package ships none
        return policy
    from codesign.evaluation import checkpoint_file

    path = Path(policy)
    if not path.exists():
        raise chk.fail("policy", f"{path} does not exist; allowed: {KEYS['policy']}")
    try:
        checkpoint_file(path)
    except FileNotFoundError as exc:
        raise chk.fail("policy", str(exc)) from None
    return str(path)


def packaged_policy_dir(source: str = "<study>") -> Path:
    """The universal policy shipped inside the package (codesign/policies/universal/)."""
    import importlib.resources

    folder = Path(str(importlib.resources.files("codesign").joinpath("policies", "universal")))
    if not folder.is_dir():
        raise StudyError(
            f'{source}: study.policy: = "packaged", but this package ships no trained universal policy '
            f"yet ({folder} does not exist); use policy = \"train\" to train one in the study, or the "
            "path of a trained run folder (dogger train --out DIR)")
    return folder


def _check_training(spec_tables: dict[str, dict], preset: str, overrides: dict | None, chk: _Checker) -> None:
    """Let the trainer refuse bad [ppo]/[env] keys now, not after the study started."""
    import tomli_w

    from codesign.ppo.config import ConfigError
    from codesign.training import resolve

    try:
        with tempfile.TemporaryDirectory() as tmp:
            cfg = None
            if spec_tables:
                cfg = Path(tmp) / "overrides.toml"
                cfg.write_bytes(tomli_w.dumps(spec_tables).encode())
            resolve(preset, cfg, overrides)
    except (ConfigError, ValueError) as exc:
        raise StudyError(
            f"{chk.source}: training overrides ([ppo], [env], study.train_steps): {exc}") from None


def parse_study(text: str, *, source: str = "<study>", base: Path | None = None) -> StudySpec:
    """Validate a study file's text (see the module docstring); paths are relative to `base`."""
    chk = _Checker(source)
    base = Path(base) if base is not None else Path.cwd()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{source}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - set(TABLES))
    if unknown:
        raise StudyError(
            f"{source}: unknown table or key(s) {', '.join(unknown)}; allowed: [study], [ppo], [env]")
    study = data.get("study")
    if not isinstance(study, dict):
        raise StudyError(f"{source}: missing [study] table")
    unknown = sorted(set(study) - set(KEYS))
    if unknown:
        raise chk.fail(unknown[0], f"unknown key; allowed keys: {', '.join(KEYS)}")
    missing = [k for k in REQUIRED if k not in study]
    if missing:
        raise chk.fail(missing[0], f"missing required key ({KEYS[missing[0]]})")
    for table in ("ppo", "env"):
        if table in data and not isinstance(data[table], dict):
            raise StudyError(f"{source}: [{table}] must be a table")

    name = chk.text(study, "name")
    if not _NAME_RE.match(name):
        raise chk.fail("name", f"= {name!r} is not allowed; must be {KEYS['name']}")
    preset = chk.text(study, "preset")
    if preset not in PRESETS:
        raise chk.fail("preset", f"= {preset!r} is unknown; allowed: {', '.join(PRESETS)}")
    seed = chk.integer(study, "seed", 0)
    trials = chk.integer(study, "trials")
    batch = chk.integer(study, "batch")
    startup = chk.integer(study, "startup_trials")
    if trials < startup:
        raise chk.fail("trials", f"= {trials} is below startup_trials = {startup}: TPE would never "
                                 "start modelling; allowed: trials >= startup_trials")
    if batch > trials:
        raise chk.fail("batch", f"= {batch} is larger than trials = {trials}: no round could be filled; "
                                "allowed: batch <= trials")
    episode_steps = chk.integer(study, "episode_steps") if "episode_steps" in study else None
    train_steps = chk.integer(study, "train_steps") if "train_steps" in study else None

    policy_text = chk.text(study, "policy")
    policy = policy_text if policy_text in (POLICY_TRAIN, POLICY_PACKAGED) else _resolve(policy_text, base)
    policy = _check_policy(policy, chk)
    tables = {k: data[k] for k in ("ppo", "env") if k in data}
    if policy != POLICY_TRAIN:
        given = ["study.train_steps"] * (train_steps is not None) + [f"[{k}]" for k in tables]
        if given:
            raise StudyError(f"{source}: {given[0]}: only applies when study.policy = \"train\" "
                             f"(policy is {policy_text!r})")
    else:
        _check_training(tables, preset, {"num_timesteps": train_steps} if train_steps else None, chk)

    refs = [_task_ref(r, base) for r in chk.strings(study, "tasks")]
    tasks = [_load_task(r, episode_steps, seed, source) for r in refs]
    names = [t.name for t, _ in tasks]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise chk.fail("tasks", f"task name {dupes[0]!r} appears twice; every task needs its own name")
    for n in names:
        if not _NAME_RE.match(n):
            raise chk.fail("tasks", f"task name {n!r} cannot name a folder; must be {KEYS['name']}")

    compare = _designs(chk.strings(study, "designs_to_compare") if "designs_to_compare" in study
                       else list(DEFAULT_COMPARE), chk, _study_space(policy, tables, chk))
    return StudySpec(
        name=name, preset=preset, policy=policy, seed=seed, tasks=tuple(refs), task_names=tuple(names),
        trials=trials, batch=batch, startup_trials=startup, episode_steps=episode_steps,
        train_steps=train_steps, designs_to_compare=compare, ppo=dict(tables.get("ppo", {})),
        env=dict(tables.get("env", {})), task_digests=tuple(t.digest() for t, _ in tasks),
        evaluation_digests=tuple(_evaluation_task(t, episode_steps, seed, source).digest() for t, _ in tasks),
        source=source)


def _study_space(policy: str, tables: dict[str, dict], chk: _Checker):
    """The design space the study's policy is (or will be) trained on: a trained policy's [env]
    design_space (the thesis's by default), or the given policy's recorded one."""
    from geometry.errors import GeometryError

    try:
        if policy == POLICY_TRAIN:
            from codesign.env.config import EnvConfig

            return EnvConfig.from_dict(tables.get("env")).space  # _check_training has checked the table
        from codesign.bundle import policy_space

        return policy_space(packaged_policy_dir(chk.source) if policy == POLICY_PACKAGED else Path(policy))
    except (GeometryError, ValueError) as exc:
        raise chk.fail("policy", f"its design space: {exc}") from None


def _designs(texts: list[str], chk: _Checker, space=None) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """(label, values over `space`) of each design (names, vectors, name=value pairs or files of it)."""
    from geometry.design import Design, DesignError

    out: list[tuple[str, tuple[float, ...]]] = []
    for text in texts:
        try:
            d = Design.parse(text, space)
            if space is not None and d.space != space:
                raise DesignError(f"it is of design space {d.space.name}, the study's policy is trained on "
                                  f"design space {space.name} ({space.file})")
        except DesignError as exc:
            raise chk.fail("designs_to_compare", f"{text!r}: {exc}") from None
        label = d.label()
        if label in [lab for lab, _ in out]:
            raise chk.fail("designs_to_compare", f"{text!r} is listed twice (as {label})")
        out.append((label, tuple(float(x) for x in d.space_vector())))
    return tuple(out)


def load_study(path: str | Path) -> StudySpec:
    """Read and validate a study file; relative paths in it are relative to its folder."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise StudyError(f"cannot read study file {p}: {exc.strerror or exc}") from None
    return parse_study(text, source=str(p), base=p.resolve().parent)
