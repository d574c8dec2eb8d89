"""Run in a subprocess with XLA_FLAGS=--xla_force_host_platform_device_count=2 (set before jax loads).

Trains ``tiny_config(num_devices=2)`` (one minibatch per epoch, where the 2-device update is
mathematically the 1-device one) with train()'s own helpers, keeping the sharded device state, and
writes DUMP (npz of parameter leaves and normaliser) and prints one JSON line: how the state is laid
out and the largest difference between the two devices' copies of params and Adam state.
Usage: python ppo_multidevice_check.py DUMP.npz
"""

from __future__ import annotations

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

import jax  # noqa: E402

from codesign.ppo.logger import RunLogger  # noqa: E402
from codesign.ppo.trainer import _loop, _setup, _start_state  # noqa: E402
from conftest import tiny_config  # noqa: E402
from ppo_toy_envs import Fast  # noqa: E402


def _device_copies_spread(tree) -> float:
    spread = 0.0
    for leaf in jax.tree_util.tree_leaves(tree):
        copies = [np.asarray(shard.data) for shard in leaf.addressable_shards]
        spread = max(spread, max(float(np.max(np.abs(c - copies[0]))) for c in copies))
    return spread


def main() -> None:
    run = _setup(Fast(), tiny_config(num_devices=2), None, None, None)
    state, history = _start_state(run, resume=False)
    quiet = RunLogger(None, total_steps=1, start_steps=0, tensorboard=False, progress_bar=False)
    state, metrics, _ = _loop(run, state, history, quiet, None)
    leaves = jax.tree_util.tree_leaves(state.params)
    np.savez(sys.argv[1], *[np.asarray(x) for x in leaves], normalizer_mean=np.asarray(state.normalizer.mean),
             normalizer_var=np.asarray(state.normalizer.var))
    env_leaf = jax.tree_util.tree_leaves(state.env_state)[0]
    print(json.dumps({
        "devices": len(jax.devices()),
        "iterations": int(state.iteration),
        "history": history,
        "spread_params": _device_copies_spread(state.params),
        "spread_opt_state": _device_copies_spread(state.opt_state),
        "param_shards": len(leaves[0].addressable_shards),
        "env_sharding": str(env_leaf.sharding.spec),
        "env_shard_rows": [int(s.data.shape[0]) for s in env_leaf.addressable_shards],
    }))


if __name__ == "__main__":
    main()
