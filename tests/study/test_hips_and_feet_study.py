"""The second design space end to end through the CLI, up to the selection: a policy trained on the CPU
on hips_and_feet (codesign/studies/smoke_hips_and_feet.toml: the smoke study's budget) and a TPE
selection over its 8 parameters, then the rest of the study (evaluate, export, bundle, report). One study
run (~2 minutes on 2 CPU cores; it compiles its own training
step and episode, the thesis smoke study's are of another observation size)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

STUDY = Path(__file__).resolve().parents[2] / "codesign" / "studies" / "smoke_hips_and_feet.toml"


@pytest.mark.slow
def test_a_policy_trained_on_the_second_space_selects_designs_of_it(tmp_path):
    pytest.importorskip("jax")
    pytest.importorskip("optuna")
    from typer.testing import CliRunner

    from codesign.cli import app
    from codesign.ppo.checkpoint import load_checkpoint
    from codesign.selection.space import snapped_vector
    from geometry import Design
    from geometry.space import load_space
    from mjcf_builder import names
    from mjcf_builder.build import compile_model
    from robot.observation import DEFAULT_LAYOUT

    space = load_space("hips_and_feet")
    out = tmp_path / "hf"
    r = CliRunner().invoke(app, ["study", "run", str(STUDY), "--out", str(out), "--until", "select"])
    assert r.exit_code == 0, r.output
    assert not (out / "evaluate").exists()

    # the policy records the space it was trained on, by name and sha256
    policy = json.loads((out / "policy" / "policy.json").read_text())
    assert policy["design_space"] == space.record()
    env = tomllib.loads((out / "policy" / "config.toml").read_text())["env"]
    assert (env["design_space"], env["design_space_sha256"]) == ("hips_and_feet", space.sha256)
    meta = load_checkpoint(out / "policy" / policy["checkpoint"]).meta
    assert meta["design_space"] == space.record()
    # one design entry per parameter: 3 more a step than the thesis's 36, over the 15-step history
    assert meta["observation_size"] == DEFAULT_LAYOUT.size + 3 * DEFAULT_LAYOUT.history == 585

    # every trial is a design of the space: inside its bounds (ø at 0 or in [5, 50]) and its constraint
    sel = json.loads((out / "select" / "task1.json").read_text())
    assert sel["design_space"] == space.record() and sel["n_complete"] == 4
    trials = [t for t in sel["trials"] if t["state"] == "COMPLETE"]
    assert len(trials) == 4
    for t in trials:  # TPE's draws over the sampling box, one per parameter
        assert set(t["params"]) == set(space.names)
        assert all(space[k].box_low <= x <= space[k].box_high for k, x in t["params"].items())
    vectors = np.array([snapped_vector(t["params"], space) for t in trials])  # the designs evaluated
    assert vectors.shape == (4, 8) and space.feasible(vectors).all()
    for t, v in zip(trials, vectors):
        Design.from_vector(v.tolist(), space)  # bounds, off value, constraint: raises if outside
        # scored: the penalty (the smoke policy does not walk: it falls) or a finite CoT, never infeasible
        assert t["failed"] in (False, "fell", "nan", "nonfinite_cot") and np.isfinite(t["value"]) and t["value"] <= sel["penalty"]
    assert len({tuple(v[5:]) for v in vectors}) == 4  # hip spacing and foot radius searched too

    # the best design is reported over the 8 parameters, and its model builds where it puts hips and feet
    best = Design.from_vector(sel["best_design"], space)
    assert len(sel["best_design"]) == 8 and set(sel["best_params"]) == set(space.names)
    assert sel["best_design"] in vectors.tolist()
    m = compile_model(best)
    assert m.nu == 12 and m.neq == 8
    v = best.values
    assert np.allclose(m.body(names.body("FL", "hip")).pos[:2], [v["hip_x"] / 1000, v["hip_y"] / 1000])
    assert m.geom(names.foot_geom("RR")).size[0] == pytest.approx(v["foot_radius"] / 1000)
    pytest.importorskip("cadquery")  # the export stage's print files

    # the rest of the study as a user resumes it: evaluate, export, bundle, report over the 8 parameters
    r = CliRunner().invoke(app, ["study", "resume", str(out)], env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    assert "design " + space.vector_text() in r.output and "lowest CoT None" not in r.output
    manifest = json.loads((out / "export" / "task1" / "print" / "manifest.json").read_text())
    assert manifest["design_space"] == space.record()
    assert [manifest["design"][k] for k in space.names] == sel["best_design"]
    pad = next(p for p in manifest["parts"] if p["name"] == "foot_pad")
    assert max(pad["bbox_mm"]) == pytest.approx(2 * v["foot_radius"], abs=0.1)
    from robot.bundle import load_bundle

    bundle = load_bundle(out / "bundle" / "task1")  # the robot runtime's loader
    assert list(bundle.config.design.vector) == pytest.approx(sel["best_design"])
    assert (out / "report" / "index.html").stat().st_size > 1000


def test_designs_to_compare_are_of_the_policy_s_space():
    """A study compares designs of the space its policy trains on: named designs of it, and a design of
    another space is refused naming both (parse_study, before any stage runs)."""
    from codesign.study.spec import StudyError, load_study, parse_study

    spec = load_study(STUDY)
    assert dict(spec.designs_to_compare)["d2n"] == (1.0, 1.0, 1.0, 25.0, 5.0, 185.0, 75.0, 20.0)
    text = STUDY.read_text().replace('designs_to_compare = ["d1n", "d2n"]',
                                     'designs_to_compare = ["d1n", "hip_x=210,foot_radius=16"]')
    assert dict(parse_study(text).designs_to_compare)["d[1,1,1,0,0,210,75,16]"][5:] == (210.0, 75.0, 16.0)
    thesis = STUDY.read_text().replace('design_space = "hips_and_feet"\n', "").replace(
        'designs_to_compare = ["d1n", "d2n"]', 'designs_to_compare = ["d1n", "space=hips_and_feet,hip_x=210"]')
    with pytest.raises(StudyError) as err:
        parse_study(thesis, source="s.toml")
    assert str(err.value) == ("s.toml: study.designs_to_compare: 'space=hips_and_feet,hip_x=210': it is of design "
                              "space hips_and_feet, the study's policy is trained on design space thesis "
                              "(geometry/spaces/thesis.toml)")
