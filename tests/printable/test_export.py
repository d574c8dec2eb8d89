import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from geometry import Design, default_spec
from geometry.space import default_space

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
    assert manifest["design_space"] == {"name": "thesis", "sha256": default_space().sha256,
                                        "file": "geometry/spaces/thesis.toml"}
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
    with pytest.raises(PrintabilityError, match=r"thigh: printer bed failed: 159\.6 × 40\.0 × 10\.0 mm lying on its "
                                                r"largest face does not fit .* 100 × 100 × 100 mm"):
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


# ----- print-ready output (issue 19) ---------------------------------------------------------------

def _bed():
    return np.asarray(default_spec().printer_bed_mm)


def test_parts_lie_on_their_largest_face_centred_on_the_bed(exported):
    out, manifest, _ = exported
    bed = _bed()
    thickness = {"thigh": 10.0, "shank": 10.0, "foot": 8.0, "parallel_bar": 5.0, "knee_rod": 5.0,
                 "knee_crank": 6.0, "spring_wheel": 6.0, "wire_clamp": 6.0, "foot_pad": 14.0}
    for p in manifest["parts"]:
        mesh = trimesh.load(out / p["files"]["stl"]["path"])
        lo, hi = mesh.bounds
        assert lo[2] == pytest.approx(0.0, abs=1e-6) and hi[2] == pytest.approx(thickness[p["name"]], abs=1e-3)
        assert (lo[:2] + hi[:2]) / 2 == pytest.approx(bed[:2] / 2, abs=1e-4)  # centred (STL is float32)
        on_bed = (np.abs(mesh.triangles_center[:, 2]) < 1e-5) & (mesh.face_normals[:, 2] < -0.999)
        assert mesh.area_faces[on_bed].sum() == pytest.approx(p["print"]["bed_face_area_mm2"], rel=1e-5)
        # The face on the bed is the largest flat face: the profile (or the ring of the pad/wheel).
        assert mesh.area_faces[on_bed].sum() > 0.4 * mesh.area / 2 - 1e-9 or p["name"] == "foot_pad"
        # PrusaSlicer's overhang rule finds the wheel's upper flange, a 2 mm ledge over the wire groove.
        assert p["print"]["needs_support"] is (p["name"] == "spring_wheel"), p["print"]["support"]
        assert p["files"]["stl"]["frame"] == "print" and p["files"]["step"]["frame"] == "joint"
    thigh = next(p for p in manifest["parts"] if p["name"] == "thigh")
    assert thigh["print"]["bed_face_area_mm2"] > 2000  # the issue's thigh stood on 12–30 mm²


def test_print_to_joint_transform_puts_the_holes_on_the_joint_frames(exported):
    out, manifest, _ = exported
    for p in manifest["parts"]:
        if p["name"] not in ("thigh", "shank", "parallel_bar"):
            continue
        mesh = trimesh.load(out / p["files"]["3mf"]["path"], force="mesh")
        to_joint = np.asarray(p["print"]["print_to_joint_frame_mm"])
        v = trimesh.transform_points(mesh.vertices, to_joint)
        assert v.max(0) - v.min(0) == pytest.approx(p["bbox_joint_frame_mm"], abs=1e-6)
        frame = {"thigh": "knee", "shank": "ankle", "parallel_bar": "heel_pivot"}[p["name"]]
        centre = np.asarray(p["joint_frames_mm"][frame])
        r = np.hypot(v[:, 0] - centre[0], v[:, 2] - centre[2])
        assert np.sum(np.abs(r - 5.0) < 1e-3) >= 16  # the 10 mm bearing seat rings the joint frame


