"""Episodes split over several local devices (codesign.rollout; two forced CPU devices here, in a
subprocess since XLA_FLAGS must be set before jax loads): each design gets its own trajectory back,
the one a single device computes, to float rounding."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from codesign.cli.cpu_devices import FLAG, split_cpu

pytest.importorskip("jax")
ROOT = Path(__file__).resolve().parents[2]
STEPS = 60


@pytest.fixture(scope="module")
def episodes():
    env = {**os.environ, "XLA_FLAGS": f"{FLAG}=2", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, str(Path(__file__).with_name("rollout_devices_check.py")), str(STEPS)],
                          env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_a_batch_is_split_only_over_devices_that_divide_it(episodes):
    assert episodes["local_devices"] == 2
    assert episodes["devices_for"] == [2, 1, 2]  # 4 designs, 3 designs (one device), 20 designs


def test_each_design_gets_its_own_trajectory_back_on_two_devices(episodes):
    one, two = ({k: np.asarray(v) for k, v in episodes[n].items()} for n in ("one", "two"))
    assert one["xy"].shape == two["xy"].shape == (STEPS, 4, 2)
    walked = np.linalg.norm(one["xy"][-1] - one["xy"][0], axis=1)
    assert (walked > 0.05).all(), walked  # the designs move, so a swapped row would show
    np.testing.assert_allclose(two["xy"], one["xy"], atol=1e-3)
    energy_one, energy_two = one["power"].sum(axis=0), two["power"].sum(axis=0)
    np.testing.assert_allclose(energy_two, energy_one, rtol=1e-3)
    assert not one["done"][-1].any() and not two["done"][-1].any()
    # rows differ from one another far more than the two runs differ: the test can tell a mix-up
    assert np.abs(np.diff(one["xy"][-1], axis=0)).max() > 100 * np.abs(two["xy"] - one["xy"]).max()


def test_split_cpu_adds_the_flag_once_and_keeps_the_users_count():
    environ = {"XLA_FLAGS": "--xla_cpu_enable_fast_math=false"}
    assert split_cpu(4, environ) == 4
    assert environ["XLA_FLAGS"] == f"--xla_cpu_enable_fast_math=false {FLAG}=4"
    assert split_cpu(2, environ) == 4 and environ["XLA_FLAGS"].count(FLAG) == 1  # already set: kept
    empty: dict[str, str] = {}
    assert split_cpu(1, empty) == 1 and empty == {}  # one device is JAX's default: nothing to add
