"""The scene's light follows the robot: its shadow is under the robot wherever it has walked."""

from __future__ import annotations

import os

import pytest

mujoco = pytest.importorskip("mujoco")


# Run in a child process: MuJoCo picks its OpenGL backend (MUJOCO_GL) when first imported.
_CHILD = """
import json, sys
import mujoco, numpy as np
model = mujoco.MjModel.from_xml_path(sys.argv[1]); data = mujoco.MjData(model)
renderer = mujoco.Renderer(model, 240, 320)
cam = mujoco.MjvCamera(); cam.distance, cam.elevation, cam.azimuth = 1.6, -30.0, 90.0
out = {}
for x in (0.0, 1.0, 3.0, 10.0):
    shots = []
    for shadow in (1, 0):
        mujoco.mj_resetDataKeyframe(model, data, 0); data.qpos[0] += x; mujoco.mj_forward(model, data)
        model.light_castshadow[0] = shadow; cam.lookat[:] = data.qpos[:3]
        renderer.update_scene(data, camera=cam); shots.append(renderer.render().astype(np.float64))
    out[x] = float(np.abs(shots[0] - shots[1]).mean())
print(json.dumps(out))
"""


def _shadow_effects(scene) -> dict[float, float] | str:
    """Mean pixel change that switching the light's shadow on makes, the robot moved x m forward and
    seen from 1.6 m by a camera following it; or why no offscreen render works here."""
    import json
    import subprocess
    import sys

    run = subprocess.run([sys.executable, "-c", _CHILD, str(scene)], capture_output=True, text=True, timeout=300,
                         env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
    if run.returncode != 0:
        return run.stderr.strip().splitlines()[-1] if run.stderr.strip() else f"exit {run.returncode}"
    return {float(k): v for k, v in json.loads(run.stdout).items()}


def test_the_light_and_its_shadow_follow_the_robot(tmp_path, need_tool):
    from geometry import Design
    from mjcf_builder.writer import write_model_dir

    write_model_dir(Design.named("d1star"), tmp_path / "m")
    model = mujoco.MjModel.from_xml_path(str(tmp_path / "m" / "scene.xml"))
    data = mujoco.MjData(model)
    assert model.light_mode[0] == mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)
    start = data.light_xpos[0].copy()
    data.qpos[0] += 3.0
    mujoco.mj_forward(model, data)
    assert data.light_xpos[0] - start == pytest.approx([3.0, 0.0, 0.0], abs=1e-9)
    effects = _shadow_effects(tmp_path / "m" / "scene.xml")
    need_tool("offscreen-gl", not isinstance(effects, str), f"no offscreen OpenGL backend: {effects}")
    assert effects[0.0] > 1.0  # the shadow is visible at the origin
    for x in (1.0, 3.0, 10.0):  # a fixed light's shadow box ends about 0.6 m from the origin (0.1 there)
        assert effects[x] == pytest.approx(effects[0.0], rel=0.1), x