def test_plates_hold_the_whole_robot_with_per_part_settings(exported):
    from printable.threemf import read_project_config, read_settings, read_volumes

    out, manifest, _ = exported
    bed = _bed()
    counts = {p["name"]: p["count"] for p in manifest["parts"]}
    material = {p["name"]: p["material"] for p in manifest["parts"]}
    on_plates = {}
    for plate in manifest["plates"]:
        path = out / plate["file"]
        settings = read_settings(path)
        volumes = read_volumes(path)
        project = read_project_config(path)
        # The plate's project config: printer, filament and print settings, so it slices as it is.
        assert project["bed_shape"] == "0x0,250x0,250x210,0x210" and project["nozzle_diameter"] == "0.4"
        assert float(project["filament_density"]) == pytest.approx(default_spec().materials[plate["material"]] / 1e3)
        assert int(project["temperature"]) >= 200 and int(project["bed_temperature"]) >= 50
        assert project["skirts"] == "0" and project["support_material"] == ("1" if plate["support"] else "0")
        assert set(volumes) == {o["name"] for o in plate["objects"]}  # one object, a volume per copy
        boxes = []
        for o in plate["objects"]:
            assert material[o["part"]] == plate["material"]
            on_plates[o["part"]] = on_plates.get(o["part"], 0) + 1
            assert o["name"] == f"{o['part']}_{o['leg']}"
            s = settings[o["name"]]
            want = "100%" if o["part"] in ("spring_wheel", "wire_clamp") else "30%"
            assert s["fill_density"] == want and s["perimeters"] == "3" and s["top_solid_layers"] == "4"
            if o["part"] == "foot_pad":
                assert float(s["perimeter_speed"]) <= 25  # TPU's own settings
            tri = volumes[o["name"]].reshape(-1, 3)
            lo, hi = tri.min(0), tri.max(0)
            assert np.all(lo[:2] >= -1e-6) and np.all(hi[:2] <= bed[:2] + 1e-6) and lo[2] == pytest.approx(0, abs=1e-6)
            assert (lo[:2] + hi[:2]) / 2 == pytest.approx(o["centre_mm"], abs=1e-4)
            for other in boxes:
                assert not (np.all(lo[:2] < other[1][:2]) and np.all(other[0][:2] < hi[:2])), o["name"]
            boxes.append((lo, hi))
        mass = sum(next(p for p in manifest["parts"] if p["name"] == o["part"])["printed_mass_g"]
                   for o in plate["objects"])
        assert plate["printed_mass_g"] == pytest.approx(mass)
    assert on_plates == counts
    listed = {p["name"]: len(p["print"]["plates"]) for p in manifest["parts"]}
    assert listed == counts
    clamp = next(p for p in manifest["parts"] if p["name"] == "wire_clamp")
    assert clamp["print"]["settings"] | {"density_g_cm3": 1.24} == {
        "material": "PLA", "density_g_cm3": 1.24, "solid": True, "layer_height_mm": 0.2, "line_width_mm": 0.45,
        "perimeters": 3, "top_bottom_layers": 4, "infill": 1.0}


def test_a_profile_per_setting_group_named_per_part(exported):
    """Parts of one material that print differently get their own profile; each profile is a whole
    PrusaSlicer config with the part's own options, and each part's 3MF carries it."""
    from printable.threemf import read_project_config

    out, manifest, _ = exported
    profile = {p["name"]: p["print"]["slicer_profile"] for p in manifest["parts"]}
    assert profile["thigh"] == profile["knee_crank"] == "prusaslicer_PETG.ini"
    assert profile["wire_clamp"] == "prusaslicer_PLA_solid.ini"
    assert profile["spring_wheel"] == "prusaslicer_PLA_solid_support.ini"
    assert profile["foot_pad"] == "prusaslicer_TPU.ini"
    assert sorted(manifest["slicer_configs"].values()) == sorted(set(profile.values()))
    assert sorted(p.name for p in out.glob("*.ini")) == sorted(set(profile.values()))
    for p in manifest["parts"]:
        ini = dict(line.split(" = ", 1) for line in (out / profile[p["name"]]).read_text().splitlines()
                   if " = " in line and not line.startswith("#"))
        for key, value in p["print"]["slicer_object_settings"].items():
            assert ini[key] == value, (p["name"], key)
        assert read_project_config(out / p["files"]["3mf"]["path"]) == ini
    tpu = dict(line.split(" = ", 1) for line in (out / "prusaslicer_TPU.ini").read_text().splitlines() if " = " in line)
    assert float(tpu["perimeter_speed"]) <= 25 and float(tpu["first_layer_speed"]) <= 25
    solid = dict(line.split(" = ", 1) for line in (out / "prusaslicer_PLA_solid.ini").read_text().splitlines()
                 if " = " in line)
    assert solid["fill_density"] == "100%" and solid["fill_pattern"] == "rectilinear"


