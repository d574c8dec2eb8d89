"""Checkpoints: exact resume in a fresh process, refusal of damaged files, crash safety."""

from __future__ import annotations

import hashlib
import json
import shutil
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from codesign.ppo import CheckpointError, ConfigError, latest_checkpoint, list_checkpoints, load_checkpoint, train
from codesign.ppo import checkpoint as ckpt_lib
from codesign.ppo.export import load_policy
from conftest import HERE, tiny_config
from ppo_toy_envs import Fast, PointMass


def _comparable(entry):
    return {k: v for k, v in entry.items() if not k.startswith(("perf/", "eval/"))}


def _load_dump(dump):
    with open(str(dump) + ".json") as handle:
        return np.load(dump), json.load(handle)


def _assert_same_run(dump, reference):
    arrays, payload = _load_dump(dump)
    for i, leaf in enumerate(jax.tree_util.tree_leaves(reference.params)):
        np.testing.assert_allclose(arrays[f"arr_{i}"], np.asarray(leaf), rtol=0, atol=1e-6)
    np.testing.assert_allclose(arrays["normalizer_mean"], np.asarray(reference.normalizer.mean), atol=1e-6)
    np.testing.assert_allclose(arrays["normalizer_var"], np.asarray(reference.normalizer.var), rtol=1e-6)
    history = payload["history"]
    assert len(history) == len(reference.history)
    for ours, theirs in zip(history, reference.history):
        a, b = _comparable(ours), _comparable(theirs)
        assert a.keys() == b.keys()
        np.testing.assert_allclose([a[k] for k in sorted(a)], [b[k] for k in sorted(b)], rtol=1e-5, atol=1e-6)
    return payload


def test_resume_in_fresh_process_equals_uninterrupted_run(fast_run, run_in_subprocess, tmp_path):
    # fast_run: 6 uninterrupted iterations. Here: 3 iterations in one process, 3 more in another.
    split, first_dump = tmp_path / "split", tmp_path / "first.npz"
    proc = run_in_subprocess(split, config={"num_timesteps": 3 * 128}, dump=first_dump)
    assert proc.returncode == 0, proc.stderr[-3000:]
    first, _ = _load_dump(first_dump)
    reference = jax.tree_util.tree_leaves(fast_run["result"].params)
    assert max(float(np.max(np.abs(first[f"arr_{i}"] - x))) for i, x in enumerate(reference)) > 1e-3
    dump = tmp_path / "resumed.npz"
    proc = run_in_subprocess(split, config={"num_timesteps": 6 * 128}, resume=True, dump=dump)
    assert proc.returncode == 0, proc.stderr[-3000:]
    payload = _assert_same_run(dump, fast_run["result"])
    assert payload["progress_steps"] == [512, 640, 768]  # the second process trained iterations 4-6 only
    assert latest_checkpoint(split / "checkpoints").iteration == 6


def test_checkpoint_layout_and_keep_last(fast_run):
    paths = list_checkpoints(fast_run["out"] / "checkpoints")
    assert [p.name for p in paths] == ["checkpoint_00000004.ckpt", "checkpoint_00000006.ckpt"]
    ckpt = load_checkpoint(paths[-1])
    assert ckpt.iteration == 6 and ckpt.env_steps == 768
    assert ckpt.meta["observation_size"] == 3 and ckpt.meta["action_size"] == 1
    assert ckpt.meta["network_kind"] == "mlp" and ckpt.meta["has_env_state"] is True
    assert ckpt.ppo_config["network"]["policy_hidden_sizes"] == [16, 16]
    assert ckpt.ppo_config["num_envs"] == 16 and len(ckpt.history) == 6
    assert set(ckpt.policy["normalizer"]) == {"mean", "var", "count"}
    assert float(ckpt.policy["normalizer"]["count"]) == 6 * 128
    np.testing.assert_array_equal(ckpt.policy["params"]["params"]["hidden_0"]["kernel"],
                                  np.asarray(fast_run["result"].params.policy["params"]["hidden_0"]["kernel"]))
    # the full train state is there: Adam moments (nonzero), per-env keys, env states
    leaves = ckpt.state["leaves"]
    assert len(ckpt.state["key_impls"]) >= 3
    assert sum(float(np.abs(np.asarray(v, np.float64)).sum()) for v in leaves.values()) > 0


