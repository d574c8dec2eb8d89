"""Run in a subprocess with XLA_FLAGS=--xla_force_host_platform_device_count=2 (set before jax loads):
one task-2 episode of the same designs on one device and split over two; prints JSON."""

from __future__ import annotations

import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

from codesign import rollout
from codesign.selection.mjx_evaluator import MjxEvaluator
from codesign.study.spec import packaged_policy_dir
from codesign.task import load_task

steps = int(sys.argv[1])
task = load_task("task2")
designs = np.array([[1.0, 1.0, 1.0, 28.0, 0.0], [0.86, 1.02, 1.28, 33.0, 6.0],
                    [1.3, 0.7, 1.3, 38.0, 2.0], [0.75, 1.2, 0.9, 30.0, 4.0]])
evaluator = MjxEvaluator(packaged_policy_dir(), task)
env, rows = evaluator._env_for(designs)
commands = jnp.asarray(task.commands(0)[:steps], jnp.float32)
out = {}
for devices in (1, 2):
    fn = rollout._episode_fn(env, evaluator.policy, devices)
    res = jax.device_get(fn(rows, commands, jax.random.PRNGKey(0), rollout.policy_args(evaluator.policy)))
    out[devices] = {k: np.asarray(res[k]).tolist() for k in ("xy", "power", "done")}
print(json.dumps({"local_devices": jax.local_device_count(), "devices_for": [rollout._devices_for(b) for b in (4, 3, 20)],
                  "one": out[1], "two": out[2]}))
