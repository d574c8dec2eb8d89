"""The universal policy shipped in the package: intact, small, and it walks (on the CPU here)."""

from __future__ import annotations

import hashlib
import re

import pytest

from codesign.study.spec import packaged_policy_dir


def test_packaged_policy_is_intact_and_small():
    folder = packaged_policy_dir()
    ckpts = list((folder / "checkpoints").glob("checkpoint_*.ckpt"))
    assert len(ckpts) == 1 and (folder / "config.toml").is_file()
    total = sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    assert total < 5 * 2**20
    readme = (folder / "README.md").read_text()
    assert re.search(r"sha256 `([0-9a-f]{64})`", readme).group(1) == hashlib.sha256(ckpts[0].read_bytes()).hexdigest()
    assert "dogger train --preset paper --config codesign/policies/universal/config.toml" in readme  # reproduces it
    assert re.search(r"env steps: ([\d,]+)", readme).group(1) == "150,077,440"  # Tab. VI's 150M, whole iterations


DESIGNS = ("d1n", "d2star")


def _walk(monkeypatch=None, solver=None) -> list[dict]:
    """10 s at 0.5 m/s on d1n and d2star; `solver` = (iterations, line searches) replaces the model's."""
    pytest.importorskip("jax")
    from codesign.evaluation import evaluate_policy
    from geometry import Design
    from mjcf_builder import build, fields

    if solver:
        monkeypatch.setattr(build, "SOLVER_ITERATIONS", solver[0])
        monkeypatch.setattr(build, "LS_ITERATIONS", solver[1])
    fields.nominal_model.cache_clear()
    try:
        return evaluate_policy(packaged_policy_dir(), [Design.named(n) for n in DESIGNS], speed=0.5, seconds=10.0)
    finally:
        if solver:
            monkeypatch.undo()
        fields.nominal_model.cache_clear()


@pytest.fixture(scope="module")
def walked() -> list[dict]:
    return _walk()


def test_packaged_policy_walks_the_nominal_and_a_thesis_design(walked):
    for r in walked:
        assert not r["fell"], r["label"]
        assert r["tracking_error"] < 0.1 and abs(r["vx_mean"] - 0.5) < 0.05, r
        assert 40.0 < r["cot"] < 150.0  # J/m at 6.5 kg and 0.5 m/s: 16.2 W of P_system alone is 32 J/m
        # the loops hold while it walks (measured 0.44 mm on d1n, 0.81 mm on d2star), and the gap is measured
        assert 0.01 < r["loop_gap_mm"] < 1.0, r["loop_gap_mm"]


def test_the_solver_settings_are_converged_for_a_walking_policy(walked, monkeypatch):
    """The model's 2 Newton iterations give the same walk as 8: CoT within 2 %, speed within 0.01 m/s.

    Measured while choosing them (8 designs, 20 s): 2 iterations are within 0.5 % of 8 in CoT; one
    iteration, which would make the MJX step ~1.4× faster, changes CoT by +10 to +24 % (docs/model.md).
    """
    for ours, ref in zip(walked, _walk(monkeypatch, solver=(8, 8))):
        assert abs(ours["cot"] / ref["cot"] - 1) < 0.02, (ours["cot"], ref["cot"])
        assert abs(ours["vx_mean"] - ref["vx_mean"]) < 0.01, (ours["vx_mean"], ref["vx_mean"])
