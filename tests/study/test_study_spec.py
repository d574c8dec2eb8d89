"""Study files: every malformed spec is refused with its key and reason before anything is written."""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

from codesign.cli import app
from codesign.study import StudyError, parse_study
from codesign.study.spec import load_study

runner = CliRunner()

GOOD = {
    "name": '"t"', "preset": '"smoke"', "policy": '"train"', "seed": "0", "tasks": '["task1"]',
    "trials": "4", "batch": "4", "startup_trials": "4", "episode_steps": "50", "train_steps": "512",
}


def study_text(drop=(), extra="", **values) -> str:
    keys = {**GOOD, **values}
    lines = [f"{k} = {v}" for k, v in keys.items() if k not in drop]
    return "[study]\n" + "\n".join(lines) + "\n" + extra


def test_the_shipped_studies_are_valid():
    from codesign.study.runner import STAGE_NAMES

    root = __import__("pathlib").Path(__file__).resolve().parents[2] / "codesign" / "studies"
    specs = {p.stem: load_study(p) for p in sorted(root.glob("*.toml"))}
    assert set(specs) == {"smoke", "smoke_hips_and_feet", "quick", "paper"}
    s = specs["smoke"]
    assert (s.preset, s.trials, s.batch, s.episode_steps, s.train_steps, s.task_names) == (
        "smoke", 4, 4, 50, 512, ("task1",))
    assert s.baseline == "d1n" and [lab for lab, _ in s.designs_to_compare] == ["d1n", "d2n"]
    h = specs["smoke_hips_and_feet"]  # the smoke study's budget, trained on the second design space
    assert (h.preset, h.trials, h.batch, h.episode_steps, h.train_steps, h.task_names) == (
        s.preset, s.trials, s.batch, s.episode_steps, s.train_steps, s.task_names)
    assert h.env["design_space"] == "hips_and_feet"
    assert h.designs_to_compare == (("d1n", (1.0, 1.0, 1.0, 0.0, 0.0, 185.0, 75.0, 20.0)),
                                    ("d2n", (1.0, 1.0, 1.0, 25.0, 5.0, 185.0, 75.0, 20.0)))
    assert s.designs_to_compare == (("d1n", (1.0, 1.0, 1.0, 0.0, 0.0)), ("d2n", (1.0, 1.0, 1.0, 25.0, 5.0)))
    p = specs["paper"]
    assert (p.trials, p.batch, p.startup_trials, p.episode_steps) == (1000, 20, 100, None)
    assert len(STAGE_NAMES) == 6
    gpu = load_study(root.parents[1] / "bench" / "gpu_paper_study.toml")  # the paper study, shipped policy
    assert (gpu.policy, gpu.trials, gpu.batch, gpu.startup_trials, gpu.episode_steps, gpu.task_names) == (
        "packaged", p.trials, p.batch, p.startup_trials, None, p.task_names)


def test_digest_is_stable_and_follows_what_changes_results(tmp_path):
    a, b = parse_study(study_text()), parse_study(study_text())
    assert a.digest() == b.digest()
    assert parse_study(study_text(seed="1")).digest() != a.digest()
    assert parse_study(study_text(episode_steps="60")).digest() != a.digest()
    # the folder copy parses back to the same study
    copy = tmp_path / "study.toml"
    copy.write_text(a.to_toml())
    assert load_study(copy).digest() == a.digest()


def test_episode_steps_shortens_every_task():
    spec = parse_study(study_text(tasks='["task1", "task2"]', episode_steps="200"))
    t1, t2 = spec.load_tasks()
    assert (t1.episode_steps, t2.episode_steps) == (200, 200)
    assert t1.commands(0).shape == (200, 3) and t2.commands(0).shape == (200, 3)
    assert np.allclose(t1.commands(0)[:, 0], 0.5)  # the first 4 s of the 15 s walking segment


