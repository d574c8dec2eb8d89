"""Floor, light and camera around the robot: what `scene*.xml` adds to `dogger.xml`.

The light and the camera follow the robot (the light keeps its shadows on the robot wherever it walks).

The same values build the in-memory scene (`add_scene`, used by the trainer and tests) and the
`scene.xml` file that includes `dogger.xml` (`scene_xml`), so the two cannot drift apart.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco

from mjcf_builder import names

SKY = {"rgb1": (0.62, 0.76, 0.9), "rgb2": (0.97, 0.98, 1.0), "width": 256, "height": 1536}
CHECKER = {"rgb1": (0.82, 0.84, 0.86), "rgb2": (0.7, 0.72, 0.75), "size": 512, "repeat": (8, 8)}
FLOOR_FRICTION = (1.0, 0.02, 0.01)
# A directional light casts its shadows within a box around its position (MuJoCo: the model's extent
# times visual/map shadowclip), so a fixed light leaves a robot that walked a metre without a shadow.
# "trackcom" keeps the light at its offset from the world's subtree centre of mass, the robot's (the
# floor has no mass): the light, and its shadow box, follow the robot.
SUN = {"pos": (0.0, 0.0, 3.0), "dir": (0.0, 0.0, -1.0), "mode": "trackcom"}
CAMERA = {"pos": (0.0, -1.1, 0.6), "xyaxes": (1, 0, 0, 0, 0.3, 1)}


def add_scene(spec: mujoco.MjSpec, *, friction: float = 1.0) -> mujoco.MjSpec:
    """Add a checker floor (the robot geoms with contype 1 touch it), a light and a tracking camera, in place."""
    tex = spec.add_texture(name="grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                           builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=CHECKER["size"],
                           height=CHECKER["size"], rgb1=list(CHECKER["rgb1"]), rgb2=list(CHECKER["rgb2"]))
    mat = spec.add_material(name="grid", texrepeat=list(CHECKER["repeat"]), reflectance=0.1)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    spec.worldbody.add_geom(name=names.FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                            material="grid", contype=0, conaffinity=1, condim=3,
                            friction=[friction, *FLOOR_FRICTION[1:]])
    spec.worldbody.add_light(name="sun", pos=list(SUN["pos"]), dir=list(SUN["dir"]),
                             type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM,
                             castshadow=True)
    spec.worldbody.add_camera(name="track", pos=list(CAMERA["pos"]), xyaxes=list(CAMERA["xyaxes"]),
                              mode=mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODYCOM, targetbody=names.TORSO)
    return spec


def _fmt(values) -> str:
    return " ".join(f"{v:g}" for v in values)


def scene_xml(robot_file: str, model_name: str = "dogger scene") -> str:
    """A scene file that includes `robot_file` and adds the same floor, light and camera, and a sky
    (a gradient skybox: for the viewer and renders only, so the training scene carries no texture)."""
    root = ET.Element("mujoco", model=model_name)
    ET.SubElement(root, "include", file=robot_file)
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture", name="sky", type="skybox", builtin="gradient", rgb1=_fmt(SKY["rgb1"]),
                  rgb2=_fmt(SKY["rgb2"]), width=str(SKY["width"]), height=str(SKY["height"]))
    ET.SubElement(asset, "texture", name="grid", type="2d", builtin="checker", width=str(CHECKER["size"]),
                  height=str(CHECKER["size"]), rgb1=_fmt(CHECKER["rgb1"]), rgb2=_fmt(CHECKER["rgb2"]))
    ET.SubElement(asset, "material", name="grid", texture="grid", texrepeat=_fmt(CHECKER["repeat"]),
                  reflectance="0.1")
    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "geom", name=names.FLOOR, type="plane", size="0 0 0.05", material="grid",
                  contype="0", conaffinity="1", condim="3", friction=_fmt(FLOOR_FRICTION))
    ET.SubElement(world, "light", name="sun", pos=_fmt(SUN["pos"]), dir=_fmt(SUN["dir"]), type="directional",
                  mode=SUN["mode"], castshadow="true")
    ET.SubElement(world, "camera", name="track", pos=_fmt(CAMERA["pos"]), xyaxes=_fmt(CAMERA["xyaxes"]),
                  mode="targetbodycom", target=names.TORSO)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="unicode") + "\n"
