import pytest

from geometry import SpecError, default_spec
from geometry.spec import load_print_settings, parse_spec
from importlib import resources


def _text():
    return resources.files("geometry").joinpath("data/robot_spec.toml").read_text()


def test_spec_loads_in_si_with_a_hash():
    s = default_spec()
    assert len(s.sha256) == 64
    assert s.hip_x * 2 == pytest.approx(0.37) and 2 * (s.hip_y + s.leg_plane_y) == pytest.approx(0.27)
    assert s.spring_stiffness == 4180.0 and s.system_power == 16.2
    assert s.actuator["peak_torque"] == 12.0 and s.materials["PETG"] == pytest.approx(1270.0)


def test_spec_refusals():
    with pytest.raises(SpecError, match=r"missing section \[legs\]"):
        parse_spec(_text().replace("[legs]", "[legz]"))
    with pytest.raises(SpecError, match="thigh_length"):
        parse_spec(_text().replace("thigh_length = 100.0", 'thigh_length = "long"'))
    with pytest.raises(SpecError, match="malformed TOML"):
        parse_spec(_text() + "\n[[[")
    with pytest.raises(SpecError, match="material"):
        parse_spec(_text().replace('material = "TPU"', 'material = "wood"'))


def test_print_settings_file(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text("[print]\ninfill = 0.5\nperimeters = 4\n")
    s = load_print_settings(f)
    assert s.infill == 0.5 and s.wall_mm == pytest.approx(4 * 0.45)
    f.write_text("[print]\ninfill = 1.5\n")
    with pytest.raises(SpecError, match="infill = 1.5 is out of range"):
        load_print_settings(f)
    f.write_text("[print]\nspeed = 3\n")
    with pytest.raises(SpecError, match="unknown key"):
        load_print_settings(f)
