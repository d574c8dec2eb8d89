import math

import numpy as np
import pytest

from geometry import Design, DesignError, parse_designs
from geometry.design import snap_wheel_diameter


def test_named_designs_are_table_xii():
    assert Design.named("d1star").as_vector().tolist() == [0.86, 1.02, 1.28, 33.0, 6.0]
    assert Design.parse("d2*").as_vector().tolist() == [1.30, 0.70, 1.30, 38.0, 2.0]
    assert not Design.named("d1n").has_spring and Design.named("d2n").has_spring


def test_parse_numbers_and_toml_round_trip(tmp_path):
    d = Design.parse("0.9, 1.1, 1.2, 20, 3.5")
    assert d.wheel_radius_m == pytest.approx(0.010) and d.spring_offset_m == pytest.approx(0.0035)
    path = tmp_path / "d.toml"
    path.write_text(d.to_toml())
    assert Design.parse(str(path)) == d


@pytest.mark.parametrize("text, field, words", [
    ("1.31,1,1,0,0", "thigh_scale", ["1.31", "0.70 to 1.30"]),
    ("1,0.69,1,0,0", "shank_scale", ["0.69", "0.70 to 1.30"]),
    ("1,1,1,4.9,0", "wheel_diameter_mm", ["4.9", "0 (no spring) or 5 to 50 mm"]),
    ("1,1,1,51,0", "wheel_diameter_mm", ["51"]),
    ("1,1,1,20,-0.1", "spring_offset_mm", ["-0.1", "0 to 10 mm"]),
    ("1,1,nan,20,1", "foot_scale", ["nan", "not finite"]),
    ("1,1,inf,20,1", "foot_scale", ["inf"]),
    ("1,1,x,20,1", "foot_scale", ["'x'", "not a number"]),
    ("0.7_5,1,1,0,0", "thigh_scale", ["'0.7_5'", "not a number"]),  # float() reads it as 0.75
    ("1,1,1,2_0,1", "wheel_diameter_mm", ["'2_0'", "not a number"]),
    ("1,1,1,20,\u0663", "spring_offset_mm", ["not a number"]),  # an Arabic-Indic 3, also read by float()
])
def test_refusals_name_field_value_and_range(text, field, words):
    with pytest.raises(DesignError) as err:
        Design.parse(text)
    assert err.value.field == field
    for w in words:
        assert w in str(err.value)


def test_wrong_count_and_unknown_name():
    with pytest.raises(DesignError, match="5 values"):
        Design.parse("1,1,1,0")
    with pytest.raises(DesignError, match=r"unknown design .d3n.*d1n, d2n, d1star, d2star"):
        Design.parse("d3n")
    with pytest.raises(DesignError, match="bool|number"):
        Design(True, 1, 1, 0, 0)


def test_malformed_and_incomplete_toml(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[design]\nthigh_scale = \n")
    with pytest.raises(DesignError, match="malformed TOML"):
        Design.parse(str(bad))
    bad.write_text("[design]\nthigh_scale = 1.0\n")
    with pytest.raises(DesignError, match="missing key"):
        Design.parse(str(bad))
    bad.write_text("[design]\nthigh = 1.0\n")
    with pytest.raises(DesignError, match="unknown key"):
        Design.parse(str(bad))
    with pytest.raises(DesignError, match="cannot read"):
        Design.parse(str(tmp_path / "missing.toml"))


def test_frozen_and_box_snapping():
    d = Design.named("d1n")
    with pytest.raises(Exception):
        d.thigh_scale = 1.1  # type: ignore[misc]
    assert snap_wheel_diameter(2.4) == 0.0 and snap_wheel_diameter(2.6) == 5.0
    assert snap_wheel_diameter(33.0) == 33.0
    assert np.allclose(snap_wheel_diameter(np.array([0.0, 3.0, 7.0])), [0.0, 5.0, 7.0])
    assert Design.from_box([1, 1, 1, 1.0, 0]).wheel_diameter_mm == 0.0


def test_parse_design_lists():
    assert [d.label() for d in parse_designs("d1n,d2n,d1star")] == ["d1n", "d2n", "d1star"]
    two = parse_designs("1,1,1,0,0;0.9,1,1,20,3")
    assert two[1].wheel_diameter_mm == 20 and math.isclose(two[1].thigh_scale, 0.9)
