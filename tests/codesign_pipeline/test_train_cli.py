"""`dogger train` / `dogger policy eval` / `dogger select` with the MJX evaluator, on the CPU."""

import re

import pytest
from typer.testing import CliRunner

pytest.importorskip("jax")
from codesign.cli import app  # noqa: E402

runner = CliRunner()


def short_task(folder, steps: int = 100, seconds: float = 2.0):
    """A task file: `seconds` of 0.5 m/s forward, `steps` control steps."""
    path = folder / "short.toml"
    path.write_text(f'name = "short"\ndescription = "forward"\nepisode_steps = {steps}\ncontrol_dt = 0.02\n'
                    'payload_kg = 0.0\nfriction = 1.0\npenalty = 1000.0\n'
                    f'[[commands.segments]]\nduration_s = {seconds}\nvx = 0.5\nvy = 0.0\nyaw = 0.0\n')
    return path


@pytest.mark.parametrize("args, message", [
    (["--preset", "huge"], "unknown preset 'huge'"),
    (["--preset", "smoke", "--steps", "-5"], "num_timesteps"),
])
def test_train_refusals_before_compiling(tmp_path, args, message):
    r = runner.invoke(app, ["train", "--out", str(tmp_path / "run"), *args])
    assert r.exit_code == 2 and message in " ".join(r.output.split())
    assert not (tmp_path / "run").exists()


def test_train_config_file_refusals(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[env]\ndesign_bank_size = 0\n")
    r = runner.invoke(app, ["train", "--preset", "smoke", "--config", str(cfg), "--out", str(tmp_path / "r")])
    assert r.exit_code == 2 and "design_bank_size" in r.output
    cfg.write_text("[rl]\nx = 1\n")
    r = runner.invoke(app, ["train", "--preset", "smoke", "--config", str(cfg), "--out", str(tmp_path / "r")])
    assert r.exit_code == 2 and "unknown table" in r.output


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("train") / "run"
    r = runner.invoke(app, ["train", "--preset", "smoke", "--steps", "512", "--out", str(out)])
    assert r.exit_code == 0, r.output
    return out


def test_trained_run_has_config_and_checkpoint_and_refuses_overwrite(trained):
    assert (trained / "config.toml").exists()
    assert list((trained / "checkpoints").glob("*.ckpt"))
    r = runner.invoke(app, ["train", "--preset", "smoke", "--out", str(trained)])
    assert r.exit_code == 2 and "--resume" in r.output


def test_policy_eval_reports_every_design(trained):
    """The default designs (d1n, d2n, d1star, d2star) for 2 s: the episode `select` below runs too (4
    designs, 100 steps, the task's default disturbances), compiled once for both."""
    r = runner.invoke(app, ["policy", "eval", "--policy", str(trained), "--seconds", "2"])
    assert r.exit_code == 0, r.output
    for name in ("d1n", "d2n", "d1star", "d2star"):
        assert re.search(name + r"\s*│\s*-?\d+\.\d{3}", r.output), (name, r.output)


def test_select_with_the_mjx_evaluator(trained, tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    task = short_task(tmp_path, 100, 2.0)
    r = runner.invoke(app, ["select", "--policy", str(trained), "--task", str(task), "--trials", "4",
                            "--batch", "4", "--storage", storage, "--startup-trials", "4", "-q"])
    assert r.exit_code == 0, r.output
    import optuna

    study = optuna.load_study(study_name=optuna.get_all_study_names(storage)[0], storage=storage)
    assert len([t for t in study.trials if t.state.name == "COMPLETE"]) == 4


def test_bundle_from_the_trained_run_runs_on_emulated_motors(trained, tmp_path):
    out = tmp_path / "bundle"
    r = runner.invoke(app, ["bundle", "--policy", str(trained), "--design", "d1star", "--out", str(out),
                            "--no-meshes"])
    assert r.exit_code == 0, r.output
    assert {p.name for p in out.iterdir()} >= {"policy.onnx", "deploy.toml", "manifest.json", "model"}
    r = runner.invoke(app, ["robot", "check", str(out), "--emulate"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["bundle", "--policy", str(trained), "--design", "d1star", "--out", str(out)])
    assert r.exit_code == 2 and "--force" in r.output


def test_evaluate_writes_the_tab_xiv_table_and_chart(trained, tmp_path):
    task = short_task(tmp_path, 100, 2.0)
    out = tmp_path / "cmp"
    r = runner.invoke(app, ["evaluate", "--policy", str(trained), "--task", str(task),
                            "--designs", "d2n,d1star", "--out", str(out)])
    assert r.exit_code == 0, r.output
    text = (out / "table.md").read_text()
    assert "d1n" in text and "d1star" in text and "CoT" in text
    assert (out / "cot.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    r = runner.invoke(app, ["evaluate", "--policy", str(trained), "--task", str(task), "--designs", "best"])
    assert r.exit_code == 2 and "--storage" in r.output


def test_bundle_onnx_equals_the_jax_policy(trained, tmp_path):
    """onnxruntime on the bundle's policy.onnx vs the trainer's jitted policy: 1000 random observations."""
    import numpy as np
    import onnxruntime as ort

    from codesign.evaluation import checkpoint_file
    from codesign.ppo.export import load_policy

    out = tmp_path / "b"
    r = runner.invoke(app, ["bundle", "--policy", str(trained), "--design", "d2n", "--out", str(out), "--no-meshes"])
    assert r.exit_code == 0, r.output
    obs = np.random.default_rng(0).normal(0.0, 2.0, size=(1000, 540)).astype(np.float32)
    session = ort.InferenceSession(str(out / "policy.onnx"), providers=["CPUExecutionProvider"])
    onnx_out = session.run(["action"], {"obs": obs})[0]
    jax_out = np.asarray(load_policy(checkpoint_file(trained))(obs))
    assert onnx_out.shape == (1000, 12)
    assert np.abs(onnx_out - jax_out).max() < 1e-5
