"""`dogger view`: opens at the home keyframe, stands, walks under a policy, refuses bad input (offscreen)."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

pytest.importorskip("mujoco")

from codesign.cli import app  # noqa: E402
from codesign.cli.view_cmds import has_display, resolve, run_offscreen  # noqa: E402



@pytest.fixture
def walker(packaged_d1n):
    """d1n with the packaged universal policy, as `dogger view d1n --policy ...` builds it (tests/conftest.py)."""
    return packaged_d1n


def _one_line(output: str) -> str:
    return " ".join(output.split())


def test_without_a_policy_it_opens_at_home_and_stands(tmp_path):
    scene, bundle = resolve("d2star", None, tmp_path)
    assert bundle is None and scene.name == "scene.xml"
    r = run_offscreen(scene, None, seconds=5.0)
    assert np.allclose(r.start_qpos, r.home_qpos)  # not the model's default pose
    assert r.seconds == pytest.approx(5.0, abs=0.05)
    assert r.torso_height_m > 0.15 and max(abs(x) for x in r.displacement_m) < 0.05


def test_with_a_policy_it_walks_forward_under_a_forward_command(walker):
    _, scene, bundle = walker
    r = run_offscreen(scene, bundle, seconds=5.0, vx=0.5)
    assert np.allclose(r.start_qpos, r.home_qpos)
    assert r.torso_height_m > 0.15
    # 3 s of walking after the 2 s stand-up ramp at 0.5 m/s: 1.5 m asked
    assert 0.6 < r.displacement_m[0] < 2.0 and abs(r.displacement_m[1]) < 0.5


def test_bad_input_is_one_line_and_exit_2(walker, tmp_path):
    work, _, bundle = walker
    runner = CliRunner()
    r = runner.invoke(app, ["view", "d9x"])
    assert r.exit_code == 2 and "unknown design 'd9x'" in _one_line(r.output)
    # a bundle built for d1n is not a policy for d2star
    r = runner.invoke(app, ["view", "d2star", "--policy", str(work / "bundle")])
    assert r.exit_code == 2 and "is built for design 1, 1, 1, 0, 0" in _one_line(r.output)
    # a policy for another observation layout: the bundle's ONNX takes 100 inputs, the runtime gives 540
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    from codesign.bundle import write_manifest

    wrong = tmp_path / "wrong"
    shutil.copytree(work / "bundle", wrong)
    graph = helper.make_graph(
        [helper.make_node("Gemm", ["obs", "w", "b"], ["y"]), helper.make_node("Tanh", ["y"], ["action"])], "g",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["N", 100])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["N", 12])],
        [numpy_helper.from_array(np.zeros((100, 12), np.float32), "w"),
         numpy_helper.from_array(np.zeros(12, np.float32), "b")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    (wrong / "policy.onnx").write_bytes(model.SerializeToString())
    write_manifest(wrong, bundle.config)
    r = runner.invoke(app, ["view", str(wrong)])
    assert r.exit_code == 2 and "(the observation layout)" in _one_line(r.output)
    assert len(r.output.strip().splitlines()) <= 3  # one line, wrapped by the console at most


def test_no_display_says_so_and_falls_back_to_a_video(tmp_path, monkeypatch, need_tool):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.chdir(tmp_path)
    assert not has_display()
    r = CliRunner().invoke(app, ["view", "d1n", "--seconds", "0.3"])
    out = _one_line(r.output)
    need_tool("offscreen-gl", not (r.exit_code == 2 and "no offscreen OpenGL backend" in out), out)
    assert r.exit_code == 0, r.output
    assert "no display" in out and "running offscreen, writing view_d1n.gif" in out
    from PIL import Image

    with Image.open(tmp_path / "view_d1n.gif") as im:
        assert im.n_frames == 6 and im.size == (480, 360)  # 0.3 s at 20 frames/s
        assert _gif_ms(im) == 300  # real time: the frames' durations add up to the simulated 0.3 s
    assert "no policy: the design stands at its home keyframe" in out


def _gif_ms(im) -> int:
    total = 0
    for i in range(im.n_frames):
        im.seek(i)
        total += im.info["duration"]
    return total


def test_view_as_the_readme_writes_it_walks_offscreen_at_real_time(walker, tmp_path, monkeypatch, need_tool):
    """`dogger view --design D --policy DIR` (the README's form): offscreen it walks forward by default
    and says so, and the GIF lasts exactly the simulated seconds."""
    import re

    from PIL import Image

    work, _, _ = walker
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.chdir(tmp_path)
    r = CliRunner().invoke(app, ["view", "--design", "d1n", "--policy", str(work / "bundle"), "--seconds", "4"])
    out = _one_line(r.output)
    need_tool("offscreen-gl", not (r.exit_code == 2 and "no offscreen OpenGL backend" in out), out)
    assert r.exit_code == 0, r.output
    assert "walking forward at vx 0.50 m/s (the offscreen default" in out
    moved = float(re.search(r"moved ([+-][0-9.]+) m in x", out).group(1))
    assert moved > 0.3  # 2 s of walking after the 2 s stand-up ramp, 1 m asked
    with Image.open(tmp_path / "view_d1n.gif") as im:
        assert _gif_ms(im) == 4000 and im.n_frames >= 60
    r = CliRunner().invoke(app, ["view", "d1n", "--design", "d2n"])
    assert r.exit_code == 2 and "give the design once" in _one_line(r.output)
    r = CliRunner().invoke(app, ["view"])
    assert r.exit_code == 2 and "give a design to view" in _one_line(r.output)


def test_gif_durations_add_up_to_the_simulated_time():
    from codesign.study.render import gif_durations_ms

    times = [0.0, 0.06, 0.1, 0.16, 0.2, 0.26]  # a 20 ms control step sampled every 50 ms
    assert gif_durations_ms(times, 0.3) == [60, 40, 60, 40, 60, 40]
    assert sum(gif_durations_ms(list(np.arange(84) * 0.06), 5.04)) == 5040
    with pytest.raises(ValueError, match="browsers show frames under 20 ms"):
        gif_durations_ms([0.0, 0.001], 0.1)
