"""`dogger inertia-check`: CAD solids, meshes and the MJCF agree per body; a user's CAD URDF and weighed
parts are set beside them; bad input is refused with exit 2, out-of-tolerance bodies exit 1."""

import json
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from typer.testing import CliRunner

from codesign.cli import app
from geometry import Design
from geometry.massprops import Moments
from geometry.parts import leg_parts
from mjcf_builder import names
from mjcf_builder.inertia_check import (
    InputError, cad_parts, composed_bodies, mjcf_bodies, read_weighed,
)
from mjcf_builder.urdf import URDF_FILE, rpy_from_matrix, write_urdf_dir

D1STAR = Design.named("d1star")
runner = CliRunner()
WIDE = {"COLUMNS": "220"}


def has(output: str, text: str) -> bool:
    return "".join(text.split()) in "".join(output.split())


def invoke(*args: str):
    return runner.invoke(app, ["inertia-check", "--design", "d1star", *args], env=WIDE)


@pytest.fixture(scope="module")
def our_urdf(tmp_path_factory):
    out = tmp_path_factory.mktemp("own") / "d1star"
    write_urdf_dir(D1STAR, out, meshes=False)
    return out / URDF_FILE


def test_composition_is_the_model_builders(tmp_path):
    """Fed the mass-table parts, the composition used for CAD and mesh gives the MJCF bodies exactly."""
    for design in (Design.named("d1n"), D1STAR):
        table = {n: p.moments for n, p in leg_parts(design).items()}
        ours, mjcf = composed_bodies(table, design), mjcf_bodies(design)
        assert set(ours) == set(mjcf)
        for body, p in mjcf.items():
            assert abs(ours[body].mass - p.mass) < 1e-12 * p.mass
            assert np.abs(ours[body].com - p.com).max() < 1e-12
            assert np.abs(ours[body].inertia - p.inertia).max() < 1e-9 * np.abs(p.inertia).max()


def test_d1star_passes_with_cad_mesh_and_mjcf_side_by_side():
    result = invoke()
    assert result.exit_code == 0, result.output
    for text in ("FL_thigh", "FL_knee_rod", "torso", "FL_hip", "(robot total)", "mesh", "MJCF",
                 "ok: 29 bodies and the total mass agree across CAD, mesh, MJCF", "RR_hip", "RR_foot"):
        assert text in result.output
    report = json.loads(invoke("--json").stdout)
    assert report["ok"] and report["reference"] == "CAD"
    rows = [r for r in report["rows"] if r["body"] != "(robot total)"]
    # all four legs by default
    assert {r["body"] for r in rows} == ({names.TORSO} | {names.body(leg, p) for leg in names.LEGS
                                                          for p in names.LEG_BODIES})
    for r in rows:
        if r["source"] == "MJCF":  # the mass table is exact: CAD and MJCF agree to rounding
            assert abs(r["d_mass_rel"]) < 1e-9 and r["d_inertia_rel"] < 1e-9 and r["d_com_m"] < 1e-9
        if r["source"] == "mesh":
            assert abs(r["d_mass_rel"]) < 0.01 and r["d_inertia_rel"] < 0.02
            assert r["d_inertia_rel_frobenius"] <= r["d_inertia_rel"] + 1e-12
    thigh = next(r for r in rows if r["body"] == "FL_thigh" and r["source"] == "CAD")
    assert thigh["mass_kg"] == pytest.approx(cad_parts(D1STAR)["thigh"].moments.mass + 0.024 + 0.012)