def test_fewest_plates_the_bed_allows(exported):
    """Every material on as many plates as its footprints' area needs at least (the issue's design had
    a third PETG plate whose parts fit the second's empty strip)."""
    import math

    from printable.plates import GAP_MM, arrange, check_plate

    bed = tuple(default_spec().printer_bed_mm)
    issue = {"thigh": ("PETG", 4, (107.45, 39.98)), "shank": ("PETG", 4, (164.66, 19.98)),
             "foot": ("PETG", 4, (149.40, 18.00)), "parallel_bar": ("PETG", 4, (159.66, 14.00)),
             "knee_rod": ("PETG", 4, (92.08, 14.00)), "knee_crank": ("PETG", 4, (42.20, 39.99)),
             "foot_pad": ("TPU", 4, (39.99, 39.98)), "spring_wheel": ("PLA", 4, (21.29, 21.29)),
             "wire_clamp": ("PLA", 4, (22.6, 8.0))}
    d1star = {p["name"]: (p["material"], p["count"], tuple(p["bbox_mm"][:2])) for p in exported[1]["parts"]}
    for footprints in (issue, d1star):
        plates = arrange(footprints, bed, "test printer")
        for plate in plates:
            check_plate(plate, footprints, bed)
        for material in {m for m, _, _ in footprints.values()}:
            area = sum(np.prod(np.add(e, GAP_MM)) * c for m, c, e in footprints.values() if m == material)
            assert sum(p.material == material for p in plates) == math.ceil(area / (bed[0] * bed[1])), material
    assert [p.file for p in arrange(issue, bed, "x")] == ["plates/PETG_1.3mf", "plates/PETG_2.3mf",
                                                           "plates/PLA_1.3mf", "plates/TPU_1.3mf"]


BAD_SETTINGS = [
    ("print = 5\n", "key print must be a table [print]"),
    ("print = []\n", "key print must be a table [print]"),
    ("[[print]]\ninfill = 0.3\n", "got an array of tables [[print]]"),
    ('print = "fast"\n', "key print must be a table [print]"),
    ("[print]\nperimeters = 3.0\n", "print.perimeters = 3.0 must be an integer from 1 to 10"),
    ("[print]\ninfill = true\n", "print.infill = True must be a number from 0 to 1"),
    (b"[print]\ninfill = 0.3 # \xff\n", "not UTF-8 text (byte 0xff at offset 23)"),
]


@pytest.mark.parametrize("text, message", BAD_SETTINGS)
def test_print_settings_refusals_name_file_key_and_type(tmp_path, text, message):
    f = tmp_path / "p.toml"
    f.write_bytes(text if isinstance(text, bytes) else text.encode())
    out = tmp_path / "out"
    r = runner.invoke(app, ["export", "--design", "d1n", "--out", str(out), "--print-settings", str(f)])
    said = " ".join(r.output.split())
    assert r.exit_code == 2 and message in said and str(f) in said, said
    assert "Traceback" not in r.output and not out.exists()


