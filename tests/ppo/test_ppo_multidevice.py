"""Two CPU devices (XLA_FLAGS set before jax loads, so in a subprocess): same result as one device."""

from __future__ import annotations

import json
import subprocess
import sys

import jax
import numpy as np

from conftest import HERE


def test_two_devices_match_one_and_stay_replicated(fast_run, subprocess_env, tmp_path):
    env = {**subprocess_env, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"}
    dump = tmp_path / "two.npz"
    proc = subprocess.run([sys.executable, str(HERE / "ppo_multidevice_check.py"), str(dump)], env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["devices"] == 2 and result["iterations"] == 6
    # envs split 8 + 8; parameters and Adam state replicated and bit-identical on both devices
    assert result["env_sharding"] == "P('devices',)" and result["env_shard_rows"] == [8, 8]
    assert result["param_shards"] == 2
    assert result["spread_params"] == 0.0 and result["spread_opt_state"] == 0.0
    # fast_run is the same config on one device. Per-env keys plus cross-device gradient, advantage
    # and normaliser statistics make the runs equal up to float summation order (measured ~3e-8).
    one = fast_run["result"]
    two = np.load(dump)
    leaves = jax.tree_util.tree_leaves(one.params)
    assert max(float(np.max(np.abs(np.asarray(x)))) for x in leaves) > 0.1
    for i, leaf in enumerate(leaves):
        np.testing.assert_allclose(two[f"arr_{i}"], np.asarray(leaf), rtol=0, atol=1e-5)
    np.testing.assert_allclose(two["normalizer_var"], np.asarray(one.normalizer.var), rtol=1e-5)
    for ours, theirs in zip(result["history"], one.history):
        for key in ("loss/total", "episode/return", "reward/match", "policy/approx_kl"):
            assert abs(ours[key] - theirs[key]) < 1e-5, key