def _damaged_copies(source, folder):
    data = source.read_bytes()
    body = b"\x93\x01\x02" * 50
    forged = ckpt_lib.HEADER.pack(ckpt_lib.MAGIC, ckpt_lib.FORMAT_VERSION, len(body), hashlib.sha256(body).digest())
    flipped = bytearray(data)
    flipped[len(data) // 2] ^= 0x40
    variants = {
        "empty": b"", "header_cut": data[:20], "payload_cut": data[: len(data) - 100],
        "padded": data + b"\0", "flipped": bytes(flipped), "magic": b"XXXXXXXX" + data[8:],
        "version": data[:8] + (99).to_bytes(4, "little") + data[12:], "forged": forged + body,
    }
    out = {}
    for name, blob in variants.items():
        out[name] = folder / f"{name}.ckpt"
        out[name].write_bytes(blob)
    return out


@pytest.mark.parametrize(
    ("variant", "message"),
    [
        ("empty", "truncated checkpoint (0 bytes"), ("header_cut", "truncated checkpoint (20 bytes"),
        ("payload_cut", "truncated or padded checkpoint"), ("padded", "truncated or padded checkpoint"),
        ("flipped", "checkpoint corrupted (sha256"), ("magic", "not a Dogger PPO checkpoint"),
        ("version", "checkpoint format 99, this code reads 1"), ("forged", "payload does not parse"),
    ],
)
def test_damaged_checkpoint_is_refused(fast_run, tmp_path, variant, message):
    source = list_checkpoints(fast_run["out"] / "checkpoints")[-1]
    path = _damaged_copies(source, tmp_path)[variant]
    with pytest.raises(CheckpointError, match=message.replace("(", r"\(")):
        load_checkpoint(path)
    with pytest.raises(CheckpointError):
        load_policy(path)


def test_missing_file_and_stale_temp_files(tmp_path):
    with pytest.raises(CheckpointError, match="cannot read checkpoint"):
        load_checkpoint(tmp_path / "nope.ckpt")
    (tmp_path / ".checkpoint_00000009.ckpt.tmp-123").write_bytes(b"half written")
    assert list_checkpoints(tmp_path) == [] and latest_checkpoint(tmp_path) is None


def test_resume_skips_damaged_newest_and_refuses_all_damaged(fast_run, run_in_subprocess, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(fast_run["out"] / "checkpoints", run_dir / "checkpoints")
    newest = list_checkpoints(run_dir / "checkpoints")[-1]
    newest.write_bytes(newest.read_bytes()[:-10])
    dump = tmp_path / "dump.npz"
    proc = run_in_subprocess(run_dir, config={"num_timesteps": 6 * 128}, resume=True, dump=dump)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "skipping damaged checkpoint" in proc.stderr and "checkpoint_00000006.ckpt" in proc.stderr
    payload = _assert_same_run(dump, fast_run["result"])  # from checkpoint 4, the same iterations 5 and 6
    assert payload["progress_steps"] == [640, 768]
    for path in list_checkpoints(run_dir / "checkpoints"):
        path.write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="every checkpoint is damaged; refusing to start over"):
        train(Fast(), tiny_config(), out_dir=run_dir, resume=True)


def test_resume_refuses_other_config_or_env(fast_run):
    with pytest.raises(ConfigError, match=r"different config \(learning_rate: 0.001 -> 0.002\)"):
        train(Fast(), tiny_config(learning_rate=2e-3), out_dir=fast_run["out"], resume=True)
    with pytest.raises(ConfigError, match=r"observation/action sizes \(3, 1\), the env has \(5, 2\)"):
        train(PointMass(), tiny_config(), out_dir=fast_run["out"], resume=True)


def test_crash_during_write_leaves_previous_checkpoints(fast_run, tmp_path, monkeypatch):
    shutil.copytree(fast_run["out"] / "checkpoints", tmp_path / "c")
    before = {p.name: p.read_bytes() for p in list_checkpoints(tmp_path / "c")}
    ckpt = load_checkpoint(list_checkpoints(tmp_path / "c")[-1])

    def crash(src, dst):
        raise OSError("killed")

    monkeypatch.setattr(ckpt_lib.os, "replace", crash)
    # save_checkpoint reads .params and .normalizer; the TrainResult has both (state leaves stubbed)
    monkeypatch.setattr(ckpt_lib, "state_to_leaves", lambda s, include_env: {"leaves": {}, "key_impls": {}})
    with pytest.raises(OSError, match="killed"):
        ckpt_lib.save_checkpoint(tmp_path / "c", fast_run["result"], meta={**ckpt.meta, "iteration": 8},
                                 ppo_config=ckpt.ppo_config, history=ckpt.history, keep=2)
    assert {p.name: p.read_bytes() for p in list_checkpoints(tmp_path / "c")} == before
    assert latest_checkpoint(tmp_path / "c").iteration == 6


def test_killed_run_resumes_from_last_complete_checkpoint(run_in_subprocess, subprocess_env, tmp_path):
    out = tmp_path / "killed"
    config = {"num_timesteps": 10**6, "checkpoint_every": 1, "keep_checkpoints": 3, "checkpoint_env_state": False}
    spec = tmp_path / "spec.json"
    spec.write_text(json.dumps({"out_dir": str(out), "config": config, "resume": False, "dump": None}))
    proc = subprocess.Popen([sys.executable, str(HERE / "ppo_run.py"), str(spec)], env=subprocess_env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(list_checkpoints(out / "checkpoints")) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, "training subprocess ended early"
            time.sleep(0.02)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    last = latest_checkpoint(out / "checkpoints")
    assert last is not None and last.iteration >= 2 and last.meta["has_env_state"] is False
    dump = tmp_path / "dump.npz"
    done = run_in_subprocess(out, config={**config, "num_timesteps": (last.iteration + 2) * 128}, resume=True,
                             dump=dump)
    assert done.returncode == 0, done.stderr[-3000:]
    arrays, payload = _load_dump(dump)
    assert payload["iterations"] == last.iteration + 2
    assert [h["iteration"] for h in payload["history"]] == [float(i) for i in range(1, last.iteration + 3)]
    assert all(np.all(np.isfinite(arrays[k])) for k in arrays.files)
