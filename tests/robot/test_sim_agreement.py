"""What the toolkit bundles, the runtime runs, and `robot sim` agrees with `dogger evaluate` (issue 18).

The path a user takes, with defaults only: `dogger bundle` of the shipped universal policy (default
deploy.toml: the 2 s stand-up ramp included) for d1n and for a design outside the named ones, then
`dogger robot sim BUNDLE --schedule TASK`, against the MJX evaluation of the same design, task and seed.
The task is task 1's first 5 s (walking at 0.5 m/s) as the file has it: its pushes and noise are
for selection only (`[disturbances] in_evaluation = false`, the default), so `dogger evaluate` and
`robot sim` both run it unpushed, and both measure Δs (the route walked) and E (Eq. 8, sampled) by
robot.measure. Both designs are evaluated in batches of one, so the episode compiles once and `robot report`
reuses it. Bundles are written with --no-meshes (visual meshes have no mass and no contacts) to
keep the test cheap.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("jax")

from typer.testing import CliRunner  # noqa: E402

from codesign.cli import app  # noqa: E402

runner = CliRunner()


def has(output: str, text: str) -> bool:
    """`text` in `output` ignoring whitespace (rich wraps long lines at the terminal width)."""
    return "".join(text.split()) in "".join(output.split())


STEPS = 250  # 5 s
# A design outside the named ones: the quick study's task-2 choice, whose plant used to slide 3.4 m
# while holding its pose (the motor law ran on the state one model timestep old).
OUTSIDE = "0.711338,0.714303,0.963,23.179,7.39946"
DISTANCE_TOL, COT_TOL = 0.15, 0.15  # relative, for a 5 s episode that starts from standing


@pytest.fixture(scope="module")
def agreement(tmp_path_factory):
    from codesign import sim_agreement as sa
    from codesign.task import load_task
    from geometry import Design

    root = tmp_path_factory.mktemp("agree")
    task_file = root / "task.toml"
    text = (Path(sa.__file__).parent / "tasks" / "task1.toml").read_text()
    task_file.write_text(text.replace("episode_steps = 6000", f"episode_steps = {STEPS}"))
    task = load_task(task_file)  # what `robot report --task FILE` evaluates: one compile for both
    assert task.disturbances.kick_velocity_mps > 0 and not task.disturbances.in_evaluation
    assert (task.measure.distance, task.measure.energy) == ("floor", "sampled")
    out = {"task": task, "task_file": task_file, "designs": {}}
    for label, spec in (("d1n", "d1n"), ("outside", OUTSIDE)):
        bundle = root / f"bundle_{label}"
        r = runner.invoke(app, ["bundle", "--policy", str(sa.PACKAGED_POLICY), "--design", spec, "--out", str(bundle),
                                "--no-meshes"])
        assert r.exit_code == 0, r.output
        tel = root / f"{label}.jsonl"
        r = runner.invoke(app, ["robot", "sim", str(bundle), "--schedule", str(task_file), "--json",
                                "--telemetry-file", str(tel)])
        sim = json.loads(r.stdout) if r.stdout.strip().startswith("{") else None
        ev = sa.evaluate(sa.PACKAGED_POLICY, task, [Design.parse(spec)], 0, batch=1)[0]
        out["designs"][label] = {"bundle": bundle, "exit": r.exit_code, "output": r.output, "sim": sim, "mjx": ev,
                                 "telemetry": tel}
    return out


@pytest.mark.parametrize("label", ["d1n", "outside"])
def test_a_dogger_bundle_walks_in_robot_sim_as_far_as_the_evaluation_says(agreement, label):
    d = agreement["designs"][label]
    assert d["exit"] == 0, d["output"]
    sim, ev = d["sim"], d["mjx"]
    assert sim["stand_up_s"] == pytest.approx(2.0)  # the default ramp ran, then the policy for the whole task
    assert sim["seconds"] == pytest.approx(STEPS * 0.02, abs=0.03) and sim["run"]["trips"] == []
    assert sim["implausible"] == [] and not ev.fell
    assert ev.distance > 2.0  # MJX walks it: 0.5 m/s for 5 s
    assert sim["distance_m"] == pytest.approx(ev.distance, rel=DISTANCE_TOL)
    assert sim["path_distance_m"] >= sim["distance_m"]  # the raw path adds the sway
    assert (sim["energy_mode"], sim["distance_mode"]) == ("sampled", "floor")
    assert sim["cot_j_per_m"] == pytest.approx(ev.cot, rel=COT_TOL)  # the headlines, one definition
    assert sim["cot_j_per_m"] == pytest.approx(sim["cot_sampled_j_per_m"])
    assert sim["cot_integral_j_per_m"] > sim["cot_j_per_m"]  # the power board's integral is beside it
    assert 10.0 < sim["cot_j_per_m"] < 1000.0


def test_robot_report_gives_the_hardware_row_beside_the_evaluation(agreement):
    d = agreement["designs"]["d1n"]
    sim = d["sim"]
    r = runner.invoke(app, ["robot", "report", str(d["telemetry"]), "--distance", f"{sim['distance_m']:.3f}",
                            "--bundle", str(d["bundle"]), "--task", str(agreement["task_file"]), "--json"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.stdout)
    row, ev = rep["robot"], rep["evaluate"]
    assert row["seconds"] == pytest.approx(sim["seconds"], abs=0.05)
    assert row["distance_m"] == pytest.approx(sim["distance_m"], abs=1e-3) and row["distance_measured"]
    assert row["distance_estimate_m"] == pytest.approx(0.5 * STEPS * 0.02, rel=0.02)  # the commanded distance
    assert row["energy_board_wh"] == pytest.approx(sim["energy_wh"], rel=0.05)  # the power board's counter
    # E_mech from the motors' feedback at the 25 Hz telemetry rate, Eq. 8: the 50 Hz sampled figure
    assert row["energy_mech_telemetry_wh"] == pytest.approx(sim["mech_energy_sampled_wh"], rel=0.2)
    # E_mech as the thesis computes it on the robot (App. E): the board's E minus P_system·T
    assert row["energy_mech_wh"] == pytest.approx(row["energy_board_wh"] - 16.2 * row["seconds"] / 3600, rel=1e-6)
    assert row["cot"] == pytest.approx(row["energy_wh"] * 3600 / row["distance_m"])
    assert ev["steps"] == STEPS and ev["distance_m"] == pytest.approx(d["mjx"].distance)
    assert ev["cot"] == pytest.approx(d["mjx"].cot)
    assert rep["diff_pct"]["cot"] == pytest.approx(100 * (row["cot"] - ev["cot"]) / ev["cot"])
    # on the evaluation's accounting (E_mech from the feedback + P_system·T) the row agrees with MJX;
    # the power board measures the integral of the motors' power, more than the end-of-period samples
    assert row["cot_model"] == pytest.approx(ev["cot"], rel=COT_TOL)
    assert row["energy_board_wh"] > row["energy_model_wh"]
    assert rep["implausible"] == []
    text = runner.invoke(app, ["robot", "report", str(d["telemetry"]), "--distance", "2.5", "--bundle",
                               str(d["bundle"]), "--no-evaluate"])
    assert text.exit_code == 0 and has(text.output, "CoT_mech") and has(text.output, "power board")


def test_robot_report_flags_a_robot_that_did_not_move(agreement):
    d = agreement["designs"]["d1n"]
    r = runner.invoke(app, ["robot", "report", str(d["telemetry"]), "--distance", "0.05", "--bundle",
                            str(d["bundle"]), "--no-evaluate"])
    assert r.exit_code == 1 and has(r.output, "did not move")


def test_robot_report_refuses_a_file_that_is_not_telemetry(agreement, tmp_path):
    bad = tmp_path / "t.jsonl"
    bad.write_text('{"t": 0.0}\n')
    r = runner.invoke(app, ["robot", "report", str(bad), "--bundle", str(agreement["designs"]["d1n"]["bundle"])])
    assert r.exit_code == 2 and has(r.output, "not a telemetry sample")


def test_a_held_pose_stays_put_with_positive_energy(tmp_path):
    """The plant holding the start pose with the bundle's gains, no policy: it used to vibrate 3.4 m
    across the floor in 10 s and report negative E_mech (the law ran on a 4 ms old state)."""
    from codesign.bundle import deploy_params_from_spec
    from geometry import Design
    from mjcf_builder.writer import write_model_dir
    from robot.mujoco_plant import MujocoPlant
    from robot.observation import ACTUATOR_NAMES
    from robot.plant import JointTargets
    from robot.spring import spring_feedforward

    design = Design.parse(OUTSIDE)
    write_model_dir(design, tmp_path / "m", meshes=False)
    params = deploy_params_from_spec(design)
    plant = MujocoPlant(tmp_path / "m" / "scene.xml", ACTUATOR_NAMES)
    q0, x0 = plant.state().q.copy(), plant.base_position()
    v = design.as_vector()
    for _ in range(500):  # 10 s at 50 Hz
        t = JointTargets.zeros(12)
        t.position[:], t.kp[:], t.kd[:] = q0, params["control"]["kp"], params["control"]["kd"]
        t.torque[:] = np.clip(spring_feedforward(np, plant.state().q, v[3], v[4], 1.0, 4180.0), -12, 12)
        plant.apply(t)
        plant.step(0.02)
    m = plant.metrics()
    assert np.linalg.norm(plant.base_position()[:2] - x0[:2]) < 0.02
    assert m.mech_energy_j > 0 and m.mech_energy_sampled_j > 0
    assert np.abs(plant.state().qd).max() < 0.05  # still: no limit cycle
