"""The report page: HTML from the Jinja2 templates, counts equal to the Optuna database's, readable
legends off the data, provenance of the recorded files only, and no import circle with the stages."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from codesign.study import report
from codesign.study.report import StudyFiles, provenance, tracking_png, trial_counts

pytest.importorskip("matplotlib")
pytest.importorskip("jinja2")
REPO = Path(__file__).resolve().parents[2]
PAPER_DB = REPO / "docs" / "paper_study" / "select" / "task2.db"


def _study_db(path: Path) -> None:
    """120 trials as a selection that lost workers leaves them: 100 complete (2 fell), 20 FAIL (stale)."""
    import optuna
    from optuna.distributions import FloatDistribution
    from optuna.trial import TrialState, create_trial

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(study_name="task2", storage=f"sqlite:///{path}")
    dist = {"thigh_scale": FloatDistribution(0.7, 1.3)}
    trials = [create_trial(state=TrialState.COMPLETE, value=1000.0 if i in (5, 70) else 80.0 + i * 1e-3,
                           params={"thigh_scale": 1.0}, distributions=dist,
                           user_attrs={"failed": "fell" if i in (5, 70) else False})
              for i in range(100)]
    trials += [create_trial(state=TrialState.FAIL, user_attrs={"stale": f"dead_worker vm:1:{i}"}) for i in range(20)]
    study.add_trials(trials)


def test_trial_counts_are_the_databases(tmp_path):
    db = tmp_path / "task2.db"
    _study_db(db)
    assert trial_counts(db, "task2") == {"total": 120, "complete": 100, "fell": 2, "fail": 20, "stale": 20,
                                         "other": []}
    c = {"total": 1020, "complete": 1000, "fell": 2, "fail": 20, "stale": 20, "other": []}
    if PAPER_DB.is_file():  # the committed paper study: the task 2 ("2 of 1000 trials failed")
        assert trial_counts(PAPER_DB, "task2") == c
    page = report._environment().get_template("task.html.j2").render(section={"data": {
        "name": "task2", "description": "d", "vector": "1, 1, 1, 0, 0", "best_trial": 980, "best_value": 69.25,
        "storage": "task2.db", "penalty": "1000", "counts": c, "header": ["metric"], "rows": [],
        "importance_note": "", "tracking": ["forward_velocity"], "smooth_s": "1"}})
    text = " ".join(page.split())
    assert ("holds 1020 trials: 1000 complete, 2 of them designs that fell or went NaN and scored the penalty "
            "1000 J/m; 20 FAIL (20 left stale by a stopped worker") in text
    assert 'class="wide"><img src="tracking_task2.png"' in text


def test_tracking_legend_is_readable_and_off_the_data(tmp_path):
    n, labels = 600, ["d1n", "d2n", "d1star", "d2star", "task1*", "task2*"]
    rng = np.random.default_rng(0)
    cmd = np.zeros((n, 3))
    cmd[:, 0], cmd[:, 1], cmd[:, 2] = 0.5, 0.2, 0.3
    np.savez(tmp_path / "t.npz", commands=cmd, dt=0.02, labels=np.array(labels),
             forward_velocity=0.5 + 0.05 * rng.standard_normal((6, n)),
             lateral_velocity=0.2 + 0.05 * rng.standard_normal((6, n)),
             yaw_rate=0.3 + 0.05 * rng.standard_normal((6, n)))
    got = tracking_png(tmp_path / "t.npz", tmp_path / "t.png", "task2: tracking")
    assert got["axes"] == ["forward_velocity", "lateral_velocity", "yaw_rate"]
    assert got["overlaps_panels"] is False
    shown = got["legend_font_px"] * 1100 / got["png_width_px"]  # a wide figure: the page's 1100 px
    assert shown >= 14, shown  # the legends were about 5 px high
    from PIL import Image

    with Image.open(tmp_path / "t.png") as im:
        assert abs(im.width - got["png_width_px"]) < 0.05 * im.width  # tight bbox plus its padding


def test_provenance_lists_the_recorded_files_only(tmp_path):
    from codesign.study.state import sha256_file

    root = tmp_path / "study"
    for rel, text in (("policy/policy.json", '{"sha256": "ab"}'), ("select/task1.json", "{}"),
                      ("select/task1.db", "db"), ("bundle/task1/policy.onnx", "onnx")):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    record = {"stages": {s: {"files": {rel.split("/", 1)[1]: sha256_file(root / rel) for rel in files},
                             "digest": "0" * 64}
                         for s, files in (("policy", ["policy/policy.json"]),
                                          ("select", ["select/task1.json", "select/task1.db"]),
                                          ("bundle", ["bundle/task1/policy.onnx"]))}}
    (root / "stages.json").write_text(json.dumps(record))
    (root / "select" / "task1.db-journal").write_text("later")  # not recorded: not listed
    (root / "bundle" / "task1" / "view.gif").write_text("later")
    (root / "select" / "task1.json").write_text('{"changed": 1}')
    rows = provenance(StudyFiles(root, None, []))
    assert [r["file"] for r in rows] == ["policy/policy.json", "select/task1.db", "select/task1.json"]
    assert [r["matches_stages_json"] for r in rows] == [True, True, False]


def test_the_report_reads_files_and_imports_no_stage_module():
    tree = ast.parse((REPO / "codesign" / "study" / "report.py").read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    imported |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    stages = {"codesign.study.runner", "codesign.study.consistency", "codesign.study.specialised"}
    assert not imported & stages and not any(
        isinstance(n, ast.ImportFrom) and n.module == "codesign.study" and {a.name for a in n.names} & {
            "runner", "consistency", "specialised"} for n in ast.walk(tree))
    run = subprocess.run([sys.executable, "-c", "import sys, codesign.study.report; print(sorted(m for m in "
                          "sys.modules if m.startswith('codesign.study')))"], capture_output=True, text=True,
                         cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": ""})
    assert run.returncode == 0, run.stderr
    loaded = set(json.loads(run.stdout.replace("'", '"')))
    assert not loaded & stages, loaded
    # The page's HTML is in the templates: no tag in a string of the module.
    tags = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)
            and any(t in n.value for t in ("<h2", "<p", "<table", "<figure", "<img", "<code"))]
    assert tags == []
    assert sorted(p.name for p in (REPO / "codesign" / "study" / "templates").glob("*.j2")) == [
        "consistency.html.j2", "cot.html.j2", "design_space.html.j2", "designs.html.j2", "macros.j2",
        "outputs.html.j2", "provenance.html.j2", "renders.html.j2", "report.html.j2", "specialised.html.j2",
        "study.html.j2", "task.html.j2"]
