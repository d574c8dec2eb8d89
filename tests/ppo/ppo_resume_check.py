"""Resume check for any backend (used on the GPU, where donation is on): 2N iterations in one go vs
N, checkpoint, N more from a fresh state. Prints one JSON line. Usage: python ppo_resume_check.py DIR"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

import jax  # noqa: E402

from codesign.ppo import PPOConfig, load_policy, policy_arrays, train  # noqa: E402
from ppo_toy_envs import PointMass  # noqa: E402


def _config(iterations: int) -> PPOConfig:
    return PPOConfig(num_timesteps=iterations * 64 * 16, num_envs=64, episode_length=32, unroll_length=16,
                     batch_size=16, num_minibatches=4, num_updates_per_batch=4, learning_rate=3e-3, discounting=0.9,
                     checkpoint_every=2, eval_every=4, num_eval_envs=16, progress_bar=False, tensorboard=True,
                     network={"policy_hidden_sizes": [32, 32], "value_hidden_sizes": [32, 32]})


def main() -> None:
    root = sys.argv[1]
    full = train(PointMass(), _config(8), out_dir=os.path.join(root, "full"))
    train(PointMass(), _config(4), out_dir=os.path.join(root, "split"))
    resumed = train(PointMass(), _config(8), out_dir=os.path.join(root, "split"), resume=True)
    diff = max(float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
               for a, b in zip(jax.tree_util.tree_leaves(full.params), jax.tree_util.tree_leaves(resumed.params)))
    arrays = policy_arrays(resumed.checkpoint)
    obs = np.random.default_rng(0).normal(size=(8, 5)).astype(np.float32)
    act = np.asarray(load_policy(resumed.checkpoint)(obs))
    print(json.dumps({"backend": jax.default_backend(), "resume_max_abs": diff, "iterations": resumed.iterations,
                      "return_first": full.history[0]["reward/tracking"], "return_last": full.history[-1]["reward/tracking"],
                      "eval_return": full.metrics.get("eval/episode_return"), "layers": len(arrays["layers"]),
                      "action_range": [float(act.min()), float(act.max())]}))


if __name__ == "__main__":
    main()
