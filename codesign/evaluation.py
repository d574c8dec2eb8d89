"""`evaluate_policy`: a trained policy on named designs, forward walking, no domain randomisation."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from codesign.env.bank import build_bank
from codesign.env.config import EnvConfig
from codesign.rollout import episode_env, run_episode
from geometry.design import Design
from robot.energy import P_SYSTEM_W
from robot.measure import DEFAULT_ENERGY, figures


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


def evaluate_policy(policy: Path, designs: list[Design], *, speed: float = 0.5, seconds: float = 20.0,
                    seed: int = 0, backend: str = "jax") -> list[dict]:
    from codesign.bundle import check_policy_designs, training_env
    from codesign.ppo.export import load_policy

    check_policy_designs(policy, designs)  # designs of another space than the policy's: refused, one line
    trained = training_env(policy)
    fn = load_policy(checkpoint_file(policy))
    cfg = EnvConfig(backend=backend, design_space=trained.design_space,
                    design_space_sha256=trained.design_space_sha256, domain_randomisation=False)
    env, rows = episode_env(cfg, build_bank(cfg, designs=designs, randomise_torso=False))
    steps = int(round(seconds / env.dt))
    commands = np.tile([speed, 0.0, 0.0], (steps, 1))
    ep = run_episode(env, fn, commands, seed=seed, rows=rows)
    settle = steps // 4  # skip the first quarter: accelerating from standing
    rows = []
    for i, d in enumerate(designs):
        vx = ep.forward_velocity[i, settle:]
        # Δs and E as every command computes them (robot.measure; the built-in tasks' accounting)
        nan = bool(ep.nan[i])
        f = None if nan else figures(power_sampled_w=ep.power_mech[i], power_mean_w=ep.power_mech_mean[i],
                                     xy=ep.xy[i], dt=ep.dt, system_power_w=P_SYSTEM_W, energy_mode=DEFAULT_ENERGY)
        rows.append({"label": d.label(), "vx_mean": float(vx.mean()), "tracking_error": float(np.abs(vx - speed).mean()),
                     "fell": bool(ep.fell[i]) or nan, "cot": float("inf") if nan else f.cot,
                     "distance": 0.0 if nan else f.distance_m,
                     "commanded": abs(speed) * steps * env.dt,
                     "energy_mech_j": float("nan") if nan else f.energy_mech_wh * 3600.0,
                     "power_mech": float("nan") if nan else f.energy_mech_wh * 3600.0 / f.seconds,
                     "loop_gap_mm": float(ep.loop_gap[i] * 1e3),
                     "reward_terms": {k: float(v[i]) for k, v in ep.reward_terms.items()}})
    return rows
