"""`dogger space show|list`, and design text as name=value pairs on every --design."""

import json
from importlib import resources

import pytest
from typer.testing import CliRunner

from codesign.cli import app
from geometry import Design, DesignError
from geometry.errors import DesignSpaceError
from geometry.space import default_space

runner = CliRunner()
WIDE = {"COLUMNS": "2000"}  # rich wraps at the terminal width; a refusal is one line
THESIS_TEXT = resources.files("geometry").joinpath("spaces/thesis.toml").read_text(encoding="utf-8")


def test_space_show_prints_every_parameter_and_the_checks(tmp_path):
    before = sorted(tmp_path.iterdir())
    result = runner.invoke(app, ["space", "show", "thesis"], env=WIDE)
    assert result.exit_code == 0, result.output
    out = result.output
    assert f"sha256 {default_space().sha256}" in out and "geometry/spaces/thesis.toml" in out
    rows = {line.split("│")[2].strip(): [c.strip() for c in line.split("│")[1:-1]]
            for line in out.splitlines() if line.startswith("│")}
    assert rows["λ1"] == ["0", "λ1", "thigh_scale", "-", "0.70", "1.30", "1.00", "-", "-", "× legs.thigh_length"]
    assert rows["ø"] == ["3", "ø", "wheel_diameter_mm", "mm", "5", "50", "0", "-",
                         "0 = no spring (no spring_wheel, wire_clamp)", "= spring.wheel_diameter"]
    assert rows["o"] == ["4", "o", "spring_offset_mm", "mm", "0", "10", "0", "-", "-", "= spring.clamp_offset"]
    assert "design d1star = [0.86, 1.02, 1.28, 33, 6]" in out
    assert "ok every parameter drives a known robot-spec field" in out
    assert sorted(tmp_path.iterdir()) == before  # writes nothing


def test_space_show_of_a_file_with_a_resolution_and_a_constraint(tmp_path):
    text = THESIS_TEXT.replace('name = "thesis"', 'name = "grid"').replace(
        "high = 10.0\nnominal = 0.0\n", "high = 10.0\nnominal = 0.0\nresolution = 0.5\n") + (
        '\n[[constraints]]\nname = "thigh_vs_shank"\nexpr = {thigh_scale = 1.0, shank_scale = -1.0}\nmax = 0.6\n')
    path = tmp_path / "grid.toml"
    path.write_text(text)
    result = runner.invoke(app, ["space", "show", str(path)], env=WIDE)
    assert result.exit_code == 0, result.output
    assert "constraint thigh_vs_shank: λ1 - λ2 ≤ 0.6" in result.output
    assert "ok 1 constraint(s) satisfiable over the box (interval arithmetic) and met by the nominal design" in result.output
    assert any(line.startswith("│ 4 ") and "│        0.5 │" in line for line in result.output.splitlines())


@pytest.mark.parametrize("edit, message", [
    (lambda t: t.replace("low = 5.0", "low = 60.0"),
     "parameter wheel_diameter_mm: inverted bounds: low = 60 > high = 50"),
    (lambda t: t.replace('"legs.foot_length"', '"legs.toe_length"'),
     "parameter foot_scale: drives unknown spec field 'legs.toe_length'"),
    (lambda t: t.replace("nominal = 0.0\ndrives = { set", "nominal = 11.0\ndrives = { set"),
     "parameter spring_offset_mm: nominal = 11 is outside its bounds; allowed: 0 to 10 mm"),
])
def test_space_show_refuses_a_bad_file_in_one_line_with_exit_2(tmp_path, edit, message):
    path = tmp_path / "bad.toml"
    path.write_text(edit(THESIS_TEXT))
    result = runner.invoke(app, ["space", "show", str(path)], env=WIDE)
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert lines == [f"error: {path}: {message}"] or (len(lines) == 1 and message in lines[0]), result.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


def test_space_show_of_a_missing_file_and_space_list(tmp_path):
    result = runner.invoke(app, ["space", "show", str(tmp_path / "none.toml")], env=WIDE)
    assert result.exit_code == 2 and "cannot read design space file" in result.output
    result = runner.invoke(app, ["space", "list"], env=WIDE)
    assert result.exit_code == 0 and "thesis  [λ1, λ2, λ3, ø, o]  geometry/spaces/thesis.toml" in result.output


# ----- name=value design text -----------------------------------------------------------------------------
def test_name_value_pairs_fill_the_others_at_their_nominal():
    d = Design.parse("thigh_scale=0.9,wheel_diameter_mm=20")
    assert d.as_vector().tolist() == [0.9, 1.0, 1.0, 20.0, 0.0]
    assert Design.parse(" spring_offset_mm = 3 , thigh_scale=1.1 ").as_vector().tolist() == [1.1, 1, 1, 0, 3]
    assert Design.parse("space=thesis,foot_scale=1.28") == Design(1, 1, 1.28, 0, 0)
    every = ",".join(f"{k}={v}" for k, v in Design.named("d1star").as_dict().items())
    assert Design.parse(every) == Design.named("d1star")