def test_own_urdf_passes_and_a_perturbed_link_fails_by_name(our_urdf, tmp_path):
    result = invoke("--cad-urdf", str(our_urdf))
    assert result.exit_code == 0, result.output
    assert has(result.output, "agree across CAD, mesh, MJCF, CAD URDF")
    tree = ET.parse(our_urdf)
    mass = tree.getroot().find("link[@name='FL_shank']/inertial/mass")
    mass.set("value", repr(float(mass.get("value")) * 1.05))
    bad = tmp_path / "perturbed.urdf"
    tree.write(bad)
    result = invoke("--cad-urdf", str(bad))
    assert result.exit_code == 1, result.output
    assert has(result.output, "FAIL FL_shank [CAD URDF vs CAD]: mass +5.00 % (limit 1 %)")
    assert "FAIL FL_thigh" not in result.output
    # the robot total moves by far less than 1 %: only the link fails
    assert not has(result.output, "FAIL (robot total)")


def _set_inertia(urdf, link: str, tensor: np.ndarray, out):
    tree = ET.parse(urdf)
    el = tree.getroot().find(f"link[@name='{link}']/inertial/inertia")
    for n, (i, j) in {"ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2), "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2)}.items():
        el.set(n, repr(float(tensor[i, j])))
    tree.write(out)
    return out


