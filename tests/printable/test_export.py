import dataclasses
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from geometry import Design, default_spec

trimesh = pytest.importorskip("trimesh")
pytest.importorskip("cadquery")

from codesign.cli import app  # noqa: E402
from printable.checks import PrintabilityError, design_checks  # noqa: E402
from printable.export import export_design  # noqa: E402

runner = CliRunner()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("x") / "d1star"
    result = runner.invoke(app, ["export", "--design", "d1star", "--out", str(out)])
    assert result.exit_code == 0, result.output
    return out, json.loads((out / "manifest.json").read_text()), result.output


def test_export_round_trip(exported):
    out, manifest, stdout = exported
    assert manifest["robot_spec_sha256"] == default_spec().sha256
    assert manifest["design"]["foot_scale"] == 1.28
    names = {p["name"] for p in manifest["parts"]}
    assert names == {"thigh", "shank", "foot", "foot_pad", "parallel_bar", "knee_rod", "knee_crank",
                     "spring_wheel", "wire_clamp"}
    for p in manifest["parts"]:
        assert p["count"] == 4
        mesh = trimesh.load(out / p["files"]["stl"]["path"])
        assert mesh.is_watertight
        assert mesh.volume == pytest.approx(p["volume_mm3"], rel=5e-3)
        assert (out / p["files"]["step"]["path"]).read_text().startswith("ISO-10303-21")
        assert (out / p["files"]["3mf"]["path"]).stat().st_size > 0
        assert 0 < p["printed_mass_g"] < p["solid_mass_g"] + 1e-9
    assert "robot mass" in stdout and "thigh" in stdout
    assert manifest["mass"]["total_kg"] == pytest.approx(6.58, abs=0.05)


def test_no_spring_means_no_wheel_or_clamp(tmp_path):
    m = export_design(Design.named("d1n"), tmp_path / "d1n", formats=("stl",))
    assert {p["name"] for p in m["parts"]}.isdisjoint({"spring_wheel", "wire_clamp"})
    assert m["mass"]["total_kg"] == pytest.approx(6.5, abs=0.3)
    assert sorted(p.name for p in (tmp_path / "d1n").iterdir())[0] == "foot.stl"


@pytest.mark.parametrize("args, message", [
    (["--design", "1.4,1,1,0,0"], "thigh_scale (λ1) = 1.4 is out of range"),
    (["--design", "1,1,nan,0,0"], "not finite"),
    (["--design", "1,1,1,0"], "5 values"),
    (["--design", "d9"], "unknown design"),
    (["--design", "d1n", "--format", "obj"], "allowed formats"),
])
def test_cli_refusals_write_nothing(tmp_path, args, message):
    out = tmp_path / "out"
    result = runner.invoke(app, ["export", "--out", str(out), *args])
    assert result.exit_code == 2
    assert message in " ".join(result.output.split())
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_malformed_toml_unwritable_and_non_empty_outputs(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[design\n")
    said = lambda r: " ".join(r.output.split())  # noqa: E731  (the console wraps long paths)
    r = runner.invoke(app, ["export", "--design", str(bad), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "malformed TOML" in said(r)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = runner.invoke(app, ["export", "--design", "d1n", "--out", str(blocker / "sub")])
    assert r.exit_code == 2 and "is a file, not a directory" in said(r)
    full = tmp_path / "full"
    full.mkdir()
    (full / "keep.txt").write_text("mine")
    r = runner.invoke(app, ["export", "--design", "d1n", "--out", str(full)])
    assert r.exit_code == 2 and "--force" in said(r)
    assert [p.name for p in full.iterdir()] == ["keep.txt"]


def test_failed_check_leaves_no_directory(tmp_path):
    small_bed = dataclasses.replace(default_spec(), printer_bed_mm=(100.0, 100.0, 100.0))
    with pytest.raises(PrintabilityError, match="thigh: printer bed failed"):
        export_design(Design.named("d2star"), tmp_path / "out", spec=small_bed)
    assert list(tmp_path.iterdir()) == []


def test_kinematic_checks_at_the_box_corners():
    spec = default_spec()
    results = {r.check: r for r in design_checks(Design(1.3, 1.3, 1.3, 50, 10), spec)}
    assert 0 < results["front/rear leg clearance"].value - spec.leg_clearance * 1e3 < 10  # binding near 1.30
    assert design_checks(Design(0.7, 0.7, 0.7, 0, 0), spec)[0].value == pytest.approx(30.0)
    close_hips = dataclasses.replace(spec, hip_x=0.15)
    with pytest.raises(PrintabilityError, match="front/rear leg collision"):
        design_checks(Design(1.3, 1.3, 1.3, 0, 0), close_hips)
    long_bar = dataclasses.replace(spec, bar_offset=0.05)
    with pytest.raises(PrintabilityError, match="thigh: linkage clear of the motor axis"):
        design_checks(Design(0.7, 1.0, 1.0, 0, 0), long_bar)
    assert np.isfinite(results["transmission angle"].value)
