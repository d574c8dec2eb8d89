"""Shared fixtures for the PPO tests: toy envs on sys.path, tiny configs, one trained run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, os.path.dirname(__file__))

from codesign.ppo import PPOConfig, train  # noqa: E402
from ppo_toy_envs import Fast  # noqa: E402

TINY_NET = {"policy_hidden_sizes": [16, 16], "value_hidden_sizes": [16, 16]}


def tiny_config(**changes) -> PPOConfig:
    """16 Fast envs, 8-step unrolls, one minibatch (so 1 and 2 devices agree): 128 env steps per iteration."""
    base = dict(
        num_timesteps=6 * 128, num_envs=16, episode_length=6, unroll_length=8, batch_size=16, num_minibatches=1,
        num_updates_per_batch=2, learning_rate=1e-3, checkpoint_every=2, keep_checkpoints=2, eval_every=0,
        num_eval_envs=4, eval_episode_length=6, progress_bar=False, tensorboard=False, network=TINY_NET,
    )
    base.update(changes)
    return PPOConfig(**base)


HERE = Path(__file__).parent
ROOT = HERE.parent.parent


@pytest.fixture(scope="session")
def fast_run(tmp_path_factory):
    """A 6-iteration run on Fast (checkpoints at 4 and 6, evaluation at 3 and 6, TensorBoard on)."""
    out = tmp_path_factory.mktemp("fast_run")
    calls = []
    result = train(Fast(), tiny_config(tensorboard=True, eval_every=3), out_dir=out,
                   progress_fn=lambda steps, metrics: calls.append((steps, dict(metrics))))
    return {"result": result, "out": Path(out), "calls": calls}


@pytest.fixture(scope="session")
def subprocess_env(tmp_path_factory):
    """Environment for test subprocesses: the repo on PYTHONPATH and a shared persistent compilation
    cache, so processes that build the same training step compile it once."""
    cache = tmp_path_factory.mktemp("jax_cache")
    return {**os.environ, "PYTHONPATH": str(ROOT), "JAX_COMPILATION_CACHE_DIR": str(cache),
            "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}


@pytest.fixture
def run_in_subprocess(subprocess_env, tmp_path):
    """``run(out_dir, config=..., resume=..., dump=...) -> CompletedProcess`` via ppo_run.py."""

    def run(out_dir, *, config=None, resume=False, dump=None):
        spec = tmp_path / f"spec_{len(list(tmp_path.glob('spec_*')))}.json"
        spec.write_text(json.dumps({"out_dir": str(out_dir), "config": config or {}, "resume": resume,
                                    "dump": None if dump is None else str(dump)}))
        return subprocess.run([sys.executable, str(HERE / "ppo_run.py"), str(spec)], env=subprocess_env,
                              capture_output=True, text=True, timeout=300)

    return run
