"""The selection stage reads the design space: TPE's distributions, snapping, the analytic objectives,
chart and report normalisation; the thesis's numbers are the old constants' bit for bit."""

from __future__ import annotations

import numpy as np
import optuna
import pytest
from optuna.distributions import FloatDistribution

from codesign.selection import BatchPlan, SamplerConfig, StudyMismatchError, analytic, make_evaluator, select
from codesign.selection import space as sel_space
from codesign.selection.charts import normalised
from codesign.study.report import at_bounds
from codesign.task import load_task
from geometry import Design
from geometry.space import default_space, parse_space

optuna.logging.set_verbosity(optuna.logging.WARNING)
TASK = load_task("task1")
# The module constants of geometry.design before design spaces existed (commit c8ce8f5), written out.
OLD_LOW = np.array([0.70] * 3 + [0.0, 0.0])
OLD_HIGH = np.array([1.30] * 3 + [50.0, 10.0])
OLD_FIELDS = ("thigh_scale", "shank_scale", "foot_scale", "wheel_diameter_mm", "spring_offset_mm")

TWO = parse_space(
    "[space]\nname = \"two\"\n"
    "[[parameters]]\nname = \"thigh_scale\"\nsymbol = \"λ1\"\nunit = \"\"\nlow = 0.8\nhigh = 1.2\nnominal = 1.0\n"
    "resolution = 0.05\ndrives = {scale = \"legs.thigh_length\"}\n"
    "[[parameters]]\nname = \"wheel_diameter_mm\"\nsymbol = \"ø\"\nunit = \"mm\"\nlow = 10.0\nhigh = 40.0\n"
    "nominal = 0.0\noff = 0.0\noff_label = \"no spring\"\nremoves = [\"spring_wheel\", \"wire_clamp\"]\n"
    "drives = {set = \"spring.wheel_diameter\"}\n"
    "[[constraints]]\nname = \"short_thigh_small_wheel\"\nexpr = {thigh_scale = 50.0, wheel_diameter_mm = 1.0}\n"
    "max = 90.0\n", file="two.toml")


def test_tpe_distributions_of_the_thesis_are_the_old_box():
    dists = sel_space.distributions()
    assert list(dists) == list(OLD_FIELDS)
    for (name, d), lo, hi in zip(dists.items(), OLD_LOW, OLD_HIGH):
        assert d == FloatDistribution(float(lo), float(hi)) and d.step is None
        assert np.float64(d.low).tobytes() == np.float64(lo).tobytes()
        assert np.float64(d.high).tobytes() == np.float64(hi).tobytes()
    assert sel_space.distributions(default_space()) == dists


def test_snapping_and_designs_of_trials_are_the_old_ones():
    rng = np.random.default_rng(11)
    for row in rng.uniform(OLD_LOW, OLD_HIGH, size=(200, 5)):
        params = dict(zip(OLD_FIELDS, row))
        old = row.copy()
        old[3] = np.where(old[3] < 2.5, 0.0, np.maximum(old[3], 5.0))
        assert sel_space.snapped_vector(params).tobytes() == old.tobytes()
        assert sel_space.design_of(params) == Design(*old.tolist())
    d = Design.named("d1star")
    assert sel_space.params_of(d) == dict(zip(OLD_FIELDS, [0.86, 1.02, 1.28, 33.0, 6.0]))


def test_analytic_and_chart_normalisation_are_the_old_ones():
    x = np.random.default_rng(2).uniform(OLD_LOW, OLD_HIGH, size=(64, 5))
    assert analytic._unit(x).tobytes() == ((x - OLD_LOW) / (OLD_HIGH - OLD_LOW)).tobytes()
    for name in ("d1n", "d2n", "d1star", "d2star"):
        v = Design.named(name).as_vector()
        assert normalised(Design.named(name)).tobytes() == ((v - OLD_LOW) / (OLD_HIGH - OLD_LOW)).tobytes()
    assert at_bounds([1.293, 0.7018, 0.9726, 23.14, 3.99]) == [("thigh_scale", "upper", 1.293, 1.3),
                                                               ("shank_scale", "lower", 0.7018, 0.7)]


