"""Train the universal policy on the quadruped env: presets, config files, the run folder.

A run folder holds `config.toml` (the merged [ppo] and [env] tables that reproduce it), the
trainer's checkpoints and TensorBoard logs. Everything is validated before anything compiles.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from codesign.env.config import EnvConfig
from codesign.ppo.config import ConfigError, config_from_dict, load_preset

ENV_PRESETS: dict[str, dict[str, Any]] = {  # the env tables the PPO presets do not carry
    "smoke": {"design_bank_size": 64},
    "quick": {"design_bank_size": 1024},
    "paper": {"design_bank_size": 16384},
}


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def resolve(preset: str, config_file: Path | None = None, overrides: dict[str, Any] | None = None,
            env_overrides: dict[str, Any] | None = None):
    """(PPOConfig, EnvConfig, merged raw dict) for a preset plus an optional TOML of overrides
    (`overrides` for [ppo] keys, `env_overrides` for [env] keys such as `backend`)."""
    p = load_preset(preset)
    raw = _merge({"env": ENV_PRESETS.get(preset, {})}, p.raw)
    if config_file is not None:
        try:
            extra = tomllib.loads(Path(config_file).read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{config_file}: not valid TOML: {exc}") from None
        unknown = sorted(set(extra) - {"ppo", "env"})
        if unknown:
            raise ConfigError(f"{config_file}: unknown table(s) {', '.join(unknown)}; allowed: [ppo], [env]")
        raw = _merge(raw, extra)
    if overrides:
        raw = _merge(raw, {"ppo": overrides})
    if env_overrides:
        raw = _merge(raw, {"env": env_overrides})
    return config_from_dict(raw["ppo"]), EnvConfig.from_dict(raw.get("env")), raw


def write_config(out: Path, raw: dict) -> None:
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / "config.toml.tmp"
    tmp.write_bytes(tomli_w.dumps(raw).encode())
    tmp.replace(out / "config.toml")


def run(preset: str, out: Path, *, config_file: Path | None = None, resume: bool = False,
        overrides: dict[str, Any] | None = None, progress_fn=None, stop_after_s: float | None = None,
        env_overrides: dict[str, Any] | None = None):
    from codesign.env import backend as backend_lib
    from codesign.env.quadruped import QuadrupedEnv
    from codesign.ppo.checkpoint import list_checkpoints
    from codesign.ppo.parallel import resolve_num_devices
    from codesign.ppo.trainer import train

    ppo, env_cfg, raw = resolve(preset, config_file, overrides, env_overrides)
    out = Path(out)
    if resume:
        saved = out / "config.toml"
        if not saved.exists():
            raise ConfigError(f"{out}: nothing to resume (no config.toml); start without --resume")
        ppo, env_cfg, raw = resolve(preset, saved, None, env_overrides) if config_file is None else (ppo, env_cfg, raw)
    elif any(d.is_dir() and list_checkpoints(d) for d in (out, out / "checkpoints")):
        raise ConfigError(f"{out} already holds a run; pass --resume to continue it or choose another --out")
    backend_lib.require(env_cfg.backend)
    # the run's design space, pinned by its sha256: a resume (or a bundle) of another space is refused
    raw.setdefault("env", {})
    raw["env"]["design_space"] = env_cfg.design_space
    raw["env"]["design_space_sha256"] = env_cfg.space.sha256
    if env_cfg.backend == "warp" and resolve_num_devices(ppo.num_devices) != 1:
        raise ConfigError("the warp backend trains on one device (its contact pool is shared by all envs of "
                          "a call); set [ppo] num_devices = 1")
    write_config(out, raw)
    # under "warp" the envs of the training step and of the evaluation share one contact pool size
    env = QuadrupedEnv(env_cfg, seed=ppo.seed, worlds=max(ppo.num_envs, ppo.num_eval_envs))
    return train(env, ppo, out_dir=out, resume=resume, progress_fn=progress_fn, stop_after_s=stop_after_s)
