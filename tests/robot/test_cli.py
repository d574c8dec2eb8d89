"""`dogger robot check|run|sim` and `dogger deploy`, through the CLI as a user runs them."""

import json
import subprocess

import pytest
from typer.testing import CliRunner

from codesign.cli import app
from codesign.cli import bundle_cmds
from robot.bundle import load_bundle

runner = CliRunner()


def has(output: str, text: str) -> bool:
    """`text` in `output` ignoring whitespace (rich wraps long lines at the terminal width)."""
    return "".join(text.split()) in "".join(output.split())
SCHEDULE = "[[schedule]]\nt = 0\nvx = 0.2\nvy = 0\nyaw = 0\n[[schedule]]\nt = 1.0\nvx = 0\nvy = 0\nyaw = 0\n"


def test_check_emulated_motors_answer(make_bundle):
    result = runner.invoke(app, ["robot", "check", str(make_bundle()), "--emulate"])
    assert result.exit_code == 0, result.output
    assert has(result.output, "3 files match manifest.json")
    assert has(result.output, "obs [N, 540] (history newest first) -> action [N, 12]")
    assert has(result.output, "every motor answers") and has(result.output, "mechPos")


def test_check_refuses_a_tampered_bundle(make_bundle):
    root = make_bundle()
    (root / "deploy.toml").write_text((root / "deploy.toml").read_text().replace("rate_hz = 50.0", "rate_hz = 60.0"))
    result = runner.invoke(app, ["robot", "check", str(root)])
    assert result.exit_code == 2
    assert has(result.output, "deploy.toml: checksum mismatch")


def test_run_refuses_a_bundle_with_a_wrong_checksum(make_bundle, tmp_path):
    root = make_bundle()
    (root / "policy.onnx").write_bytes((root / "policy.onnx").read_bytes()[:-1] + b"\x00")
    sched = tmp_path / "s.toml"
    sched.write_text(SCHEDULE)
    result = runner.invoke(app, ["robot", "run", str(root), "--can", "can0,can1,can2,can3", "--schedule", str(sched)])
    assert result.exit_code == 2 and has(result.output, "policy.onnx: checksum mismatch")


def test_run_with_unknown_can_channels_refuses_before_any_motor(make_bundle, tmp_path):
    sched = tmp_path / "s.toml"
    sched.write_text(SCHEDULE)
    result = runner.invoke(app, ["robot", "run", str(make_bundle()), "--can", "nocan0,nocan1,nocan2,nocan3",
                                 "--schedule", str(sched), "--other-legs"])
    assert result.exit_code == 2
    assert has(result.output, "nocan0") and has(result.output, "error")
    result = runner.invoke(app, ["robot", "run", str(make_bundle("b2")), "--can", "can0,can1", "--schedule", str(sched),
                                 "--other-legs"])
    assert result.exit_code == 2 and has(result.output, "4 distinct channels")


