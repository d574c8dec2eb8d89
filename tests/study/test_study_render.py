"""Offscreen renders in a child process, and the refusal that the report shows when none works."""

from __future__ import annotations

import pytest

from codesign.study.render import render_all, write_png

pytest.importorskip("mujoco")

SCENE = """<mujoco><worldbody><light pos="0 0 3"/><geom type="plane" size="1 1 0.1"/>
<body pos="0 0 0.2"><freejoint/><geom type="box" size="0.1 0.05 0.03" rgba="0.2 0.3 0.8 1"/></body>
</worldbody></mujoco>"""


def job(tmp_path):
    (tmp_path / "scene.xml").write_text(SCENE)
    frames = [[0, 0, 0.2, 1, 0, 0, 0], [0.1, 0, 0.2, 1, 0, 0, 0]]
    return {"items": [{"scene": str(tmp_path / "scene.xml"), "frames": frames,
                       "out": str(tmp_path / "out.png"), "width": 64, "height": 48}]}


def test_a_backend_that_does_not_exist_is_reported_not_raised(tmp_path, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "no-such-backend")
    backend, errors = render_all(job(tmp_path), tmp_path / "job.json", timeout_s=120)
    assert backend is None and len(errors) == 1 and errors[0].startswith("MUJOCO_GL=no-such-backend: ")
    assert not (tmp_path / "out.png").exists()


def test_frames_are_tiled_into_one_png(tmp_path, monkeypatch, need_tool):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    backend, errors = render_all(job(tmp_path), tmp_path / "job.json", timeout_s=120)
    need_tool("offscreen-gl", backend, f"no offscreen OpenGL backend works here: {errors}")
    from PIL import Image

    with Image.open(tmp_path / "out.png") as im:
        assert im.size == (2 * 64 + 4, 48) and im.mode == "RGB"


def test_write_png_is_a_valid_png(tmp_path):
    import numpy as np
    from PIL import Image

    rgb = np.zeros((5, 7, 3), dtype=np.uint8)
    rgb[2, 3] = (255, 10, 20)
    write_png(tmp_path / "x.png", rgb)
    with Image.open(tmp_path / "x.png") as im:
        assert im.size == (7, 5) and im.getpixel((3, 2)) == (255, 10, 20)
