"""`dogger urdf --package NAME`: a ROS 2 package folder whose README is true for it."""

from __future__ import annotations

import shutil
import subprocess
import xml.etree.ElementTree as ET

import pytest
from typer.testing import CliRunner

yourdfpy = pytest.importorskip("yourdfpy")
pytest.importorskip("cadquery")

from codesign.cli import app  # noqa: E402

PACKAGE = "dogger_description"


@pytest.fixture(scope="module")
def package(tmp_path_factory):
    out = tmp_path_factory.mktemp("ros") / "src" / PACKAGE
    r = CliRunner().invoke(app, ["urdf", "--design", "d1star", "--out", str(out), "--package", PACKAGE])
    assert r.exit_code == 0, r.output
    return out


def test_package_manifest_is_what_colcon_reads(package):
    assert sorted(p.name for p in package.iterdir()) == ["CMakeLists.txt", "README.md", "dogger.urdf", "meshes",
                                                          "package.xml"]
    root = ET.parse(package / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == PACKAGE and root.findtext("license") == "Apache-2.0"
    assert root.findtext("buildtool_depend") == "ament_cmake" and root.findtext("export/build_type") == "ament_cmake"
    cmake = (package / "CMakeLists.txt").read_text()
    assert f"project({PACKAGE})" in cmake and "ament_package()" in cmake
    assert "install(DIRECTORY meshes DESTINATION share/${PROJECT_NAME})" in cmake
    catkin_pkg = pytest.importorskip("catkin_pkg.package")  # the parser colcon's ROS support uses
    parsed = catkin_pkg.parse_package(str(package))
    parsed.validate()
    assert parsed.name == PACKAGE and parsed.package_format == 3
    assert parsed.get_build_type() == "ament_cmake"


def test_meshes_are_package_paths_that_resolve_and_mujoco_refuses_them(package):
    root = ET.parse(package / "dogger.urdf").getroot()
    meshes = sorted({m.get("filename") for m in root.iter("mesh")})
    assert len(meshes) == 9 and all(f.startswith(f"package://{PACKAGE}/meshes/") for f in meshes)
    for f in meshes:  # package://NAME/... is this folder once installed to share/NAME
        assert (package / f.removeprefix(f"package://{PACKAGE}/")).is_file()
    robot = yourdfpy.URDF.load(str(package / "dogger.urdf"), build_scene_graph=True, load_meshes=True)
    assert robot.validate(), robot.errors
    assert len(robot.scene.geometry) >= 9  # every package:// mesh was found and read
    mujoco = pytest.importorskip("mujoco")
    with pytest.raises(ValueError, match="package:/"):  # as the README says: MuJoCo cannot load it
        mujoco.MjModel.from_xml_path(str(package / "dogger.urdf"))


def test_urdfdom_parses_the_package_urdf(package, need_tool):
    """urdfdom's check_urdf, the parser ROS's robot_state_publisher uses, reads the package's URDF."""
    exe = need_tool("check_urdf", shutil.which("check_urdf"), "Debian: apt-get install -y liburdfdom-tools")
    run = subprocess.run([exe, str(package / "dogger.urdf")], capture_output=True, text=True)
    assert run.returncode == 0 and "Successfully Parsed XML" in run.stdout, run.stderr
    assert "root Link: torso has 4 child(ren)" in run.stdout, run.stdout


def test_readme_is_true_for_the_package(package):
    readme = (package / "README.md").read_text()
    assert f"This folder is the ROS 2 package `{PACKAGE}`" in readme
    assert f"`package://{PACKAGE}/meshes/...`" in readme and "colcon build" in readme
    assert "MuJoCo does not load this file" in readme
    assert "relative to this folder" not in readme and "replace `meshes/`" not in readme
    assert "mujoco.MjModel.from_xml_path" not in readme
