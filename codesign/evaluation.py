"""`evaluate_policy`: a trained policy on named designs, forward walking, no domain randomisation."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from codesign.env.bank import build_bank
from codesign.env.config import EnvConfig
from codesign.env.quadruped import QuadrupedEnv
from codesign.rollout import run_episode
from geometry.design import Design
from robot.energy import P_SYSTEM_W


def checkpoint_file(policy: Path) -> Path:
    from codesign.ppo.checkpoint import list_checkpoints

    policy = Path(policy)
    if policy.is_file():
        return policy
    found = []
    for folder in (policy, policy / "checkpoints"):
        if folder.is_dir() and not found:
            found = list_checkpoints(folder)
    if not found:
        raise FileNotFoundError(f"{policy}: no checkpoint found (give a run folder or a checkpoint file)")
    return found[-1]


def eval_env(designs: list[Design], config: EnvConfig | None = None) -> QuadrupedEnv:
    cfg = dataclasses.replace(config or EnvConfig(), domain_randomisation=False)
    return QuadrupedEnv(cfg, bank=build_bank(cfg, designs=designs, randomise_torso=False))


def evaluate_policy(policy: Path, designs: list[Design], *, speed: float = 0.5, seconds: float = 20.0,
                    seed: int = 0, backend: str = "jax") -> list[dict]:
    from codesign.ppo.export import load_policy

    fn = load_policy(checkpoint_file(policy))
    env = eval_env(designs, EnvConfig(backend=backend))
    steps = int(round(seconds / env.dt))
    commands = np.tile([speed, 0.0, 0.0], (steps, 1))
    ep = run_episode(env, fn, commands, seed=seed)
    settle = steps // 4  # skip the first quarter: accelerating from standing
    rows = []
    for i, d in enumerate(designs):
        vx = ep.forward_velocity[i, settle:]
        distance = float(np.linalg.norm(np.diff(ep.xy[i], axis=0), axis=1).sum())
        energy = float((ep.power_mech[i].sum() + P_SYSTEM_W * steps) * ep.dt)
        rows.append({"label": d.label(), "vx_mean": float(vx.mean()), "tracking_error": float(np.abs(vx - speed).mean()),
                     "fell": bool(ep.fell[i]), "cot": energy / max(distance, 1e-9), "distance": distance,
                     "commanded": abs(speed) * steps * env.dt,
                     "energy_mech_j": float(ep.power_mech[i].sum() * ep.dt),
                     "power_mech": float(ep.power_mech[i].mean()),
                     "loop_gap_mm": float(ep.loop_gap[i] * 1e3),
                     "reward_terms": {k: float(v[i]) for k, v in ep.reward_terms.items()}})
    return rows