def _tensor(urdf, link: str) -> np.ndarray:
    el = ET.parse(urdf).getroot().find(f"link[@name='{link}']/inertial/inertia")
    k = {n: float(el.get(n)) for n in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    return np.array([[k["ixx"], k["ixy"], k["ixz"]], [k["ixy"], k["iyy"], k["iyz"]], [k["ixz"], k["iyz"], k["izz"]]])


@pytest.mark.parametrize("leg", ["FL", "RR"])
def test_ten_percent_on_the_smallest_moment_of_a_foot_fails(our_urdf, tmp_path, leg):
    """The Frobenius norm, dominated by the large moments, read this as ~1 % and passed it."""
    link = names.body(leg, "foot")
    tensor = _tensor(our_urdf, link)
    lam, axes = np.linalg.eigh(tensor)
    lam[0] *= 1.10
    bad = _set_inertia(our_urdf, link, axes @ np.diag(lam) @ axes.T, tmp_path / "smallest.urdf")
    result = invoke("--cad-urdf", str(bad), "--json")  # every leg by default: RR is checked too
    assert result.exit_code == 1, result.output
    row = next(r for r in json.loads(result.stdout)["rows"] if r["body"] == link and r["source"] == "CAD URDF")
    assert row["d_inertia_rel"] == pytest.approx(0.10, rel=1e-6)
    assert row["d_principal_moments_rel"][0] == pytest.approx(0.10, rel=1e-6)
    assert row["d_inertia_rel_frobenius"] < 0.02  # what the old check measured
    text = invoke("--cad-urdf", str(bad)).output
    assert has(text, f"FAIL {link} [CAD URDF vs CAD]: inertia 10.00 % in its worst direction")
    assert "\\[" not in text  # square brackets printed once, not escaped twice


def test_turned_principal_axes_fail(our_urdf, tmp_path):
    link = names.body("FL", "thigh")
    tensor = _tensor(our_urdf, link)
    a = np.radians(10.0)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    bad = _set_inertia(our_urdf, link, rot @ tensor @ rot.T, tmp_path / "turned.urdf")
    result = invoke("--cad-urdf", str(bad), "--json")
    assert result.exit_code == 1
    row = next(r for r in json.loads(result.stdout)["rows"] if r["body"] == link and r["source"] == "CAD URDF")
    assert row["d_principal_axes_deg"] == pytest.approx(10.0, abs=0.5)
    assert max(abs(v) for v in row["d_principal_moments_rel"]) < 1e-9  # same moments, turned axes


@pytest.mark.parametrize("tensor, message", [
    (np.diag([1e-5, np.nan, 1e-5]), "is not a finite number"),
    (np.diag([1e-5, -1e-5, 1e-5]), "is not positive definite"),
    (np.array([[1e-5, 2e-5, 0], [2e-5, 1e-5, 0], [0, 0, 1e-5]]), "is not positive definite"),
    (np.diag([1e-6, 1e-6, 1e-4]), "break the triangle inequality"),
])
def test_unphysical_inertia_in_their_urdf_is_refused(our_urdf, tmp_path, tensor, message):
    bad = _set_inertia(our_urdf, names.body("RL", "shank"), tensor, tmp_path / "unphysical.urdf")
    result = invoke("--cad-urdf", str(bad))
    assert result.exit_code == 2, result.output
    assert has(result.output, "link 'RL_shank' (our RL_shank)") and has(result.output, message)


def test_their_inertia_in_principal_axes_is_rotated_back(our_urdf, tmp_path):
    """A CAD exporter may write principal moments with the axes as <origin rpy>: the same body."""
    tree = ET.parse(our_urdf)
    for inertial in tree.getroot().iter("inertial"):
        el = inertial.find("inertia")
        k = {n: float(el.get(n)) for n in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        tensor = np.array([[k["ixx"], k["ixy"], k["ixz"]], [k["ixy"], k["iyy"], k["iyz"]],
                           [k["ixz"], k["iyz"], k["izz"]]])
        evals, axes = np.linalg.eigh(tensor)
        if np.linalg.det(axes) < 0:
            axes[:, 0] *= -1
        inertial.find("origin").set("rpy", " ".join(repr(float(v)) for v in rpy_from_matrix(axes)))
        for n in k:
            el.set(n, "0")
        for n, v in zip(("ixx", "iyy", "izz"), evals):
            el.set(n, repr(float(v)))
    principal = tmp_path / "principal.urdf"
    tree.write(principal)
    result = invoke("--cad-urdf", str(principal), "--leg", "all", "--json")
    assert result.exit_code == 0, result.output
    rows = [r for r in json.loads(result.stdout)["rows"]
            if r["source"] == "CAD URDF" and r["d_inertia_rel"] is not None]
    assert len(rows) == 29 and max(r["d_inertia_rel"] for r in rows) < 1e-9


def test_name_map_renames_and_skips_links(our_urdf, tmp_path):
    text = our_urdf.read_text().replace('"FL_thigh"', '"thigh_fl_1"')  # the link and the joint child
    theirs = tmp_path / "theirs.urdf"
    theirs.write_text(text)
    missing = invoke("--cad-urdf", str(theirs))
    assert missing.exit_code == 2
    assert has(missing.output, "has no link 'FL_thigh' for our body FL_thigh")
    assert has(missing.output, '[links] FL_thigh = "<their link>"') and "\\[links]" not in missing.output
    mapping = tmp_path / "map.toml"
    mapping.write_text('[links]\nFL_thigh = "thigh_fl_1"\nFL_knee_rod = ""\n')
    ok = invoke("--cad-urdf", str(theirs), "--name-map", str(mapping), "--json")
    assert ok.exit_code == 0, ok.output
    rows = json.loads(ok.stdout)["rows"]
    assert any(r["body"] == "FL_thigh" and r["source"] == "CAD URDF" for r in rows)
    assert not any(r["body"] == "FL_knee_rod" and r["source"] == "CAD URDF" for r in rows)
    mapping.write_text('[links]\nFL_tigh = "thigh_fl_1"\n')
    typo = invoke("--cad-urdf", str(theirs), "--name-map", str(mapping))
    assert typo.exit_code == 2 and has(typo.output, "[links] names unknown bodies FL_tigh")
    mapping.write_text("[links\n")
    assert invoke("--cad-urdf", str(theirs), "--name-map", str(mapping)).exit_code == 2


def test_weighed_parts_ratio(tmp_path):
    csv = tmp_path / "parts.csv"
    csv.write_text("# kitchen scale\npart,mass_g,count\nthigh,70.0,4\nshank,15.5\n")
    result = invoke("--weighed", str(csv))
    assert result.exit_code == 0, result.output
    parts = cad_parts(D1STAR)
    thigh = 17.5 / (parts["thigh"].moments.mass * 1e3)
    shank = 15.5 / (parts["shank"].moments.mass * 1e3)
    assert has(result.output, "measured / model")
    assert f"{thigh:.3f}" in result.output and f"{shank:.3f}" in result.output
    weighed = json.loads(invoke("--weighed", str(csv), "--json").stdout)["weighed"]
    assert weighed[0]["part"] == "thigh" and weighed[0]["ratio"] == pytest.approx(thigh)
    assert weighed[0]["measured_g"] == pytest.approx(17.5) and weighed[0]["count"] == 4


@pytest.mark.parametrize("text, message", [
    ("part,mass_g\nthigh,abc\n", "line 2, column 2 (mass_g): 'abc' is not a positive number"),
    ("part,mass_g\nthigh,-3\n", "line 2, column 2 (mass_g): '-3' is not a positive number"),
    ("part;mass_g;count\nthigh;17;0\n", "line 2, column 3 (count): '0' is not a whole number"),
    ("part,mass_g\nthigh,17,3\n", "line 2: 3 column(s), the header has 2"),
    ("part,weight\nthigh,17\n", "line 1, column 2: unknown column 'weight'"),
    ("mass_g,count\n17,1\n", "line 1: the header has no 'part' column"),
    ("part,mass_g\n\ntoe,17\n", "line 3, column 1 (part): unknown part 'toe'"),
    ("part,mass_g\nthigh,17\nthigh,18\n", "line 3, column 1 (part): thigh is listed twice"),
    ('part,mass_g\nthigh,"17\n', "line 2: unexpected end of data"),
    ("# nothing\n", "empty; expected a header line"),
])
def test_malformed_weighed_csv_is_refused(tmp_path, text, message):
    csv = tmp_path / "bad.csv"
    csv.write_text(text)
    with pytest.raises(InputError, match="bad.csv"):
        read_weighed(csv, ["thigh", "shank"])
    result = invoke("--weighed", str(csv))
    assert result.exit_code == 2
    assert has(result.output, message), result.output


def test_refusals():
    bad = runner.invoke(app, ["inertia-check", "--design", "1,1,1.4,0,0"])
    assert bad.exit_code == 2
    assert has(bad.output, "foot_scale (λ3) = 1.4 is out of range; allowed: 0.70 to 1.30")
    name = runner.invoke(app, ["inertia-check", "--design", "d9"])
    assert name.exit_code == 2 and has(name.output, "unknown design 'd9'")
    count = runner.invoke(app, ["inertia-check", "--design", "1,1,1,0"])
    assert count.exit_code == 2 and has(count.output, "a design has 5 values")
    leg = invoke("--leg", "XX")
    assert leg.exit_code == 2 and has(leg.output, "--leg 'XX': give one or more of FL, FR, RL, RR")
    assert invoke("--cad-urdf", "/nonexistent/robot.urdf").exit_code == 2
    assert invoke("--name-map", "/nonexistent/map.toml").exit_code == 2
    spring = runner.invoke(app, ["inertia-check", "--design", "d1n"], env=WIDE)
    assert spring.exit_code == 0  # no spring: no wheel, no clamp, still composed as the model builder does


def test_not_xml_urdf_is_refused(tmp_path):
    junk = tmp_path / "junk.urdf"
    junk.write_text("not xml")
    result = invoke("--cad-urdf", str(junk))
    assert result.exit_code == 2 and has(result.output, "not XML")
    other = tmp_path / "other.urdf"
    other.write_text("<mujoco/>")
    result = invoke("--cad-urdf", str(other))
    assert result.exit_code == 2 and has(result.output, "the root element is <mujoco>")


def test_moments_reference_is_print_aware():
    """The CAD source is the printed part (solid minus the infill core), not the solid."""
    p = cad_parts(D1STAR)["thigh"]
    assert p.solid.core is not None and p.moments.mass < 0.7 * p.solid_mass
    assert isinstance(p.moments, Moments)
