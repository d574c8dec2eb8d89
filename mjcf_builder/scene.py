"""Floor, light and camera around the robot: what `scene*.xml` adds to `dogger.xml`."""

from __future__ import annotations

import mujoco

from mjcf_builder import names


def add_scene(spec: mujoco.MjSpec, *, friction: float = 1.0) -> mujoco.MjSpec:
    """Add a checker floor that only the feet touch, a light and a tracking camera, in place."""
    tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=512, height=512,
                           rgb1=[0.82, 0.84, 0.86], rgb2=[0.7, 0.72, 0.75])
    mat = spec.add_material(name="grid", texrepeat=[8, 8], reflectance=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    spec.worldbody.add_geom(name=names.FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                            material="grid", contype=0, conaffinity=1, condim=3,
                            friction=[friction, 0.02, 0.01])
    spec.worldbody.add_light(name="sun", pos=[0, 0, 3], dir=[0, 0, -1],
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL)
    torso = spec.body(names.TORSO)
    torso.add_camera(name="track", pos=[0.0, -1.1, 0.35], xyaxes=[1, 0, 0, 0, 0.3, 1],
                     mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM)
    return spec