def test_task2_designs_are_evaluated_on_its_evaluation_task():
    spec = parse_study(study_text(tasks='["task1", "task2"]', episode_steps="200"))
    e1, e2 = spec.load_evaluation_tasks()
    assert (e1.name, e2.name) == ("task1", "task2_eval")  # task 1 evaluates on itself
    assert e2.episode_steps == 200 and e2.payload_kg == 2.0
    np.testing.assert_array_equal(e2.commands(0)[0], [0.2, 0.0, 0.0])  # the chosen sequence's first command
    full = parse_study(study_text(tasks='["task1", "task2"]', drop=("episode_steps",)))
    assert [t.episode_steps for t in full.load_evaluation_tasks()] == [6000, 6000]  # 2 minutes each
    assert [t.episode_steps for t in full.load_tasks()] == [6000, 15000]  # selection keeps 300 s


@pytest.mark.parametrize("text, message", [
    (study_text(trails="4"), "study.trails: unknown key"),
    (study_text(trials='"4"'), "study.trials: must be an integer >= 1, got '4' (str)"),
    (study_text(trials="2.5"), "study.trials: must be an integer"),
    (study_text(trials="4", startup_trials="10", batch="2"),
     "study.trials: = 4 is below startup_trials = 10"),
    (study_text(batch="0"), "study.batch: = 0 is out of range"),
    (study_text(batch="-3"), "study.batch: = -3 is out of range"),
    (study_text(batch="8"), "study.batch: = 8 is larger than trials = 4"),
    (study_text(seed="-1"), "study.seed: = -1 is out of range"),
    (study_text(episode_steps="0"), "study.episode_steps: = 0 is out of range"),
    (study_text(preset='"huge"'), "study.preset: = 'huge' is unknown; allowed: smoke, quick, paper"),
    (study_text(name='"a/b"'), "study.name: = 'a/b' is not allowed"),
    (study_text(drop=("seed",)), "study.seed: missing required key"),
    (study_text(tasks="[]"), "study.tasks: must be a non-empty list"),
    (study_text(tasks='["task9"]'), "unknown task 'task9'"),
    (study_text(tasks='["task1", "task1"]'), "task name 'task1' appears twice"),
    (study_text(tasks='["task2"]', episode_steps="10"),
     "shorter than the 16 random commands of task 'task2'"),
    (study_text(designs_to_compare='["d9"]'), "study.designs_to_compare: 'd9'"),
    (study_text(designs_to_compare='["1,1,1,60,0"]'), "wheel_diameter_mm"),
    (study_text(designs_to_compare='["d1n", "1,1,1,0,0"]'), "listed twice"),
    (study_text(policy='"packaged"', drop=("train_steps",), extra="[ppo]\neval_every = 0\n"), "[ppo]: only applies"),
    (study_text(policy='"no/such/run"', drop=("train_steps",)), "study.policy: "),
    (study_text(extra="[ppo]\nbogus = 1\n"), "unknown key(s) bogus in [ppo]"),
    (study_text(extra="[env]\ndesign_bank_size = 0\n"), "design_bank_size"),
    (study_text(extra="[rl]\nx = 1\n"), "unknown table or key(s) rl"),
    ("[stud]\nname = 'x'\n", "unknown table or key(s) stud"),
    ("", "missing [study] table"),
    ("[study\n", "not valid TOML"),
])
def test_malformed_studies_are_refused_before_anything_is_written(tmp_path, text, message):
    study = tmp_path / "bad.toml"
    study.write_text(text)
    out = tmp_path / "out"
    r = runner.invoke(app, ["study", "run", str(study), "--out", str(out)])
    assert r.exit_code == 2, r.output
    assert message in " ".join(r.output.split()), r.output
    assert str(study) in r.output.replace("\n", "")
    assert not out.exists()


