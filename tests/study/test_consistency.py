"""`dogger consistency --study DIR` on the smoke study: each task's selection repeated with other seeds,
the picks evaluated together against the study's own, Tab. XVII in the report; resumable, and stale
runs are not reused."""

import json
import re
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from codesign.cli import app
from geometry.design import FIELDS

runner = CliRunner()


def flat(text: str) -> str:
    return re.sub(r"\s+", " ", text)


@pytest.fixture(scope="module")
def study_copy(smoke_study, tmp_path_factory):
    root = tmp_path_factory.mktemp("consistency") / "smoke"
    shutil.copytree(smoke_study["dir"], root)
    return root


@pytest.fixture(scope="module")
def ran(study_copy):
    r = runner.invoke(app, ["consistency", "--study", str(study_copy), "--seeds", "2"])
    assert r.exit_code == 0, r.output
    return study_copy, r.output


def test_each_seed_selects_its_own_designs_and_the_picks_are_compared_on_one_episode(ran):
    root, output = ran
    work = root / "consistency"
    main = json.loads((root / "select" / "task1.json").read_text())
    runs = [json.loads((work / f"task1_seed{s}.json").read_text()) for s in (1, 2)]
    assert [r["seed"] for r in runs] == [1, 2] and all(r["n_complete"] == main["n_complete"] for r in runs)
    # the seed moved the start-up designs: no two runs asked the same first designs
    first = [tuple(tuple(sorted(t["params"].items())) for t in r["trials"][:4]) for r in (main, *runs)]
    assert len(set(first)) == 3
    table = json.loads((work / "task1.json").read_text())
    rows = {r["label"]: r for r in table["rows"]}
    assert list(rows) == ["task1*", "task1* seed 1", "task1* seed 2"]
    ref = rows["task1*"]
    assert ref["seed"] == 0 and ref["change_pct"] == 0.0
    best = next(t for t in main["trials"] if t["number"] == main["best_trial"])
    assert ref["cot"] == pytest.approx(best["cot"], rel=1e-3)  # the same episode as in its selection
    for s, run in zip((1, 2), runs):
        row = rows[f"task1* seed {s}"]
        assert row["cot_in_select"] == pytest.approx(run["best_value"])
        assert row["change_pct"] == pytest.approx(100 * (row["cot"] - ref["cot"]) / ref["cot"], abs=1e-9)
    assert table["thesis_change_pct_range"] == [-0.03, 1.97] and table["goal_pct"] == 1.0
    assert "task1: the picks of 2 other seeds against task1*" in flat(output)
    for name in ("task1.md", "task1.csv", "task1_cot.png", "task1_designs.png"):
        assert (work / name).stat().st_size > 100


def test_the_report_shows_tab_xvii_and_its_figures(ran):
    root, _ = ran
    page = (root / "report" / "index.html").read_text()
    assert "Consistency over seeds (Tab. XVII, Fig. 10)" in page and "task1* seed 2" in page
    assert "(thesis: -0.03 … +1.97 %; goal ≤ 1 %)" in page
    for name in ("consistency_task1_cot.png", "consistency_task1_designs.png"):
        assert f'src="{name}"' in page and (root / "report" / name).is_file()
    status = runner.invoke(app, ["study", "status", str(root)])
    assert status.exit_code == 0


def test_a_second_run_reuses_every_finished_seed(ran):
    root, _ = ran
    before = {p.name: p.stat().st_mtime_ns for p in (root / "consistency").glob("task1_seed*.db")}
    r = runner.invoke(app, ["consistency", "--study", str(root), "--seeds", "2"])
    assert r.exit_code == 0, r.output
    assert "seed 1 (" not in r.output and "seed 2 (" not in r.output  # no selection ran again
    assert {p.name: p.stat().st_mtime_ns for p in (root / "consistency").glob("task1_seed*.db")} == before


def test_a_time_limited_run_stops_and_the_same_command_continues(smoke_study, tmp_path):
    root = tmp_path / "smoke"
    shutil.copytree(smoke_study["dir"], root)
    r = runner.invoke(app, ["consistency", "--study", str(root), "--seeds", "2", "--time-limit", "0.001"])
    # the first run makes progress (its one round is the whole budget), the second waits
    assert r.exit_code == 3 and "stopped at the time limit (task1_seed2: not started)" in flat(r.output), r.output
    assert (root / "consistency" / "task1_seed1.json").is_file()
    assert not (root / "consistency" / "task1.json").exists()
    r = runner.invoke(app, ["consistency", "--study", str(root), "--seeds", "2"])
    assert r.exit_code == 0, r.output
    assert "seed 1 (" not in r.output and "seed 2 (2 of 2)" in r.output
    assert json.loads((root / "consistency" / "task1_seed2.json").read_text())["n_complete"] == 4


