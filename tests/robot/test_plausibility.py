"""Implausible walking results are flagged (robot.plausibility), and `robot sim` exits 1 on one."""

import math

import pytest
from typer.testing import CliRunner

from robot.plausibility import commanded_distance, implausible

runner = CliRunner()


def test_commanded_distance_integrates_the_planar_speed():
    cmds = [(0.3, 0.4, 0.9)] * 50 + [(0.0, 0.0, 1.0)] * 50  # 0.5 m/s for 1 s, then turning on the spot
    assert commanded_distance(cmds, 0.02) == pytest.approx(0.5)


@pytest.mark.parametrize("kwargs, words", [
    ({"distance_m": 0.016, "commanded_m": 30.0, "cot": 132030.0}, ["did not move", "outside the plausible"]),
    ({"distance_m": 9.0, "commanded_m": 3.0, "cot": 40.0}, ["sliding"]),
    ({"distance_m": 7.5, "commanded_m": 7.5, "cot": 60.0, "mech_energy_j": -42.7}, ["negative mechanical"]),
    ({"distance_m": 7.5, "commanded_m": 7.5, "cot": 60.0, "fell": True}, ["fell"]),
    ({"distance_m": 7.5, "commanded_m": 7.5, "cot": 200.0, "reference_cot": 100.0}, ["2.00x the evaluation"]),
])
def test_implausible_results_are_named(kwargs, words):
    reasons = " ".join(implausible(**kwargs))
    for w in words:
        assert w in reasons


def test_a_walking_result_passes_and_short_runs_are_not_judged():
    assert implausible(distance_m=7.4, commanded_m=7.5, cot=128.0, mech_energy_j=500.0, reference_cot=130.0) == []
    assert implausible(distance_m=0.0, commanded_m=0.2, cot=math.inf) == []  # 0.2 m commanded: too short to judge
    assert implausible(distance_m=0.0, commanded_m=None, cot=math.inf) == []  # a TCP stream: unknown


def test_robot_sim_exits_1_when_the_robot_does_not_follow_its_commands(make_bundle, tmp_path):
    """The test bundle's random policy does not walk: 1.5 m commanded, a few cm walked."""
    from codesign.cli import app

    sched = tmp_path / "s.toml"
    sched.write_text("[[schedule]]\nt = 0\nvx = 0.5\nvy = 0\nyaw = 0\n[[schedule]]\nt = 3.0\nvx = 0\nvy = 0\nyaw = 0\n")
    r = runner.invoke(app, ["robot", "sim", str(make_bundle()), "--schedule", str(sched)])
    assert r.exit_code == 1, r.output
    flat = "".join(r.output.split())
    assert "implausible" in flat and "didnotmove" in flat
    r = runner.invoke(app, ["robot", "sim", str(make_bundle("b2")), "--schedule", str(sched), "--json"])
    assert r.exit_code == 1 and '"implausible": [' in r.stdout and "did not move" in r.stdout