def test_training_overrides_need_policy_train(tmp_path):
    run = tmp_path / "run" / "checkpoints"
    run.mkdir(parents=True)
    (run / "checkpoint_00000001.ckpt").write_bytes(b"x")
    with pytest.raises(StudyError, match=r'study.train_steps: only applies when study.policy = "train"'):
        parse_study(study_text(policy='"run"'), base=tmp_path)
    with pytest.raises(StudyError, match=r"\[ppo\]: only applies"):
        parse_study(study_text(policy='"run"', drop=("train_steps",), extra="[ppo]\neval_every = 0\n"),
                    base=tmp_path)
    spec = parse_study(study_text(policy='"run"', drop=("train_steps",)), base=tmp_path)
    assert spec.policy == str(tmp_path / "run") and not spec.trains


def test_packaged_policy_parses_to_the_shipped_folder(tmp_path):
    from codesign.study.spec import packaged_policy_dir

    spec = parse_study(study_text(policy='"packaged"', drop=("train_steps",)), base=tmp_path)
    assert spec.policy == "packaged" and not spec.trains
    assert (packaged_policy_dir() / "config.toml").is_file()


def test_resume_refuses_a_folder_that_is_no_study(tmp_path):
    (tmp_path / "x").mkdir()
    r = runner.invoke(app, ["study", "resume", str(tmp_path / "x")])
    assert r.exit_code == 2 and "is not a study folder" in " ".join(r.output.split())
    (tmp_path / "x" / "file").write_text("")
    good = tmp_path / "s.toml"
    good.write_text(study_text())
    r = runner.invoke(app, ["study", "run", str(good), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "exists and is not a study folder" in " ".join(r.output.split())


def test_unknown_stage_names_are_refused(tmp_path):
    good = tmp_path / "s.toml"
    good.write_text(study_text())
    r = runner.invoke(app, ["study", "run", str(good), "--out", str(tmp_path / "o"), "--until", "train"])
    assert r.exit_code == 2 and "unknown stage" in r.output and not (tmp_path / "o").exists()


def test_padded_evaluator_keeps_one_batch_size():
    from types import SimpleNamespace

    from codesign.selection.evaluator import EvalResult
    from codesign.study.evaluators import PaddedEvaluator

    seen = []

    class Fake:
        def __call__(self, designs, seed):
            seen.append(len(designs))
            v = np.tile(designs[:, :1], (1, 3))
            self.last_episode = SimpleNamespace(forward_velocity=v, lateral_velocity=-v, yaw_rate=2 * v)
            return [EvalResult(cot=float(d[0]), cot_mech=0.0, distance=1.0, energy_wh=0.0) for d in designs]

    ev = PaddedEvaluator(Fake(), 4)
    designs = np.array([[0.7 + 0.05 * i, 1, 1, 0, 0] for i in range(6)])
    results, vel = ev.run(designs, 0)
    assert seen == [4, 4]  # 6 designs: a full batch and a padded one
    assert [r.cot for r in results] == pytest.approx(designs[:, 0]) and vel.shape == (6, 3, 3)
    np.testing.assert_allclose(vel[:, 0], np.stack([designs[:, 0], -designs[:, 0], 2 * designs[:, 0]], -1))
    assert ev(designs[:1], 0)[0].cot == pytest.approx(0.7) and seen[-1] == 4


def test_cross_validation_says_whether_each_pick_is_best_at_its_own_task():
    from types import SimpleNamespace

    from codesign.study.runner import _cross_validation

    def res(cot, failed=False):
        return SimpleNamespace(cot=cot, failed=failed)

    own = _cross_validation("task1", ["task1", "task2"],
                            {"d1n": res(120.0), "task1*": res(80.0), "task2*": res(95.0)})
    assert own == {"picks": {"task1*": 80.0, "task2*": 95.0}, "best_design": "task1*", "own_pick_is_best": True}
    other = _cross_validation("task2", ["task2", "task1"],
                              {"d1n": res(104.0), "task2*": res(1000.0, failed=True), "task1*": res(70.0)})
    assert other["best_design"] == "task1*" and not other["own_pick_is_best"]
    assert other["picks"]["task2*"] is None  # a fall has no CoT to compare
