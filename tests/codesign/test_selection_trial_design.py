"""select/TASK.json: every trial records the design vector it evaluated (it was null: the vector sits in
the trial's "eval" record), on an analytic selection (no JAX)."""

import json
from types import SimpleNamespace

import numpy as np
import optuna

from codesign.selection import make_evaluator
from codesign.selection.space import snapped_vector
from codesign.study.selecting import select_task, trial_design
from codesign.task import load_task
from geometry.space import default_space

TASK = load_task("task1")


def _ctx(trials=12, batch=4):
    evaluator = make_evaluator("analytic:bowl:0.4", TASK)
    spec = SimpleNamespace(seed=3, trials=trials, batch=batch, startup_trials=4)
    return SimpleNamespace(spec=spec, say=lambda _: None, hook=lambda *a, **k: None,
                           evaluator=lambda task, **k: evaluator, policy_tag=lambda: "analytic:bowl:0.4",
                           time_left=lambda: None, design_space=default_space)


def test_every_trial_of_task_json_records_its_design(tmp_path):
    summary = select_task(_ctx(), TASK, tmp_path)
    written = json.loads((tmp_path / f"{TASK.name}.json").read_text())
    assert written["trials"] == summary["trials"] and len(written["trials"]) == 12
    for t in written["trials"]:
        assert t["state"] == "COMPLETE"
        design = np.array(t["design"])
        assert design.shape == (5,)  # [λ1, λ2, λ3, ø, o]
        # the params snapped onto the space (ø below 2.5 mm: no spring; from 2.5 mm at least 5 mm)
        assert np.array_equal(design, snapped_vector(t["params"], default_space()))
        assert design[3] == 0.0 or design[3] >= 5.0
        assert t["cot"] is not None and t["cot"] > 0
    best = min(written["trials"], key=lambda t: t["value"])
    assert best["number"] == written["best_trial"] and best["design"] == written["best_design"]


def test_a_trial_never_told_has_its_params_snapped_and_one_without_params_none():
    space = default_space()
    params = {"thigh_scale": 1.1, "shank_scale": 0.9, "foot_scale": 1.0, "wheel_diameter_mm": 2.0,
              "spring_offset_mm": 4.0}
    failed = SimpleNamespace(user_attrs={"failed": "error"}, params=params, state=optuna.trial.TrialState.FAIL)
    assert trial_design(failed, space) == [1.1, 0.9, 1.0, 0.0, 4.0]  # ø 2 mm snaps to 0 (no spring)
    told = SimpleNamespace(user_attrs={"eval": {"design": [1, 1, 1, 5, 0]}}, params=params)
    assert trial_design(told, space) == [1.0, 1.0, 1.0, 5.0, 0.0]
    assert trial_design(SimpleNamespace(user_attrs={}, params={"thigh_scale": 1.0}), space) is None
