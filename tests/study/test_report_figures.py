"""The study report as a figure source: local links only, print-size figures, provenance that matches
the files, the design-space flags, per-axis tracking, and renders of a design that walks."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from codesign.study.report import (at_bounds, commanded_axes, commanded_path, local_links, path_length,
                                   pick_times, smooth, torso_displacement, walk_frames)
from codesign.study.state import sha256_file

pytest.importorskip("matplotlib")


def test_the_report_links_only_its_own_files_and_prints_no_absolute_path(smoke_study):
    report = smoke_study["dir"] / "report"
    page = (report / "index.html").read_text()
    links = local_links(page)
    assert len(links) >= 9  # one task: 7 figures, the GIF, provenance.json
    for link in links:
        assert "://" not in link and not link.startswith("/") and ".." not in link, link
        assert (report / link).is_file(), link
    assert str(smoke_study["dir"]) not in page and not re.search(r"(?<![\w.])/(tmp|work|home|root)/", page)
    assert "Design space" in page and "Provenance" in page


def test_every_figure_is_at_least_1600_px_wide_and_walking_has_a_gif(smoke_study):
    from PIL import Image

    report = smoke_study["dir"] / "report"
    pngs = sorted(report.glob("*.png"))
    assert len(pngs) >= 7
    for p in pngs:
        with Image.open(p) as im:
            assert im.width >= 1600, (p.name, im.size)
    info = json.loads((smoke_study["dir"] / "stages.json").read_text())["stages"]["report"]["info"]
    if info["render_backend"] is not None:
        with Image.open(report / "render_task1_walking.gif") as im:
            assert im.n_frames >= 2
        assert len(info["renders"]["task1"]["frame_times_s"]) == 5


def test_provenance_hashes_match_the_files_and_stages_json(smoke_study):
    root = smoke_study["dir"]
    rows = json.loads((root / "report" / "provenance.json").read_text())
    files = {r["file"] for r in rows}
    assert {"select/task1.db", "select/task1.json", "evaluate/task1.json", "policy/policy.json"} <= files
    record = json.loads((root / "stages.json").read_text())["stages"]
    for r in rows:
        assert r["sha256"] == sha256_file(root / r["file"])
        stage, rel = r["file"].split("/", 1)
        assert r["matches_stages_json"] is (record[stage]["files"][rel] == r["sha256"])
        if stage in ("select", "evaluate"):
            assert r["matches_stages_json"] is True, r


def test_a_parameter_within_2_percent_of_a_bound_is_flagged():
    # the paper study's task-1 pick: λ1 = 1.293 is 1.2 % of its range below the upper bound 1.3, λ2 = 0.7018
    # 0.3 % above the lower bound 0.7
    assert at_bounds([1.293, 0.7018, 0.9726, 23.14, 3.99]) == [("thigh_scale", "upper", 1.293, 1.3),
                                                               ("shank_scale", "lower", 0.7018, 0.7)]
    assert at_bounds([1.25, 0.75, 1.0, 25.0, 5.0]) == []  # 8 % from the bounds
    assert at_bounds([1.295, 1.0, 1.0, 49.5, 0.1]) == [("thigh_scale", "upper", 1.295, 1.3),
                                                       ("wheel_diameter_mm", "upper", 49.5, 50.0),
                                                       ("spring_offset_mm", "lower", 0.1, 0.0)]
    assert at_bounds([0.8, 0.8, 0.8, 25.0, 5.0]) == []


def test_tracking_panels_follow_the_commanded_axes_and_smooth_over_a_second():
    from codesign.task import load_task

    assert commanded_axes(load_task("task1").commands(0)) == [0]
    assert commanded_axes(load_task("task2").commands(0)) == [0, 1, 2]
    x = np.array([[0.0, 0.0, 3.0, 0.0, 0.0]])
    assert smooth(x, 3)[0].tolist() == pytest.approx([0.0, 1.0, 1.0, 1.0, 0.0])
    assert smooth(x, 1)[0].tolist() == x[0].tolist()


def test_a_walking_design_is_displaced_by_the_commanded_distance(packaged_d1n):
    """The frames the report renders: d1n under the packaged policy in the robot runtime: the 2 s
    stand-up ramp, then task 1's first 6 s (0.5 m/s forward; the schedule starts when the ramp ends):
    6 s of walking ask for 3 m."""
    from codesign.task import load_task

    _, _, bundle = packaged_d1n
    task = load_task("task1")
    cmds = task.commands(0)
    assert np.allclose(cmds[:300], [0.5, 0.0, 0.0])
    standing, frames, times, sim, err = walk_frames(Path(bundle.model_path).parents[1], cmds, task.control_dt, 6.0)
    ramp = bundle.config.control.stand_up_s
    assert ramp == 2.0 and err == "" and times[-1] == pytest.approx(ramp + 6.0, abs=0.05)
    picks = pick_times(times, ramp, 5)
    assert [round(float(times[i]), 1) for i in picks] == [2.0, 3.5, 5.0, 6.5, 8.0]
    moved = torso_displacement(frames, picks[0], picks[-1])
    asked = commanded_path(cmds, task.control_dt, 0.0, 6.0)
    assert asked == pytest.approx(3.0)
    assert 0.6 * asked < moved < 1.2 * asked, moved
    assert moved <= path_length(frames, picks) < 1.3 * asked
    assert sim["distance_m"] > moved  # the run's path includes the ramp's settling


def _scalars(folder: Path) -> dict[str, list[float]]:
    import struct

    event_pb2 = pytest.importorskip("tensorboardX.proto.event_pb2")
    out: dict[str, list[float]] = {}
    for path in folder.rglob("events.out.tfevents.*"):
        data, offset = path.read_bytes(), 0
        while offset < len(data):
            (length,) = struct.unpack_from("<Q", data, offset)
            event = event_pb2.Event.FromString(data[offset + 12: offset + 12 + length])
            offset += 12 + length + 4
            for value in event.summary.value:
                out.setdefault(value.tag, []).append(value.simple_value)
    return out


def test_the_smoke_preset_writes_tensorboard_tags_that_carry_units(smoke_study):
    """`dogger train` (here the smoke study's policy stage) logs to DIR/tb for every preset."""
    from codesign.ppo.logger import tensorboard_tag

    scalars = _scalars(smoke_study["dir"] / "policy" / "tb")
    assert {"env/power_motor_W", "env/forward_velocity_m_per_s", "episode/length_steps", "perf/env_steps_per_s",
            "perf/iteration_s", "reward/torques"} <= set(scalars)
    assert not any(t in scalars for t in ("reward/power_mech", "reward/power_motor", "perf/steps_per_s"))
    power = scalars["env/power_motor_W"]
    assert all(0.0 < p < 12 * 150.0 for p in power)  # 12 motors, watts
    assert tensorboard_tag("eval/reward/power_motor") == "eval/env/power_motor_W"
    assert tensorboard_tag("loss/policy") == "loss/policy"
