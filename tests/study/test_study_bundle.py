"""The study's bundle is what `dogger bundle` writes for the same policy and design (issue 18, item 1).

`tests/robot/test_sim_agreement.py` shows that a `dogger bundle` of the shipped policy walks in
`dogger robot sim` as far as the MJX evaluation says; this shows that the study's bundle stage writes
that same bundle (deploy.toml with its defaults, the ONNX policy, the design's physics), so the
study's bundle walks too when its policy does (the smoke study's 512-step policy does not).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner


def test_the_study_bundle_is_the_dogger_bundle_of_its_design(smoke_study, tmp_path):
    mujoco = pytest.importorskip("mujoco")
    from codesign.cli import app
    from robot.bundle import load_bundle

    root = smoke_study["dir"]
    study_bundle = load_bundle(root / "bundle" / "task1")
    ckpt = Path(json.loads((root / "policy" / "policy.json").read_text())["checkpoint"])
    ckpt = ckpt if ckpt.is_absolute() else root / "policy" / ckpt
    design = ",".join(repr(v) for v in study_bundle.config.design.vector)
    out = tmp_path / "b"
    r = CliRunner().invoke(app, ["bundle", "--policy", str(ckpt), "--design", design, "--out", str(out), "--no-meshes"])
    assert r.exit_code == 0, r.output
    ours = load_bundle(out)
    assert ours.config == study_bundle.config  # every deploy.toml key, stand_up_s = 2 included
    assert ours.config.control.stand_up_s == 2.0
    assert ours.policy_path.read_bytes() == study_bundle.policy_path.read_bytes()
    a, b = (mujoco.MjModel.from_xml_path(str(x.model_path)) for x in (study_bundle, ours))
    assert (a.nq, a.nbody, a.nu, a.neq) == (b.nq, b.nbody, b.nu, b.neq)
    assert a.body_mass == pytest.approx(b.body_mass) and a.key_qpos == pytest.approx(b.key_qpos)
    assert a.actuator_gainprm == pytest.approx(b.actuator_gainprm)