def test_settings_the_geometry_cannot_realise_name_part_and_setting(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[print]\nperimeters = 10\nline_width = 0.9\n")
    out = tmp_path / "out"
    r = runner.invoke(app, ["export", "--design", "d1n", "--out", str(out), "--print-settings", str(f)])
    said = " ".join(r.output.split())
    assert r.exit_code == 2 and "thigh: print settings perimeters = 10 of line_width = 0.9 mm" in said
    assert "TopoDS" not in said and not out.exists()


def test_output_folders_existing_ones_are_written_into_read_only_ones_refused(tmp_path, monkeypatch):
    from printable.staging import check_output_dir, staged_dir

    here = tmp_path / "mnt"
    here.mkdir()
    inode = here.stat().st_ino
    monkeypatch.chdir(here)
    check_output_dir(Path("."), force=False)
    with staged_dir(Path(".")) as tmp:
        (tmp / "a.txt").write_text("new")
    assert here.stat().st_ino == inode and sorted(p.name for p in here.iterdir()) == ["a.txt"]
    with pytest.raises(RuntimeError):  # a failure leaves the folder as it was
        with staged_dir(here) as tmp:
            (tmp / "b.txt").write_text("half")
            raise RuntimeError("boom")
    assert sorted(p.name for p in here.iterdir()) == ["a.txt"]
    with staged_dir(here) as tmp:  # --force: replaced, same folder
        (tmp / "c.txt").write_text("c")
    assert here.stat().st_ino == inode and sorted(p.name for p in here.iterdir()) == ["c.txt"]
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        r = runner.invoke(app, ["export", "--design", "d1n", "--out", str(locked)])
        assert r.exit_code == 2 and "read-only" in " ".join(r.output.split())
        assert locked.exists() and locked.stat().st_mode & 0o777 == 0o555 and list(locked.iterdir()) == []
    finally:
        locked.chmod(0o755)


def test_export_help_shows_the_print_table():
    r = runner.invoke(app, ["export", "--help"], env={"COLUMNS": "200"})
    assert "[print]" in r.output


SLICER = shutil.which("prusa-slicer")


@pytest.fixture
def needs_slicer(need_tool):
    need_tool("prusa-slicer", SLICER, "Debian: apt-get install -y prusa-slicer (.ci/run installs it)")


@pytest.mark.usefixtures("needs_slicer")
def test_parts_sliced_with_the_profile_the_manifest_names(exported, tmp_path):
    """As a user runs it: `prusa-slicer --export-gcode --load <the part's profile> <part>.stl` for d1*, and
    `prusa-slicer --export-gcode <part>.3mf` (nothing else) for a random design: every part's filament
    is within 3 % of its printed mass; support material (removed after printing, not in that mass)
    comes exactly for the parts the manifest says need it. (~60 s of CPU on 2 cores.)"""
    from printable.slicer_check import compare

    rng = np.random.default_rng(19)
    random = Design(*(float(x) for x in rng.uniform(0.7, 1.3, 3).round(3)), round(float(rng.uniform(5, 50)), 1),
                    round(float(rng.uniform(0, 10)), 1))
    export_design(random, tmp_path / "random", formats=("3mf",))
    same = ("foot_pad", "knee_crank")  # the same part in every design: sliced once
    rows = compare(exported[0], SLICER) + compare(tmp_path / "random", SLICER, skip=same, fmt="3mf")
    assert len(rows) == 16 and {r["part"] for r in rows[9:]} == {r["part"] for r in rows[:9]} - set(same)
    worst = max(rows, key=lambda r: abs(r["ratio"] - 1))
    assert abs(worst["ratio"] - 1) < 0.03, worst
    for r in rows:
        assert (r["support_g"] > 0.05) is r["needs_support"], r
    wheel = next(r for r in rows if r["part"] == "spring_wheel")
    assert wheel["profile"] == "prusaslicer_PLA_solid_support.ini"


@pytest.mark.usefixtures("needs_slicer")
def test_support_need_is_what_prusaslicer_supports(exported, tmp_path):
    """Every part of d1* sliced with automatic supports forced on: PrusaSlicer supports exactly the
    parts the manifest says need support, and the foot pad too once its layers are 0.3 mm (its 45°
    chamfer then steps 0.3 mm a layer, more than half the 0.45 mm perimeter). (~30 s.)"""
    import subprocess

    from printable.slicer_check import read_gcode

    out, manifest, _ = exported
    said = {}
    for p in manifest["parts"]:
        gcode = tmp_path / f"{p['name']}.gcode"
        run = subprocess.run([SLICER, "--export-gcode", "--load", str(out / p["print"]["slicer_profile"]),
                              "--support-material", "--support-material-auto", "-o", str(gcode),
                              str(out / p["files"]["stl"]["path"])], capture_output=True, text=True, timeout=300)
        assert run.returncode == 0, run.stderr[-300:]
        said[p["name"]] = read_gcode(gcode).support_grams(p["print"]["settings"]["density_g_cm3"]) > 0.01
    assert said == {p["name"]: p["print"]["needs_support"] for p in manifest["parts"]}
    assert [n for n, s in said.items() if s] == ["spring_wheel"]
    f = tmp_path / "coarse.toml"
    f.write_text("[print]\nlayer_height = 0.3\n")
    from printable.settings import load_print_settings

    coarse = export_design(Design.named("d1n"), tmp_path / "coarse", formats=("stl",),
                           settings=load_print_settings(f))
    pad = next(p for p in coarse["parts"] if p["name"] == "foot_pad")
    assert pad["print"]["needs_support"] and pad["print"]["slicer_profile"] == "prusaslicer_TPU_support.ini"
    gcode = tmp_path / "pad.gcode"
    subprocess.run([SLICER, "--export-gcode", "--load", str(tmp_path / "coarse" / pad["print"]["slicer_profile"]),
                    "-o", str(gcode), str(tmp_path / "coarse" / "foot_pad.stl")], capture_output=True, timeout=300)
    assert read_gcode(gcode).support_grams(1.21) > 0.01


@pytest.mark.usefixtures("needs_slicer")
def test_plates_slice_with_nothing_else_and_keep_their_layout(exported):
    """`prusa-slicer --export-gcode plates/<plate>.3mf`, nothing else: exit 0 (the 3MF has its bed,
    nozzle, filament and settings), every extrusion of the parts on the footprints the manifest gives
    (PrusaSlicer kept the layout), and the parts' filament within 3 % of their manifest masses.
    (~60 s on 2 cores.)"""
    from printable.slicer_check import compare_plates

    rows = compare_plates(exported[0], SLICER)
    assert [r["part"] for r in rows] == ["plates/PETG_1.3mf", "plates/PETG_2.3mf", "plates/PLA_1.3mf",
                                         "plates/TPU_1.3mf"]
    for r in rows:
        assert r["extrusions"] > 1000 and r["off_footprint"] == 0, r
        assert abs(r["ratio"] - 1) < 0.03, r
        assert (r["support_g"] > 0.05) is r["needs_support"] is (r["material"] == "PLA"), r
