"""Trainer overhead benchmark (not a test): PPO at Tab. VI settings on a near-free env.

The env costs almost nothing (obs of 540 numbers, 12 actions, random termination ~1/1000), so the
steps/s measured is the ceiling the trainer itself allows: rollout sampling, auto-reset, GAE, the 128
gradient steps of an iteration. Usage: ``python tests/ppo/ppo_bench.py [iterations] [num_envs]``.
"""

from __future__ import annotations

import json
import sys
import time

import jax
import jax.numpy as jnp

from codesign.ppo import load_preset
from codesign.ppo.env_api import State
from codesign.ppo.logger import RunLogger
from codesign.ppo.trainer import _loop, _setup, _start_state


class NullEnv:
    """540-dim observation, 12 actions, reward -|a - target|^2, terminates with probability 1e-3."""

    observation_size = 540
    action_size = 12

    def reset(self, rng: jax.Array) -> State:
        k1, k2 = jax.random.split(rng)
        target = jax.random.uniform(k1, (12,), minval=-0.5, maxval=0.5)
        info = {"target": target, "key": k2}
        zero = jnp.zeros(())
        obs = jnp.tile(target, 45)
        return State(obs=obs, reward=zero, done=zero, metrics={"err": zero}, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        key, sub = jax.random.split(state.info["key"])
        err = jnp.sum(jnp.square(action - state.info["target"]))
        obs = jnp.roll(state.obs, 12).at[:12].set(action)
        done = (jax.random.uniform(sub) < 1e-3).astype(jnp.float32)
        info = {**state.info, "key": key}
        return state.replace(obs=obs, reward=-err, done=done, metrics={"err": err}, info=info)


def main() -> None:
    iterations = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    overrides = {"num_envs": int(sys.argv[2])} if len(sys.argv) > 2 else {}
    cfg = load_preset("paper", progress_bar=False, tensorboard=False, eval_every=0, **overrides).ppo
    if "num_envs" in overrides:
        cfg = cfg.replace(batch_size=cfg.num_envs // cfg.num_minibatches)
    cfg = cfg.replace(num_timesteps=iterations * cfg.steps_per_iteration)
    tic = time.perf_counter()
    run = _setup(NullEnv(), cfg, None, None, None)
    state, history = _start_state(run, resume=False)
    jax.block_until_ready(state)
    init_s = time.perf_counter() - tic
    quiet = RunLogger(None, total_steps=1, start_steps=0, tensorboard=False, progress_bar=False)
    tic = time.perf_counter()
    state, metrics, _ = _loop(run, state, history, quiet, None)
    loop_s = time.perf_counter() - tic
    sps = [h["perf/steps_per_s"] for h in history[2:]]
    print(json.dumps({
        "device": str(jax.devices()[0]), "jax": jax.__version__, "num_envs": cfg.num_envs,
        "steps_per_iteration": cfg.steps_per_iteration, "iterations": iterations, "init_s": round(init_s, 2),
        "loop_s_incl_compile": round(loop_s, 2), "median_steps_per_s": sorted(sps)[len(sps) // 2] if sps else None,
        "final_return": metrics.get("episode/return"), "err_first": history[0]["reward/err"],
        "err_last": history[-1]["reward/err"],
    }))


if __name__ == "__main__":
    main()
