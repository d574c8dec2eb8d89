"""`dogger specialise --policy`: refusals before any training. The training and scoring path it shares
with `--study` (and the two modes' agreement) are tested on the smoke study, tests/study/test_specialised_study.py."""

import pytest
from typer.testing import CliRunner

pytest.importorskip("jax")
from codesign.cli import app  # noqa: E402
from codesign.study.spec import packaged_policy_dir  # noqa: E402

runner = CliRunner()


@pytest.mark.parametrize("args, message", [
    (["--preset", "nope"], "unknown preset"),
    (["--designs", "d9"], "d9"),
    (["--steps", "0"], "--steps = 0 is out of range"),
    (["--seed", "-1"], "--seed = -1 is out of range"),
])
def test_bad_input_is_refused_before_training(tmp_path, args, message):
    r = runner.invoke(app, ["specialise", "--policy", str(packaged_policy_dir()), *args, "--out", str(tmp_path / "spec")])
    assert r.exit_code == 2 and message in " ".join(r.output.split()), r.output
    assert not (tmp_path / "spec").exists()
