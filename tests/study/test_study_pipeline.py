"""`dogger study`: the smoke study end to end, skipping, resuming after a kill, refusing other folders,
and the report in headless Chromium."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

pytest.importorskip("jax")
pytest.importorskip("optuna")

from codesign.cli import app  # noqa: E402
from codesign.cli.cpu_devices import FLAG  # noqa: E402
from codesign.study import STAGE_NAMES, load_study, resume_study, run_study  # noqa: E402
from codesign.study import state as study_state  # noqa: E402

runner = CliRunner()
PNG = b"\x89PNG\r\n\x1a\n"
SMOKE = Path(__file__).resolve().parents[2] / "codesign" / "studies" / "smoke.toml"


def flat(text: str) -> str:
    return " ".join(text.split())


def images_of(index: Path) -> list[str]:
    return re.findall(r'<img src="([^"]+)"', index.read_text())


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG, path
    from PIL import Image

    with Image.open(path) as im:
        im.verify()
    with Image.open(path) as im:
        assert im.size[0] > 10 and im.size[1] > 10


def test_smoke_study_runs_every_stage_and_writes_every_output(smoke_study):
    root, out = smoke_study["dir"], flat(smoke_study["output"])
    for i, stage in enumerate(STAGE_NAMES, start=1):
        assert f"[{i}/6] {stage}: done in" in out
    record = json.loads((root / "stages.json").read_text())
    assert list(record["stages"]) == list(STAGE_NAMES)
    for stage, entry in record["stages"].items():
        for rel in entry["files"]:
            assert (root / stage / rel).is_file(), (stage, rel)
    assert not any((root / ".partial").iterdir())

    # policy: the trained run folder
    policy = json.loads((root / "policy" / "policy.json").read_text())
    assert policy["source"] == "train" and policy["env_steps"] == 512
    assert (root / "policy" / "config.toml").is_file() and (root / "policy" / policy["checkpoint"]).is_file()
    # select: the Optuna storage (one self-contained SQLite file) and the summary
    sel = json.loads((root / "select" / "task1.json").read_text())
    assert sel["n_complete"] == 4 and len([t for t in sel["trials"] if t["state"] == "COMPLETE"]) == 4
    assert not list((root / "select").glob("*-wal"))
    import optuna

    study = optuna.load_study(study_name="task1", storage=f"sqlite:///{root / 'select' / 'task1.db'}")
    assert len(study.trials) == 4
    # evaluate: the pick again, as `dogger evaluate` runs the task (unpushed: [disturbances]
    # in_evaluation = false), beside its selection score (pushed, Sec. III-C2); the same seed and
    # definitions of Δs and E (robot.measure), so the two differ only by the pushes and noise
    ev = json.loads((root / "evaluate" / "task1.json").read_text())
    assert list(ev["designs"]) == ["d1n", "d2n", "task1*"]
    best = next(t for t in sel["trials"] if t["number"] == sel["best_trial"])
    assert ev["selected"]["cot_in_select"] == pytest.approx(sel["best_value"], rel=1e-12)
    assert ev["designs"]["task1*"]["cot"] != pytest.approx(best["cot"], rel=1e-6)
    assert ev["designs"]["task1*"]["cot"] == pytest.approx(best["cot"], rel=0.5)
    assert ev["designs"]["task1*"]["vector"] == pytest.approx(sel["best_design"])
    cross = ev["cross_validation"]  # the line that names the lowest CoT, or says that none walked
    if cross["best_design"] is None:
        assert "task1: no design walked the whole task" in out and "lowest CoT None" not in out
    else:
        assert f"task1: lowest CoT {cross['best_design']}" in out
    assert "design λ1,λ2,λ3,ø,o" in out  # the selected-designs table names the space's symbols
    csv = (root / "evaluate" / "task1_comparison.csv").read_text().splitlines()
    assert csv[0].startswith("design,distance_m")
    assert [r.split(",")[0] for r in csv[1:]] == ["d1n", "d2n", "task1*"]
    # export: print files and the model folder
    manifest = json.loads((root / "export" / "task1" / "print" / "manifest.json").read_text())
    assert list(manifest["design"].values()) == pytest.approx(sel["best_design"])
    assert len(list((root / "export" / "task1" / "print").glob("*.stl"))) == len(manifest["parts"])
    import mujoco

    mujoco.MjModel.from_xml_path(str(root / "export" / "task1" / "mjcf" / "scene.xml"))
    # bundle: loads with the robot runtime's loader and carries the selected design
    from robot.bundle import load_bundle

    b = load_bundle(root / "bundle" / "task1")
    assert list(b.config.design.vector) == pytest.approx(sel["best_design"])
    # report: every image it shows is a PNG next to it
    index = root / "report" / "index.html"
    imgs = images_of(index)
    assert {"designs_radar.png", "cot_change.png", "history_task1.png", "tracking_task1.png"} <= set(imgs)
    for src in imgs:
        assert_png(index.parent / src)
    assert "selected designs" in out and "report:" in out


def test_a_finished_study_is_skipped_stage_by_stage(smoke_study):
    root = smoke_study["dir"]
    before = (root / "stages.json").read_bytes()
    tic = time.perf_counter()
    r = runner.invoke(app, ["study", "resume", str(root)])
    assert r.exit_code == 0, r.output
    for i, stage in enumerate(STAGE_NAMES, start=1):
        assert f"[{i}/6] {stage}: skipped" in r.output
    assert time.perf_counter() - tic < 60
    assert (root / "stages.json").read_bytes() == before
    r = runner.invoke(app, ["study", "status", str(root)])
    assert r.exit_code == 0 and r.output.count("yes") == 6


def test_a_damaged_output_reruns_only_what_depends_on_it(smoke_study, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(smoke_study["dir"], copy)
    next((copy / "export" / "task1" / "print").glob("*.stl")).unlink()
    (copy / "report" / "cot_change.png").write_bytes(b"not a png")
    lines: list[str] = []
    result = resume_study(copy, say=lines.append)
    status = {o.name: o.status for o in result.outcomes}
    assert status == {"policy": "skipped", "select": "skipped", "evaluate": "skipped", "export": "ran",
                      "bundle": "skipped", "report": "ran"}, lines
    # the export is deterministic, so the bundle built from it stays valid
    assert any("export: running" in line and "missing" in line for line in lines)
    assert_png(copy / "report" / "cot_change.png")


def _other_spec(tmp_path: Path, **changes: str) -> Path:
    text = SMOKE.read_text()
    for key, value in changes.items():
        text, n = re.subn(rf"^{key} = .*$", f"{key} = {value}", text, flags=re.M)
        assert n == 1, key
    out = tmp_path / "other.toml"
    out.write_text(text)
    return out


def test_another_spec_version_or_robot_spec_is_refused(smoke_study, tmp_path, monkeypatch):
    root = smoke_study["dir"]
    before = {p: p.read_bytes() for p in (root / "stages.json", root / "study.toml")}
    r = runner.invoke(app, ["study", "run", str(_other_spec(tmp_path, seed="1")), "--out", str(root)])
    assert r.exit_code == 2
    assert "holds another study (seed: 0 there, 1 here)" in flat(r.output)
    assert "dogger study resume" in flat(r.output)
    # an edited copy of the folder's own study file is another study too
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)
    (copy / "study.toml").write_text((copy / "study.toml").read_text().replace("trials = 4", "trials = 8"))
    r = runner.invoke(app, ["study", "resume", str(copy)])
    assert r.exit_code == 2 and "trials: 4 there, 8 here" in flat(r.output)
    monkeypatch.setattr(study_state, "package_version", lambda: "0.0.0-other")
    r = runner.invoke(app, ["study", "resume", str(root)])
    assert r.exit_code == 2 and "was made by dogger-codesign 0.1.0, this is 0.0.0-other" in flat(r.output)
    monkeypatch.undo()
    monkeypatch.setattr(study_state, "robot_spec_sha256", lambda: "f" * 64)
    r = runner.invoke(app, ["study", "resume", str(root)])
    assert r.exit_code == 2 and "was made for robot spec" in flat(r.output)
    assert {p: p.read_bytes() for p in before} == before


class Killed(Exception):
    """Stands for the process dying inside a stage."""


def _kill_at(point: str, **match):
    def hook(where, info):
        if where == point and all(info.get(k) == v for k, v in match.items()):
            raise Killed(f"{where} {info}")

    return hook


def _outputs(root: Path) -> dict:
    record = json.loads((root / "stages.json").read_text())["stages"]
    bundle = json.loads((root / "bundle" / "task1" / "manifest.json").read_text())
    return {
        "selected": json.loads((root / "select" / "task1.json").read_text()),
        "cot_table": (root / "evaluate" / "task1_comparison.csv").read_text(),
        "evaluate": json.loads((root / "evaluate" / "task1.json").read_text()),
        "bundle_files": bundle["files"],
        "digests": {s: record[s]["digest"] for s in ("select", "evaluate", "export", "bundle")},
    }


def test_a_time_limited_study_stops_at_safe_points_and_continues(smoke_study, tmp_path):
    """--time-limit: the first stage to run makes progress, the next waits; a selection round is
    kept; exit 3 until done (for GPU jobs with a wall-time limit)."""
    spec_file = tmp_path / "limited.toml"
    spec_file.write_text(
        "[study]\nname = \"limited\"\npreset = \"smoke\"\n"
        f"policy = \"{smoke_study['dir'] / 'policy'}\"\n"
        "seed = 0\ntasks = [\"task1\"]\ntrials = 8\nbatch = 4\nstartup_trials = 4\nepisode_steps = 50\n")
    folder = tmp_path / "limited"
    first = run_study(load_study(spec_file), folder, say=lambda _: None, time_limit_s=1e-3)
    assert first.stopped_in == "select" and [o.status for o in first.outcomes] == ["ran", "stopped"]
    lines: list[str] = []
    second = resume_study(folder, say=lines.append, time_limit_s=1e-3)
    assert second.stopped_in == "select" and [o.status for o in second.outcomes] == ["skipped", "stopped"]
    assert any("select task1: 4/8 trials" in line for line in lines)  # one round, then the limit
    assert (folder / ".partial" / "select" / "task1.db").is_file()
    r = runner.invoke(app, ["study", "resume", str(folder), "--time-limit", "0.001"])
    assert r.exit_code == 3 and "stopped at the time limit in the evaluate stage" in flat(r.output), r.output
    record = json.loads((folder / "stages.json").read_text())
    assert list(record["stages"]) == ["policy", "select"]
    assert json.loads((folder / "select" / "task1.json").read_text())["n_complete"] == 8
    r = runner.invoke(app, ["study", "resume", str(folder), "--time-limit", "0"])
    assert r.exit_code == 2 and "--time-limit = 0.0 is out of range" in flat(r.output)


def test_a_killed_study_resumes_to_the_same_outputs(smoke_study, tmp_path):
    """Two rounds of selection; killed after the first round, then inside the export stage."""
    spec_file = tmp_path / "resume.toml"
    spec_file.write_text(
        "[study]\nname = \"resume\"\npreset = \"smoke\"\n"
        f"policy = \"{smoke_study['dir'] / 'policy'}\"\n"
        "seed = 0\ntasks = [\"task1\"]\ntrials = 8\nbatch = 4\nstartup_trials = 4\nepisode_steps = 50\n")
    spec = load_study(spec_file)
    whole = run_study(spec, tmp_path / "whole", say=lambda _: None)
    assert [o.status for o in whole.outcomes] == ["ran"] * 6

    killed = tmp_path / "killed"
    lines: list[str] = []
    with pytest.raises(Killed):
        run_study(spec, killed, say=lines.append, hook=_kill_at("select", n_complete=4))
    record = json.loads((killed / "stages.json").read_text())
    assert list(record["stages"]) == ["policy"] and not (killed / "select").exists()
    assert (killed / ".partial" / "select" / "task1.db").is_file()  # the finished round is kept

    lines.clear()
    with pytest.raises(Killed):
        resume_study(killed, say=lines.append, hook=_kill_at("export", written="print"))
    assert any("select task1: 4/8 trials" in line for line in lines)  # continued, not restarted
    assert not any("select task1: 0/8" in line for line in lines)
    record = json.loads((killed / "stages.json").read_text())
    assert list(record["stages"]) == ["policy", "select", "evaluate"] and not (killed / "export").exists()

    r = runner.invoke(app, ["study", "resume", str(killed)])
    assert r.exit_code == 0, r.output
    for stage in ("policy", "select", "evaluate"):
        assert f"{stage}: skipped" in r.output
    for stage in ("export", "bundle", "report"):
        assert f"{stage}: done" in r.output
    assert not any((killed / ".partial").iterdir())
    a, b = _outputs(tmp_path / "whole"), _outputs(killed)
    assert a["selected"] == b["selected"] and a["selected"]["n_complete"] == 8
    assert a["cot_table"] == b["cot_table"] and a["evaluate"] == b["evaluate"]
    assert a["bundle_files"] == b["bundle_files"]
    assert a["digests"] == b["digests"]


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        if shutil.which(name):
            return shutil.which(name)
    return None


def test_the_report_loads_in_headless_chromium(smoke_study, tmp_path, need_tool):
    exe = need_tool("chromium", _chromium(), "Debian: apt-get install -y chromium; the report's PNGs are still "
                    "checked by test_smoke_study_runs_every_stage_and_writes_every_output")
    index = smoke_study["dir"] / "report" / "index.html"
    imgs = images_of(index)
    for src in imgs:
        assert_png(index.parent / src)
    base = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
            "--disable-component-update", "--disable-sync", "--no-first-run", "--enable-logging=stderr",
            "--virtual-time-budget=10000"]
    with tempfile.TemporaryDirectory() as profile:
        dom = subprocess.run(base + [f"--user-data-dir={profile}", "--dump-dom", index.as_uri()],
                             capture_output=True, text=True, timeout=180)
    assert dom.returncode == 0, dom.stderr[-2000:]
    assert f'data-images="{len(imgs)}/{len(imgs)}"' in dom.stdout, dom.stdout[:500]
    assert 'class="broken"' not in dom.stdout
    for bad in ("Uncaught", "ERR_FILE_NOT_FOUND", "Failed to load resource"):
        assert bad not in dom.stderr, dom.stderr[-2000:]
    shot = tmp_path / "report.png"
    with tempfile.TemporaryDirectory() as profile:
        r = subprocess.run(base + [f"--user-data-dir={profile}", "--window-size=1200,3000",
                                   f"--screenshot={shot}", index.as_uri()], capture_output=True, text=True,
                           timeout=180)
    assert r.returncode == 0, r.stderr[-2000:]
    assert_png(shot)


def _two_task_spec(tmp_path: Path, policy: Path) -> Path:
    spec_file = tmp_path / "two.toml"
    spec_file.write_text(
        "[study]\nname = \"two\"\npreset = \"smoke\"\n"
        f"policy = \"{policy}\"\n"
        "seed = 0\ntasks = [\"task1\", \"task2\"]\ntrials = 8\nbatch = 4\nstartup_trials = 4\n"
        "episode_steps = 50\n")
    return spec_file


def test_tasks_selected_in_parallel_processes_match_the_sequential_stage(smoke_study, tmp_path, monkeypatch):
    """--parallel-tasks: each task's selection in its own process, stopped at the time limit after
    one round each and resumed, gives the sequential stage's trials and choices exactly (with one
    CPU device per process, as in this one: split over cores, they agree to float rounding)."""
    monkeypatch.setenv("XLA_FLAGS", f"{FLAG}=1")
    spec = load_study(_two_task_spec(tmp_path, smoke_study["dir"] / "policy"))
    whole = run_study(spec, tmp_path / "seq", say=lambda _: None, until="select")
    assert [o.status for o in whole.outcomes] == ["ran", "ran"]

    folder = tmp_path / "par"
    run_study(spec, folder, say=lambda _: None, until="policy")
    lines: list[str] = []
    first = run_study(spec, folder, say=lines.append, until="select", time_limit_s=1e-3, parallel_tasks=True)
    assert first.stopped_in == "select", lines
    assert "  select: 2 tasks in 2 processes side by side" in lines
    for task in ("task1", "task2"):  # each process kept its first round, and only that
        assert any(f"select {task}: 4/8 trials" in line for line in lines), lines
        assert not any(f"select {task}: 8/8" in line for line in lines), lines
        assert (folder / ".partial" / "select" / f"{task}.db").is_file()
    assert "task1: 4/8 trials kept" in first.outcomes[-1].reason
    assert "task2: 4/8 trials kept" in first.outcomes[-1].reason

    r = runner.invoke(app, ["study", "resume", str(folder), "--until", "select", "--parallel-tasks"])
    assert r.exit_code == 0, r.output
    assert "select task1: 8/8 trials" in r.output and "select task2: 8/8 trials" in r.output
    for task in ("task1", "task2"):
        a = json.loads((tmp_path / "seq" / "select" / f"{task}.json").read_text())
        b = json.loads((folder / "select" / f"{task}.json").read_text())
        assert b["n_complete"] == 8 and len(b["trials"]) == 8
        assert a == b, task
    seq_record = json.loads((tmp_path / "seq" / "stages.json").read_text())["stages"]["select"]
    par_record = json.loads((folder / "stages.json").read_text())["stages"]["select"]
    assert seq_record["digest"] == par_record["digest"]


def _two_task_folder(tmp_path: Path, episode_steps: int, trials: int = 4) -> Path:
    """A two-task study folder on the packaged policy, its policy stage done (no compile)."""
    spec_file = tmp_path / "two.toml"
    spec_file.write_text('[study]\nname = "two"\npreset = "quick"\npolicy = "packaged"\nseed = 0\n'
                         f'tasks = ["task1", "task2"]\ntrials = {trials}\nbatch = 4\nstartup_trials = 4\n'
                         f'episode_steps = {episode_steps}\n')
    folder = tmp_path / "two"
    run_study(load_study(spec_file), folder, say=lambda _: None, until="policy")
    return folder


def test_a_failing_task_process_fails_the_stage_at_once_and_stops_the_others(tmp_path):
    """One task's process dies at start while the other is compiling: the stage fails within
    seconds with that task's name and its last line, and the other process is stopped."""
    from types import SimpleNamespace

    from codesign.study import selecting

    folder = _two_task_folder(tmp_path, episode_steps=400, trials=400)
    work = folder / ".partial" / "select"
    work.mkdir(parents=True, exist_ok=True)
    said: list[str] = []
    ctx = SimpleNamespace(root=folder, tasks=[SimpleNamespace(name="task1"), SimpleNamespace(name="task9")],
                          say=said.append, time_left=lambda: None)
    tic = time.monotonic()
    with pytest.raises(RuntimeError) as err:
        selecting.select_in_processes(ctx, work)
    assert time.monotonic() - tic < 60  # task1's 100 rounds alone would take many minutes
    message = str(err.value)
    assert "the selection of task9 failed (exit 2)" in message
    assert "'task9' is not a task of the study" in message
    assert _task_processes(folder) == []
    assert not list(work.glob("*.json"))


