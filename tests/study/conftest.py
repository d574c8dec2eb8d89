"""The smoke study, run once per test session through the CLI and shared by the study tests.

It trains the smoke policy (the MJX training step compiles once) and compiles the MJX evaluator
for task 1 at 50 steps and batch 4; the evaluator stays cached in this process
(`codesign.study.evaluators`), so later studies on the same policy, task and batch reuse it.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

SMOKE = Path(__file__).resolve().parents[2] / "codesign" / "studies" / "smoke.toml"


@pytest.fixture(scope="session")
def smoke_study(tmp_path_factory):
    pytest.importorskip("jax")
    pytest.importorskip("optuna")
    from typer.testing import CliRunner

    from codesign.cli import app

    out = tmp_path_factory.mktemp("study") / "smoke"
    tic = time.perf_counter()
    r = CliRunner().invoke(app, ["study", "run", str(SMOKE), "--out", str(out)])
    assert r.exit_code == 0, r.output
    return {"dir": out, "output": r.output, "seconds": time.perf_counter() - tic}