def test_runs_of_another_policy_or_selection_are_started_over(ran, tmp_path):
    root = tmp_path / "smoke"
    shutil.copytree(ran[0], root)
    inputs = root / "consistency" / "inputs.json"
    data = json.loads(inputs.read_text())
    inputs.write_text(json.dumps({**data, "select": "0" * 64}))
    r = runner.invoke(app, ["consistency", "--study", str(root), "--seeds", "1"])
    assert r.exit_code == 0, r.output
    assert "starting over" in flat(r.output)
    assert not (root / "consistency" / "task1_seed2.json").exists()  # the old folder is gone


def test_the_policy_mode_is_a_study_of_its_task_and_agrees_with_the_study_mode(smoke_study, ran, tmp_path):
    """`--policy RUN --task T` writes a study of T with that policy (seed 0) and selects only: on the smoke
    study's policy, task and budget, seed 0's and seed 1's picks and CoTs are the --study mode's."""
    task = tmp_path / "task1_50.toml"
    tasks = Path(__file__).resolve().parents[2] / "codesign" / "tasks"
    task.write_text(re.sub(r"(?m)^episode_steps = \d+", "episode_steps = 50", (tasks / "task1.toml").read_text()))
    out = tmp_path / "cons"
    r = runner.invoke(app, ["consistency", "--policy", str(smoke_study["dir"] / "policy"), "--task", str(task),
                            "--seeds", "1", "--trials", "4", "--batch", "4", "--startup-trials", "4", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "task1: the picks of 1 other seeds against task1*" in flat(r.output)
    assert not (out / "export").exists() and not (out / "report").exists()  # selection only
    mine = {row["label"]: row for row in json.loads((out / "consistency" / "task1.json").read_text())["rows"]}
    study = {row["label"]: row for row in json.loads((ran[0] / "consistency" / "task1.json").read_text())["rows"]}
    assert list(mine) == ["task1*", "task1* seed 1"]
    for label, row in mine.items():
        assert {k: row[k] for k in FIELDS} == pytest.approx({k: study[label][k] for k in FIELDS}, rel=1e-9)
        assert row["cot"] == pytest.approx(study[label]["cot"], rel=1e-5)
    # the same command again: every stage and seed is reused
    r = runner.invoke(app, ["consistency", "--policy", str(smoke_study["dir"] / "policy"), "--task", str(task),
                            "--seeds", "1", "--trials", "4", "--batch", "4", "--startup-trials", "4", "--out", str(out)])
    assert r.exit_code == 0 and "seed 1 (" not in r.output and "select: skipped" in flat(r.output), r.output


@pytest.mark.parametrize("args, message", [
    (["--trials", "0"], "--trials = 0 is out of range"),
    (["--startup-trials", "8", "--trials", "4"], "must not exceed --trials = 4"),
    (["--seeds", "21"], "--seeds = 21 is out of range"),
    (["--task", "task9"], "task9"),
])
def test_the_policy_mode_refuses_bad_input_before_any_work(tmp_path, args, message):
    policy = Path(__file__).resolve().parents[2] / "codesign" / "policies" / "universal"
    r = runner.invoke(app, ["consistency", "--policy", str(policy), "--task", "task1", *args,
                            "--out", str(tmp_path / "cons")])
    assert r.exit_code == 2 and message in flat(r.output), r.output
    assert not (tmp_path / "cons").exists()


@pytest.mark.parametrize("args, message", [
    (["--seeds", "0"], "--seeds = 0 is out of range; allowed: an integer from 1 to 20"),
    (["--seeds", "-1"], "--seeds = -1 is out of range"),
    (["--task", "task1"], "--task: not with --study"),
    (["--time-limit", "0"], "--time-limit = 0.0 is out of range"),
])
def test_bad_input_is_refused_in_one_line_before_any_work(study_copy, args, message):
    r = runner.invoke(app, ["consistency", "--study", str(study_copy), *args])
    assert r.exit_code == 2 and message in flat(r.output), r.output


def test_a_folder_that_is_not_a_finished_study_is_refused(tmp_path):
    r = runner.invoke(app, ["consistency", "--study", str(tmp_path)])
    assert r.exit_code == 2 and "is not a study folder" in flat(r.output), r.output
    r = runner.invoke(app, ["consistency"])
    assert r.exit_code == 2 and "give --study DIR, or --policy RUN_DIR and --task TASK" in flat(r.output)