def test_a_task_process_refuses_a_task_its_study_does_not_have(tmp_path, capsys, monkeypatch):
    spec_file = tmp_path / "one.toml"
    spec_file.write_text('[study]\nname = "one"\npreset = "quick"\npolicy = "packaged"\nseed = 0\n'
                         'tasks = ["task1"]\ntrials = 4\nbatch = 4\nstartup_trials = 4\n')
    folder = tmp_path / "one"
    run_study(load_study(spec_file), folder, say=lambda _: None, until="policy")
    from codesign.study import select_worker, selecting

    # main() asks XLA for one CPU device per core in os.environ (it is a process of its own): restored
    # after the test, or every process this pytest worker starts later would get 2 CPU devices
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    assert select_worker.main([str(folder), str(tmp_path), "task2"]) == selecting.EXIT_USAGE
    assert "'task2' is not a task of the study" in capsys.readouterr().out
    assert not list(tmp_path.glob("*.db"))


def _task_processes(folder: Path) -> list[int]:
    pids = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            argv = cmdline.read_bytes().split(b"\0")
        except OSError:
            continue
        if b"codesign.study.select_worker" in argv and str(folder).encode() in argv:
            pids.append(int(cmdline.parent.name))
    return pids


@pytest.mark.skipif(not Path("/proc/self/cmdline").is_file(), reason="reads the process table from /proc")
def test_killing_the_study_process_stops_its_task_processes(tmp_path):
    """SIGKILL to `dogger study resume --parallel-tasks` (a GPU job's wall-time limit): its task
    processes go too, nothing is left writing the storages, and the folder can be resumed."""
    import os
    import signal
    import sys

    folder = _two_task_folder(tmp_path, episode_steps=400)
    study = subprocess.Popen([sys.executable, "-m", "codesign", "study", "resume", str(folder),
                              "--parallel-tasks"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    started = set()
    for line in study.stderr:  # both processes are in their first round (compiling, then stepping)
        started |= {t for t in ("task1", "task2") if f"select {t}: 0/4 trials" in line}
        if len(started) == 2:
            break
    assert len(_task_processes(folder)) == 2
    os.kill(study.pid, signal.SIGKILL)
    study.wait()
    deadline = time.monotonic() + 3  # well before either would print again (a broken pipe kills too)
    while _task_processes(folder) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _task_processes(folder) == []
    r = runner.invoke(app, ["study", "resume", str(folder), "--until", "policy"])  # the lock is free
    assert r.exit_code == 0 and "policy: skipped" in r.output, r.output


def test_task_processes_share_a_gpu_by_allocating_on_demand():
    """JAX preallocates 75 % of a GPU per process, so two task processes would not fit one card:
    they allocate on demand, unless the user chose how JAX allocates."""
    from codesign.study.selecting import worker_env

    assert worker_env(2, {"PATH": "/bin"}) == {"PATH": "/bin", "XLA_PYTHON_CLIENT_PREALLOCATE": "false"}
    assert worker_env(1, {"PATH": "/bin"}) == {"PATH": "/bin"}
    for chosen in ({"XLA_PYTHON_CLIENT_MEM_FRACTION": ".3"}, {"XLA_PYTHON_CLIENT_PREALLOCATE": "true"},
                   {"XLA_PYTHON_CLIENT_ALLOCATOR": "platform"}):
        assert worker_env(2, chosen) == chosen
