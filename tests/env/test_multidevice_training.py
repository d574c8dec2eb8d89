"""`dogger train` on two (CPU) devices with the real quadruped env, in a subprocess (XLA_FLAGS must be
set before jax loads). The toy-env tests in tests/ppo check the maths of the 2-device update; this one
checks that the MJX state (which has zero-size leaves) keeps its sharding from iteration to iteration."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("jax")
ROOT = Path(__file__).resolve().parents[2]


def test_train_cli_on_two_devices(tmp_path):
    cfg = tmp_path / "two.toml"
    cfg.write_text("[ppo]\nnum_devices = 2\nnum_envs = 32\nbatch_size = 16\nnum_timesteps = 768\n"
                   "checkpoint_every = 0\neval_every = 0\n")
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=2", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "codesign", "train", "--preset", "smoke", "--config", str(cfg),
                           "--out", str(tmp_path / "run")], env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert "PPO on 2 device(s): 32 envs" in " ".join(proc.stdout.split())
    assert "trained 768 env steps in 3 iterations" in proc.stdout
    assert [p.name for p in (tmp_path / "run" / "checkpoints").iterdir()] == ["checkpoint_00000003.ckpt"]
