"""`dogger specialise --study DIR` on the smoke study: π_s trained with the study's preset on one of its
designs, in time-limited pieces, scored against the study's π_u (reward and CoT), Tab. XVIII in the
report; and the `--policy` mode on the same runs."""

import json
import re
import shutil
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from codesign.cli import app
from geometry import Design

runner = CliRunner()


def packaged_tasks() -> Path:
    return Path(__file__).resolve().parents[2] / "codesign" / "tasks"


def flat(text: str) -> str:
    return re.sub(r"\s+", " ", text)


def test_a_time_limited_specialised_run_continues_and_joins_the_report(smoke_study, tmp_path):
    root = tmp_path / "smoke"
    shutil.copytree(smoke_study["dir"], root)
    args = ["specialise", "--study", str(root), "--designs", "d2n", "--steps", "512"]
    r = runner.invoke(app, [*args, "--time-limit", "0.001"])
    assert r.exit_code == 3 and "stopped at the time limit" in flat(r.output), r.output
    run = root / "specialised" / "d2n"
    assert (run / "config.toml").is_file() and not (root / "specialised" / "d2n.done").exists()
    saved = tomllib.loads((run / "config.toml").read_text())  # π_s trains on d2n alone
    fixed = next(v["fixed_design"] for v in saved.values() if isinstance(v, dict) and "fixed_design" in v)
    assert fixed == pytest.approx(list(Design.named("d2n").as_vector()))
    r = runner.invoke(app, args, env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    assert "specialise d2n: resuming" in flat(r.output)
    data = json.loads((root / "specialised" / "specialised.json").read_text())
    assert data["preset"] == "smoke" and data["train_steps"] == 512 and data["task"] == "task1"
    (row,) = data["rows"]
    assert row["design"] == "d2n" and row["thesis"] == [252.73, 252.31]
    u, s = row["universal_reward"], row["specialised_reward"]
    assert row["change_pct"] == pytest.approx(100 * (u - s) / abs(s))
    for key in ("universal_cot", "specialised_cot"):  # smoke policies do not walk: CoT may be large, not NaN
        assert row[key] is None or row[key] > 0
    page = (root / "report" / "index.html").read_text()
    assert "Universal against specialised policies (Tab. XVIII, Fig. 11)" in page
    assert "252.73 / 252.31 (+0.2 %)" in page
    # done: a third call trains nothing
    r = runner.invoke(app, args)
    assert r.exit_code == 0 and "specialise d2n" not in r.output, r.output
    # the --policy mode on the same runs (its folder holds d2n's finished π_s, so it only scores) and on
    # the study's evaluation task (task 1 cut to the study's 50 steps): the same numbers as the study's
    task = tmp_path / "task1_50.toml"
    task.write_text(re.sub(r"(?m)^episode_steps = \d+", "episode_steps = 50",
                           (packaged_tasks() / "task1.toml").read_text()))
    r = runner.invoke(app, ["specialise", "--policy", str(root / "policy"), "--designs", "d2n", "--preset", "smoke",
                            "--steps", "512", "--task", str(task), "--out", str(root / "specialised")],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 0 and "specialise d2n" not in r.output, r.output
    cells = next(line for line in r.output.splitlines() if "│" in line and line.split("│")[1].strip() == "d2n")
    universal, specialised, change, cot_u, cot_s = [c.strip() for c in cells.split("│")[2:7]]
    assert float(universal) == pytest.approx(u, abs=0.006) and float(specialised) == pytest.approx(s, abs=0.006)
    assert float(change.rstrip(" %")) == pytest.approx(row["change_pct"], abs=0.06)


def test_bad_input_is_refused_before_any_training(smoke_study, tmp_path):
    root = smoke_study["dir"]
    for args, message in ((["--designs", "d9"], "--designs d9: not among the study's designs_to_compare"),
                          (["--policy", "x"], "--policy: not with --study"),
                          (["--steps", "0"], "--steps = 0 is out of range"),
                          (["--time-limit", "-1"], "--time-limit = -1.0 is out of range")):
        r = runner.invoke(app, ["specialise", "--study", str(root), *args])
        assert r.exit_code == 2 and message in flat(r.output), (args, r.output)
    assert not (root / "specialised").exists()
    r = runner.invoke(app, ["specialise", "--study", str(tmp_path)])
    assert r.exit_code == 2 and "is not a study folder" in flat(r.output)
