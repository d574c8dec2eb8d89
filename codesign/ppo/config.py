"""PPO hyper-parameters: frozen dataclasses, TOML presets, validation before any compilation.

A preset file holds a ``[ppo]`` table (``PPOConfig`` fields) with a ``[ppo.network]`` sub-table
(``NetworkConfig`` fields). Other top-level tables (the env's ``[env]``...) are not read here; the
whole parsed file is kept in ``Preset.raw`` for whoever owns them.

Batch semantics (brax's): one training iteration collects
``batch_size * num_minibatches`` trajectory segments of ``unroll_length`` steps, i.e.
``steps_per_iteration = batch_size * num_minibatches * unroll_length`` env steps. They come from
``unrolls_per_iteration = batch_size * num_minibatches / num_envs`` consecutive unrolls of every env
(so that product must be a multiple of ``num_envs``). Each of ``num_updates_per_batch`` epochs
shuffles the iteration's transitions and splits them into ``num_minibatches`` minibatches of
``batch_size * unroll_length`` transitions. Tab. VI (8192 envs, batch 256, 32 minibatches, unroll 20)
gives one unroll of all envs, 163,840 env steps and 128 gradient steps per iteration, and 916
iterations for 150M steps.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

PRESET_DIR = Path(__file__).parent / "presets"
ACTIVATIONS = ("silu", "tanh", "relu", "elu")


class ConfigError(ValueError):
    """A configuration value is out of range or inconsistent; the message names key, value and range."""


def _refuse(key: str, value: Any, allowed: str) -> ConfigError:
    return ConfigError(f"{key} = {value!r} is not allowed: {allowed}")


def _check_int(key: str, value: Any, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _refuse(key, value, f"must be an integer >= {minimum}")
    if value < minimum:
        raise _refuse(key, value, f"must be >= {minimum}")


def _check_float(key: str, value: Any, low: float, high: float, *, low_open: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _refuse(key, value, "must be a finite number")
    below = value <= low if low_open else value < low
    if below or value > high:
        bracket = "(" if low_open else "["
        raise _refuse(key, value, f"must be in {bracket}{low}, {high}]")


def _check_bool(key: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise _refuse(key, value, "must be true or false")


@dataclass(frozen=True)
class NetworkConfig:
    """Actor and critic MLPs (Tab. VI: four hidden layers of 128; the text says five).

    Attributes:
        policy_hidden_sizes: hidden layer widths of the actor.
        value_hidden_sizes: hidden layer widths of the critic.
        activation: one of ``ACTIVATIONS``; the bundle exporter expects "silu".
        min_std: added to softplus(raw scale) of the tanh-Gaussian policy.
    """

    policy_hidden_sizes: tuple[int, ...] = (128, 128, 128, 128)
    value_hidden_sizes: tuple[int, ...] = (128, 128, 128, 128)
    activation: str = "silu"
    min_std: float = 1e-3

    def __post_init__(self) -> None:
        for key in ("policy_hidden_sizes", "value_hidden_sizes"):
            sizes = getattr(self, key)
            if isinstance(sizes, list):
                object.__setattr__(self, key, tuple(sizes))
                sizes = getattr(self, key)
            if not isinstance(sizes, tuple) or not sizes:
                raise _refuse(f"network.{key}", sizes, "must be a non-empty list of integers >= 1")
            for width in sizes:
                _check_int(f"network.{key}", width, 1)
        if self.activation not in ACTIVATIONS:
            raise _refuse("network.activation", self.activation, f"one of {', '.join(ACTIVATIONS)}")
        _check_float("network.min_std", self.min_std, 0.0, 10.0, low_open=True)


@dataclass(frozen=True)
class PPOConfig:
    """Every PPO hyper-parameter; defaults are Tab. VI (brax's defaults where the table is silent)."""

    num_timesteps: int = 150_000_000
    num_envs: int = 8192
    episode_length: int = 1000
    unroll_length: int = 20
    batch_size: int = 256
    num_minibatches: int = 32
    num_updates_per_batch: int = 4
    discounting: float = 0.97
    gae_lambda: float = 0.95
    learning_rate: float = 3e-4
    adam_eps: float = 1e-8
    entropy_cost: float = 1e-2
    value_loss_coef: float = 0.5
    clipping_epsilon: float = 0.3
    reward_scaling: float = 1.0
    max_grad_norm: float = 1.0
    normalize_observations: bool = True
    normalize_advantage: bool = True
    seed: int = 0
    num_devices: int = 0
    log_every: int = 1
    checkpoint_every: int = 100
    keep_checkpoints: int = 3
    checkpoint_env_state: bool = True
    eval_every: int = 0
    num_eval_envs: int = 128
    eval_episode_length: int = 0
    progress_bar: bool = True
    tensorboard: bool = True
    network: NetworkConfig = field(default_factory=NetworkConfig)

    def __post_init__(self) -> None:
        if isinstance(self.network, Mapping):
            object.__setattr__(self, "network", network_from_dict(self.network))
        if not isinstance(self.network, NetworkConfig):
            raise _refuse("network", self.network, "must be a NetworkConfig or a table")
        for key, minimum in _INT_MINIMUM.items():
            _check_int(key, getattr(self, key), minimum)
        for key, (low, high, low_open) in _FLOAT_RANGE.items():
            _check_float(key, getattr(self, key), low, high, low_open=low_open)
        for key in ("normalize_observations", "normalize_advantage", "checkpoint_env_state",
                    "progress_bar", "tensorboard"):
            _check_bool(key, getattr(self, key))
        segments = self.batch_size * self.num_minibatches
        if segments % self.num_envs:
            raise _refuse(
                "batch_size * num_minibatches", segments,
                f"must be a multiple of num_envs = {self.num_envs} (each iteration unrolls every env "
                "batch_size * num_minibatches / num_envs times)",
            )

    @property
    def unrolls_per_iteration(self) -> int:
        """Consecutive unrolls of every env per iteration."""
        return self.batch_size * self.num_minibatches // self.num_envs

    @property
    def steps_per_iteration(self) -> int:
        """Env steps collected per training iteration."""
        return self.batch_size * self.num_minibatches * self.unroll_length

    @property
    def num_iterations(self) -> int:
        """Training iterations: ``ceil(num_timesteps / steps_per_iteration)``."""
        return max(1, -(-self.num_timesteps // self.steps_per_iteration))

    def check_devices(self, num_devices: int) -> None:
        """Refuse a layout the given device count cannot shard evenly.

        Raises:
            ConfigError: ``num_envs`` or the minibatch is not divisible by the device count.
        """
        if self.num_envs % num_devices:
            raise _refuse("num_envs", self.num_envs, f"must be divisible by the {num_devices} devices used")
        minibatch = self.batch_size * self.unroll_length
        if minibatch % num_devices:
            raise _refuse("batch_size * unroll_length", minibatch,
                          f"must be divisible by the {num_devices} devices used")

    def replace(self, **changes: Any) -> "PPOConfig":
        """A copy with ``changes`` applied and validated."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict (lists, no tuples) suitable for TOML, msgpack and JSON."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "network"}
        net = dataclasses.asdict(self.network)
        out["network"] = {k: list(v) if isinstance(v, tuple) else v for k, v in net.items()}
        return out


_INT_MINIMUM = {
    "num_timesteps": 1, "num_envs": 1, "episode_length": 1, "unroll_length": 1, "batch_size": 1,
    "num_minibatches": 1, "num_updates_per_batch": 1, "seed": 0, "num_devices": 0, "log_every": 1,
    "checkpoint_every": 0, "keep_checkpoints": 1, "eval_every": 0, "num_eval_envs": 1,
    "eval_episode_length": 0,
}
_FLOAT_RANGE = {  # key: (low, high, low is excluded)
    "discounting": (0.0, 1.0, False), "gae_lambda": (0.0, 1.0, False),
    "learning_rate": (0.0, 1.0, True), "adam_eps": (0.0, 1.0, True), "entropy_cost": (0.0, 10.0, False),
    "value_loss_coef": (0.0, 100.0, False), "clipping_epsilon": (0.0, 1.0, True),
    "reward_scaling": (0.0, 1e6, True), "max_grad_norm": (0.0, 1e6, False),
}


def _unknown_keys(table: Mapping[str, Any], known: set[str], where: str) -> None:
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) {', '.join(unknown)} in {where}; valid keys: {', '.join(sorted(known))}")


def network_from_dict(table: Mapping[str, Any]) -> NetworkConfig:
    """Build a ``NetworkConfig`` from a table, refusing unknown keys."""
    known = {f.name for f in fields(NetworkConfig)}
    _unknown_keys(table, known, "[ppo.network]")
    return NetworkConfig(**dict(table))


def config_from_dict(table: Mapping[str, Any]) -> PPOConfig:
    """Build a ``PPOConfig`` from a ``[ppo]`` table (with optional ``network`` sub-table)."""
    known = {f.name for f in fields(PPOConfig)}
    _unknown_keys(table, known, "[ppo]")
    values = dict(table)
    if "network" in values:
        values["network"] = network_from_dict(values["network"])
    return PPOConfig(**values)


@dataclass(frozen=True)
class Preset:
    """A loaded preset: the validated PPO config and the whole parsed TOML."""

    ppo: PPOConfig
    raw: dict[str, Any]
    path: Path


def preset_names() -> list[str]:
    """Names of the presets shipped in ``codesign/ppo/presets``."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.toml"))


def load_preset(name_or_path: str | os.PathLike[str], **overrides: Any) -> Preset:
    """Load a preset by name (``smoke``, ``quick``, ``paper``) or from a TOML path.

    Args:
        name_or_path: a shipped preset name or a path to a TOML file with a ``[ppo]`` table.
        **overrides: ``PPOConfig`` fields replacing the file's values.

    Returns:
        The validated config and the raw parsed file (its ``[env]`` table etc. untouched).

    Raises:
        ConfigError: unknown preset, missing ``[ppo]`` table, unknown keys or bad values.
        OSError: the file cannot be read.
    """
    text = str(name_or_path)
    path = Path(text) if (text.endswith(".toml") or os.sep in text) else PRESET_DIR / f"{text}.toml"
    if not path.exists() and path.parent == PRESET_DIR:
        raise ConfigError(f"unknown preset {text!r}; shipped presets: {', '.join(preset_names())}")
    with open(path, "rb") as handle:
        try:
            raw = tomllib.load(handle)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    if "ppo" not in raw or not isinstance(raw["ppo"], dict):
        raise ConfigError(f"{path}: no [ppo] table")
    table = {**raw["ppo"], **overrides}
    return Preset(ppo=config_from_dict(table), raw=raw, path=path)
