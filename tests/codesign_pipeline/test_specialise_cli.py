"""`dogger specialise` (thesis Fig. 11, Tab. XVIII) against the shipped universal policy, on the CPU.

Its own file, so that pytest-xdist runs it beside the trained-run tests of test_train_cli.py.
"""

import tomllib

import pytest
from typer.testing import CliRunner

pytest.importorskip("jax")
from codesign.cli import app  # noqa: E402
from codesign.study.spec import packaged_policy_dir  # noqa: E402
from geometry import Design  # noqa: E402

runner = CliRunner()


def test_specialised_policy_against_the_universal_one(tmp_path):
    out = tmp_path / "spec"
    task = tmp_path / "short.toml"  # 4 s at 0.5 m/s: both policies scored on the same episode
    task.write_text('name = "short"\ndescription = "forward"\nepisode_steps = 200\ncontrol_dt = 0.02\n'
                    'payload_kg = 0.0\nfriction = 1.0\npenalty = 1000.0\n'
                    '[[commands.segments]]\nduration_s = 4.0\nvx = 0.5\nvy = 0.0\nyaw = 0.0\n')
    r = runner.invoke(app, ["specialise", "--policy", str(packaged_policy_dir()), "--designs", "d2star",
                            "--preset", "smoke", "--steps", "256", "--task", str(task), "--out", str(out)],
                      env={"COLUMNS": "200"})
    assert r.exit_code == 0, r.output
    row = next(line for line in r.output.splitlines() if "d2star" in line and "│" in line)  # the table's row
    universal, specialised, change, cot_u, cot_s = [c.strip() for c in row.split("│")[2:7]]
    # the shipped π_u walks d2star; 256 steps of training cannot: its episode reward is far lower, and
    # the change column is π_u's gain over π_s relative to π_s
    u, s = float(universal), float(specialised)
    assert u > s
    assert float(change.rstrip(" %")) == pytest.approx(100 * (u - s) / abs(s), abs=0.5)
    assert 40 < float(cot_u) < 200  # π_u walks 4 s at 0.5 m/s: a plausible CoT
    saved = tomllib.loads((out / "d2star" / "config.toml").read_text())
    fixed = next(v["fixed_design"] for v in saved.values() if isinstance(v, dict) and "fixed_design" in v)
    assert fixed == pytest.approx(list(Design.named("d2star").as_vector()))


def test_an_unknown_preset_is_refused_before_training(tmp_path):
    r = runner.invoke(app, ["specialise", "--policy", str(packaged_policy_dir()), "--preset", "nope",
                            "--out", str(tmp_path / "spec")])
    assert r.exit_code == 2 and "unknown preset" in r.output
    assert not (tmp_path / "spec").exists()