def test_tpe_over_another_space_asks_its_parameters_on_its_grid_within_its_constraints():
    seen = []

    def evaluator(designs, seed):
        seen.append(designs.copy())
        return analytic.AnalyticEvaluator("bowl", TASK)(designs, seed)

    storage = optuna.storages.InMemoryStorage()
    result = select(evaluator, TASK, budget=30, storage=storage, seed=2, sampler=SamplerConfig(n_startup_trials=20),
                    plan=BatchPlan(10), study_name="two", design_space=TWO)
    study = optuna.load_study(study_name="two", storage=storage)
    assert study.user_attrs["design_space"] == TWO.record()
    assert set(sel_space.distributions(TWO)) == {"thigh_scale", "wheel_diameter_mm"}
    assert sel_space.distributions(TWO)["thigh_scale"].step == 0.05
    evaluated = np.concatenate(seen)
    assert evaluated.shape[1] == 5  # the evaluators take the five thesis quantities
    assert (evaluated[:, [1, 2, 4]] == [1.0, 1.0, 0.0]).all()  # undriven: the nominal robot
    lam, wheel = evaluated[:, 0], evaluated[:, 3]
    assert np.allclose(np.round((lam - 0.8) / 0.05), (lam - 0.8) / 0.05)
    assert np.all((wheel == 0.0) | ((wheel >= 10.0) & (wheel <= 40.0)))
    assert np.all(50.0 * lam + wheel <= 90.0 + 1e-9)  # only designs that keep the constraint are evaluated
    # TPE does not know the constraint: the designs it asks that break it score the penalty unevaluated
    trials = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    broke = [t for t in trials if 50.0 * t.user_attrs["eval"]["design"][0] + t.user_attrs["eval"]["design"][1] > 90.0]
    assert broke and len(broke) + len(evaluated) == 30  # this seed asks some of them
    assert all(t.user_attrs["failed"] == "infeasible" and t.value == TASK.penalty for t in broke)
    assert result.best_design.space == TWO and TWO.feasible(result.best_design.space_vector()[None])[0]
    with pytest.raises(StudyMismatchError, match=r"started over design space two .* not thesis"):
        select(evaluator, TASK, budget=40, storage=storage, seed=2, study_name="two")


def test_a_trial_breaking_a_constraint_is_refused_as_a_design():
    with pytest.raises(Exception, match="breaks constraint short_thigh_small_wheel"):
        sel_space.design_of({"thigh_scale": 1.2, "wheel_diameter_mm": 40.0}, TWO)
    assert sel_space.design_of({"thigh_scale": 1.0, "wheel_diameter_mm": 3.0}, TWO).values == {
        "thigh_scale": 1.0, "wheel_diameter_mm": 0.0}


def test_make_evaluator_still_takes_thesis_vectors():
    ev = make_evaluator("analytic:bowl", TASK)
    out = ev(np.array([Design.named("d1star").as_vector()]), 0)
    assert len(out) == 1 and out[0].cot == pytest.approx(analytic.analytic_cot("bowl", analytic.OPTIMA["bowl"][None], 0)[0])


def test_the_report_design_space_section_reads_the_selections_space():
    from types import SimpleNamespace

    from codesign.study.report import _section_design_space, study_space
    from geometry.errors import DesignSpaceError

    thesis_sel = {"best_design": [1.293, 1.0, 1.0, 25.0, 5.0], "design_space": default_space().record()}
    old_sel = {"best_design": [1.0, 1.0, 1.0, 0.0, 9.9]}  # a summary written before design spaces existed
    f = SimpleNamespace(selected={"task1": thesis_sel, "task2": old_sel})
    assert study_space(f) == default_space()
    section = _section_design_space(f)
    assert section["header"] == ["design", "λ1", "λ2", "λ3", "ø", "o"]
    assert section["rows"][0] == ["range", "[0.7, 1.3]", "[0.7, 1.3]", "[0.7, 1.3]", "[0, 50]", "[0, 10]"]
    assert section["space"] == default_space().record()
    assert [(n["task"], n["symbol"], n["side"]) for n in section["notes"]] == [
        ("task1", "λ1", "upper"), ("task2", "ø", "lower"), ("task2", "o", "upper")]  # ø = 0 (no spring) too
    other = {"best_design": [1.0, 0.0], "design_space": {**TWO.record(), "file": "/nowhere/two.toml"}}
    with pytest.raises(DesignSpaceError, match=r"design space two .* is not here"):
        study_space(SimpleNamespace(selected={"task1": other}))


def test_the_study_reads_its_policy_s_space_and_builds_selected_designs_over_it(tmp_path):
    import json
    from types import SimpleNamespace

    from codesign.study import runner

    ctx = SimpleNamespace(root=tmp_path)
    (tmp_path / "policy").mkdir()
    (tmp_path / "policy" / "policy.json").write_text(json.dumps({"sha256": "ab"}))  # before design spaces
    assert runner.Context.design_space(SimpleNamespace(policy_info=lambda: runner.Context.policy_info(ctx))) \
        == default_space()
    record = default_space().record()
    (tmp_path / "policy" / "policy.json").write_text(json.dumps({"sha256": "ab", "design_space": record}))
    assert runner.Context.design_space(SimpleNamespace(policy_info=lambda: runner.Context.policy_info(ctx))) \
        == default_space()
    assert runner._design([0.86, 1.02, 1.28, 33.0, 6.0]) == Design.named("d1star")
    assert runner._design([0.86, 1.02, 1.28, 33.0, 6.0], record) == Design.named("d1star")