def test_sim_reports_distance_energy_cot_and_timing(make_bundle, tmp_path):
    sched = tmp_path / "s.toml"
    sched.write_text(SCHEDULE)
    result = runner.invoke(app, ["robot", "sim", str(make_bundle()), "--schedule", str(sched), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)  # stdout is the JSON only
    assert report["seconds"] == pytest.approx(1.0)
    for key in ("distance_m", "energy_wh", "energy_model_wh", "cot_j_per_m", "cot_mech_j_per_m"):
        assert report[key] is not None and report[key] >= 0, key
    assert report["run"]["loop_ms_p99"] >= report["run"]["loop_ms_p50"] > 0
    text = runner.invoke(app, ["robot", "sim", str(make_bundle("b3")), "--schedule", str(sched), "--seconds", "0.5"])
    assert text.exit_code == 0 and has(text.output, "CoT") and has(text.output, "loop p50")
    assert has(text.output, "simulated 0.50 s")


def test_sim_takes_a_codesign_task(make_bundle):
    pytest.importorskip("codesign.task")
    result = runner.invoke(app, ["robot", "sim", str(make_bundle()), "--schedule", "task1", "--seconds", "0.6",
                                 "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["seconds"] == pytest.approx(0.6) and report["run"]["ticks"] == 30
    result = runner.invoke(app, ["robot", "sim", str(make_bundle("b2")), "--schedule", "task2", "--seconds", "0.2"])
    assert result.exit_code == 0, result.output
    assert has(result.output, "task task2 carries 2 kg")  # the test bundle has no payload scene


def test_sim_json_keeps_stdout_for_the_json(make_bundle, mjcf_dir, kit):
    """Issue 29 item 4: with --json the payload-task line and every other line go to stderr."""
    (mjcf_dir / "scene_payload.xml").write_text(kit.quadruped_mjcf())  # the bundle gets a payload scene
    result = runner.invoke(app, ["robot", "sim", str(make_bundle(trained=None)), "--schedule", "task2",
                                 "--seconds", "0.2", "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)  # nothing but the JSON on stdout
    assert report["run"]["ticks"] == 10 and report["run"]["trips"] == []
    assert "task task2 carries 2 kg: simulating scene_payload.xml" in result.stderr
    assert "task task2" not in result.stdout
    assert "no [trained] table" in result.stderr  # said first, on stderr
    assert result.stderr.index("no [trained] table") < result.stderr.index("task task2")
    assert "motors at exit (last known mode)" in result.stderr


def test_sim_refuses_a_bad_schedule(make_bundle, tmp_path):
    sched = tmp_path / "s.toml"
    sched.write_text(SCHEDULE.replace("vx = 0.2", "vx = 2.0"))
    result = runner.invoke(app, ["robot", "sim", str(make_bundle()), "--schedule", str(sched)])
    assert result.exit_code == 2 and has(result.output, "vx = 2.0 outside")


def test_deploy_local_is_atomic_and_verified(make_bundle, tmp_path):
    root = make_bundle()
    dest = tmp_path / "robot" / "opt" / "bundle"
    result = runner.invoke(app, ["deploy", str(root), "--to", str(dest)])
    assert result.exit_code == 0, result.output
    assert load_bundle(dest).config == load_bundle(root).config
    again = runner.invoke(app, ["deploy", str(root), "--to", str(dest)])
    assert again.exit_code == 2 and has(again.output, "--force")
    assert runner.invoke(app, ["deploy", str(root), "--to", str(dest), "--force"]).exit_code == 0
    assert sorted(p.name for p in dest.parent.iterdir()) == ["bundle"]  # no temporary left behind
    (root / "policy.onnx").write_bytes(b"x")
    bad = runner.invoke(app, ["deploy", str(root), "--to", str(tmp_path / "other")])
    assert bad.exit_code == 2 and not (tmp_path / "other").exists()


def test_deploy_remote_uses_rsync_or_scp_then_renames(make_bundle, monkeypatch):
    calls = []

    def fake_run(argv, **kw):
        calls.append(argv)
        return subprocess.CompletedProcess(argv, 0, "", "")

    monkeypatch.setattr(bundle_cmds.subprocess, "run", fake_run)
    root = make_bundle()
    result = runner.invoke(app, ["deploy", str(root), "--to", "jetson:/opt/dogger/bundle"])
    assert result.exit_code == 0, result.output
    assert calls[1][0] in ("rsync", "scp")
    tmp = calls[1][-1].rstrip("/").split(":", 1)[1]
    assert calls[1][-1].startswith("jetson:/opt/dogger/bundle.tmp-")
    assert calls[2][:2] == ["ssh", "jetson"] and f"mv {tmp} /opt/dogger/bundle" in calls[2][2]


def test_split_target():
    assert bundle_cmds.split_target("jetson:/opt/dogger") == ("jetson", "/opt/dogger")
    assert bundle_cmds.split_target("me@10.0.0.2:bundle") == ("me@10.0.0.2", "bundle")
    assert bundle_cmds.split_target("/tmp/a:b") == (None, "/tmp/a:b")
    assert bundle_cmds.split_target("./out") == (None, "./out")
