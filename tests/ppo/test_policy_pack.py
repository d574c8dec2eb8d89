"""Packing a trained run as the package's universal policy: a valid run folder, its hash, atomic."""

from __future__ import annotations

import hashlib
import json
import shutil

import pytest

from codesign.evaluation import checkpoint_file
from codesign.policy_pack import pack
from codesign.ppo.checkpoint import load_checkpoint


@pytest.fixture
def run_dir(fast_run, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(fast_run["out"] / "checkpoints", run / "checkpoints")
    (run / "config.toml").write_text("[ppo]\nnum_envs = 16\n")
    return run


def test_packed_folder_is_a_run_folder_with_its_hash(run_dir, tmp_path):
    walk = tmp_path / "walk.json"
    walk.write_text(json.dumps({"passed": 1, "total": 2, "rows": [
        {"label": "d1n", "vx_mean": 0.49, "tracking_error": 0.03, "fell": False, "cot": 40.0},
        {"label": "d2n", "vx_mean": 0.2, "tracking_error": 0.3, "fell": True, "cot": 90.0}]}))
    dest = pack(run_dir, tmp_path / "pkg" / "universal", walk)
    ckpt = checkpoint_file(dest)
    assert ckpt.name == "checkpoint_00000006.ckpt" and load_checkpoint(ckpt).meta["iteration"] == 6
    readme = (dest / "README.md").read_text()
    assert hashlib.sha256(ckpt.read_bytes()).hexdigest() in readme
    assert "env steps: 768 (6 iterations)" in readme and "1/2 designs" in readme and "| d2n | 0.200 |" in readme
    assert (dest / "config.toml").read_text() == "[ppo]\nnum_envs = 16\n"
    assert sorted(p.name for p in (tmp_path / "pkg").iterdir()) == ["universal"]  # no temporary left


def test_pack_refuses_a_folder_without_config_and_leaves_nothing(run_dir, tmp_path):
    (run_dir / "config.toml").unlink()
    with pytest.raises(FileNotFoundError, match="no config.toml"):
        pack(run_dir, tmp_path / "pkg" / "universal")
    assert not (tmp_path / "pkg").exists() or not list((tmp_path / "pkg").iterdir())