@pytest.mark.parametrize("text, words", [
    ("thigh=0.9", ["unknown parameter 'thigh'", "parameters of design space thesis: thigh_scale, shank_scale, "
                                                "foot_scale, wheel_diameter_mm, spring_offset_mm"]),
    ("thigh_scale=0.9,thigh_scale=1.0", ["thigh_scale is given twice"]),
    ("thigh_scale=x", ["thigh_scale (λ1) = 'x' is not a number; allowed: 0.70 to 1.30"]),
    ("thigh_scale=1.4", ["thigh_scale (λ1) = 1.4 is out of range; allowed: 0.70 to 1.30"]),
    ("wheel_diameter_mm=3", ["wheel_diameter_mm (ø) = 3 is out of range; allowed: 0 (no spring) or 5 to 50 mm"]),
    ("thigh_scale=0.9,shank", ["'shank' in 'thigh_scale=0.9,shank' is not name=value"]),
])
def test_name_value_refusals_name_the_key_and_the_allowed_keys(text, words):
    with pytest.raises(DesignError) as err:
        Design.parse(text)
    for w in words:
        assert w in str(err.value)


def test_cli_design_accepts_pairs_and_refuses_bad_keys_writing_nothing(tmp_path):
    out = tmp_path / "m"
    result = runner.invoke(app, ["mjcf", "--design", "thigh_scale=0.9,wheel_diameter_mm=20", "--no-meshes",
                                 "--out", str(out)], env=WIDE)
    assert result.exit_code == 0, result.output
    summary_design = (out / "README.md").read_text()
    assert '"thigh_scale": 0.9' in summary_design and '"wheel_diameter_mm": 20.0' in summary_design
    bad = tmp_path / "bad"
    result = runner.invoke(app, ["mjcf", "--design", "thigh_scale=0.9,wheel=20", "--no-meshes", "--out", str(bad)],
                           env=WIDE)
    assert result.exit_code == 2
    assert "unknown parameter 'wheel'" in result.output and "wheel_diameter_mm" in result.output
    assert not bad.exists()


def test_design_files_of_another_space_name_it_and_are_checked(tmp_path):
    space_file = tmp_path / "copy.toml"
    space_file.write_text(THESIS_TEXT.replace('name = "thesis"', 'name = "copy"'))
    d = Design.parse(f"space={space_file},thigh_scale=0.8")
    assert d.space.name == "copy" and d.as_vector().tolist() == [0.8, 1, 1, 0, 0]
    path = tmp_path / "d.toml"
    path.write_text(d.to_toml())
    assert "[space]" in path.read_text() and json.dumps(str(space_file)) in path.read_text()
    assert Design.parse(str(path)) == d
    assert Design.parse(str(path), default_space()).space.name == "copy"  # the file names its space
    space_file.write_text(THESIS_TEXT.replace('name = "thesis"', 'name = "copy"').replace("high = 10.0", "high = 9.0"))
    with pytest.raises(DesignSpaceError, match=r"\[space\] names copy .* the space file changed since"):
        Design.parse(str(path))
    assert Design.named("d1n").to_toml() == ("[design]\nthigh_scale = 1.0\nshank_scale = 1.0\nfoot_scale = 1.0\n"
                                             "wheel_diameter_mm = 0.0\nspring_offset_mm = 0.0\n")


def test_bundle_and_policy_eval_refuse_a_design_of_another_space(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text(f'[env]\ndesign_space = "thesis"\ndesign_space_sha256 = "{default_space().sha256}"\n')
    space_file = tmp_path / "copy.toml"
    space_file.write_text(THESIS_TEXT.replace('name = "thesis"', 'name = "copy"'))
    other = f"space={space_file},thigh_scale=0.8"
    out = tmp_path / "bundle"
    result = runner.invoke(app, ["bundle", "--policy", str(run), "--design", other, "--out", str(out)], env=WIDE)
    assert result.exit_code == 2 and not out.exists()
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1
    assert (f"the policy was trained on design space thesis (geometry/spaces/thesis.toml, sha256 "
            f"{default_space().sha256[:12]}); design d[0.8,1,1,0,0] is of design space copy ({space_file}") in lines[0]
    result = runner.invoke(app, ["policy", "eval", "--policy", str(run), "--designs", other], env=WIDE)
    assert result.exit_code == 2 and "trained on design space thesis" in result.output and "design space copy" in result.output


def test_the_universal_policy_refuses_a_design_of_the_second_space_naming_both(tmp_path):
    """The shipped policy (codesign/policies/universal, trained before design spaces existed: the
    thesis's) refuses a hips_and_feet design in one line, before anything is built or written."""
    from codesign.study.spec import packaged_policy_dir
    from geometry.space import load_space

    universal, second = packaged_policy_dir(), load_space("hips_and_feet")
    out = tmp_path / "bundle"
    expected = (f"the policy was trained on design space thesis (geometry/spaces/thesis.toml, sha256 "
                f"{default_space().sha256[:12]}); design d[1,1,1,0,0,200,75,20] is of design space hips_and_feet "
                f"(geometry/spaces/hips_and_feet.toml, sha256 {second.sha256[:12]})")
    for args in (["bundle", "--policy", str(universal), "--design", "space=hips_and_feet,hip_x=200", "--out", str(out)],
                 ["policy", "eval", "--policy", str(universal), "--designs", "space=hips_and_feet,hip_x=200"]):
        result = runner.invoke(app, args, env=WIDE)
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert result.exit_code == 2 and len(lines) == 1, result.output
        assert expected in lines[0]
    assert not out.exists()
