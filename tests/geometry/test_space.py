"""Design spaces (geometry/space.py): the thesis's space as data, and every refusal of a bad file."""

import hashlib
import pickle
from importlib import resources

import numpy as np
import pytest

from geometry import Design, DesignError
from geometry.design import BOX_HIGH, BOX_LOW, FIELDS, NAMED, OFFSET_RANGE_MM, SCALE_RANGE, SYMBOLS, WHEEL_RANGE_MM
from geometry.errors import DesignSpaceError, GeometryError
from geometry.space import default_space, load_space, packaged_spaces, parse_space

THESIS_TEXT = resources.files("geometry").joinpath("spaces/thesis.toml").read_text(encoding="utf-8")


def space_text(*params: str, constraints: str = "", head: str = 'name = "mini"') -> str:
    """A small space: the given [[parameters]] bodies (defaults: λ1 and o of the thesis)."""
    params = params or (LAMBDA1, OFFSET)
    body = "".join(f"[[parameters]]\n{p}\n" for p in params)
    return f"[space]\n{head}\n\n{body}{constraints}"


LAMBDA1 = ('name = "thigh_scale"\nsymbol = "λ1"\nunit = ""\nlow = 0.7\nhigh = 1.3\nnominal = 1.0\n'
           'drives = { scale = "legs.thigh_length" }')
LAMBDA2 = LAMBDA1.replace("thigh", "shank").replace("λ1", "λ2")
OFFSET = ('name = "spring_offset_mm"\nsymbol = "o"\nunit = "mm"\nlow = 0.0\nhigh = 10.0\nnominal = 0.0\n'
          'drives = { set = "spring.clamp_offset" }')


def refusal(text: str, file: str = "spaces/bad.toml") -> str:
    with pytest.raises(DesignSpaceError) as err:
        parse_space(text, file=file)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"{file}: ")
    return message


# ----- the thesis's space ------------------------------------------------------------------------
def test_thesis_space_reproduces_the_module_constants_bit_for_bit():
    s = default_space()
    assert s.name == "thesis" and s.file == "geometry/spaces/thesis.toml" and "thesis" in packaged_spaces()
    assert FIELDS == ("thigh_scale", "shank_scale", "foot_scale", "wheel_diameter_mm", "spring_offset_mm")
    assert SYMBOLS == {"thigh_scale": "λ1", "shank_scale": "λ2", "foot_scale": "λ3", "wheel_diameter_mm": "ø",
                       "spring_offset_mm": "o"}
    assert SCALE_RANGE == (0.70, 1.30) and WHEEL_RANGE_MM == (5.0, 50.0) and OFFSET_RANGE_MM == (0.0, 10.0)
    assert BOX_LOW.tobytes() == np.array([0.70] * 3 + [0.0, 0.0]).tobytes()
    assert BOX_HIGH.tobytes() == np.array([1.30] * 3 + [50.0, 10.0]).tobytes()
    assert NAMED == {"d1n": (1.0, 1.0, 1.0, 0.0, 0.0), "d2n": (1.0, 1.0, 1.0, 25.0, 5.0),
                     "d1star": (0.86, 1.02, 1.28, 33.0, 6.0), "d2star": (1.30, 0.70, 1.30, 38.0, 2.0)}
    assert [s[f].low for f in ("shank_scale", "foot_scale")] == [0.70, 0.70]  # the three scales share one range
    assert [p.range_text() for p in s.parameters] == ["0.70 to 1.30"] * 3 + ["0 (no spring) or 5 to 50 mm",
                                                                                 "0 to 10 mm"]
    assert s.nominal == (1.0, 1.0, 1.0, 0.0, 0.0) and s.core_only and not s.constraints


def test_space_hash_is_of_the_content_not_the_layout():
    s = default_space()
    assert len(s.sha256) == 64 and s.sha256 == load_space("thesis").sha256
    relaid = "# a comment\n" + THESIS_TEXT.replace("low = 0.70", "low = 0.7").replace(
        "description = \"Link", "description = \"Other words. Link")
    assert parse_space(relaid, file="copy.toml").sha256 == s.sha256
    assert parse_space(relaid, file="copy.toml") == s  # equal by content
    moved = THESIS_TEXT.replace("high = 10.0", "high = 12.0")
    assert parse_space(moved, file="x.toml").sha256 != s.sha256
    assert s.sha256 == hashlib.sha256(
        __import__("geometry.space", fromlist=["canonical"]).canonical(
            s.name, s.parameters, s.constraints, s.designs).encode()).hexdigest()


def test_the_design_observation_is_declared_by_the_space_and_hashed():
    thesis, second = default_space(), load_space("hips_and_feet")
    assert (thesis.observation, second.observation) == ("raw", "box")
    v = np.array([[0.86, 1.02, 1.28, 33.0, 6.0], [1.0, 1.0, 1.0, 0.0, 0.0]])
    assert thesis.observe(v).tobytes() == v.tobytes()  # the shipped policy's raw values, unchanged
    # box: (value - box low) / (box high - box low); ø's box starts at its off value 0
    corners = np.array(list(__import__("itertools").product(*zip(second.box_low, second.box_high))))
    seen = second.observe(corners)
    assert seen.min() == 0.0 and seen.max() == 1.0 and set(np.unique(seen)) == {0.0, 1.0}
    nominal = second.observe(np.array(second.nominal))
    assert nominal.tolist() == [0.5, 0.5, 0.5, 0.0, 0.0, 0.5, 0.5, 0.5]
    assert second.observe(np.array([1.0, 1.0, 1.0, 5.0, 2.5, 150.0, 90.0, 15.0]))[3:].tolist() == \
        [0.1, 0.25, 0.0, 1.0, 0.0]
    # "raw" is left out of the hash (spaces recorded before the key keep their sha256), "box" is in it
    unkeyed = THESIS_TEXT.replace('observation = "raw"\n', "")
    assert parse_space(unkeyed, file="a.toml").observation == "box"
    assert parse_space(unkeyed, file="a.toml").sha256 != thesis.sha256
    assert parse_space(unkeyed.replace('name = "thesis"', 'name = "thesis"\nobservation = "raw"'),
                       file="b.toml").sha256 == thesis.sha256
    assert "observes it in raw units" in thesis.describe() and "normalised by the sampling box" in second.describe()
    assert refusal(THESIS_TEXT.replace('observation = "raw"', 'observation = "scaled"')) == (
        "spaces/bad.toml: [space] observation = 'scaled'; allowed: 'box', 'raw' (how the policy observes a "
        "design: by the sampling box, or in raw units)")


def test_design_carries_the_default_space_and_keeps_equality_hash_and_pickles():
    d = Design.named("d1star")
    assert d.space is default_space() and d.extra == ()
    assert d == Design(0.86, 1.02, 1.28, 33.0, 6.0)
    assert hash(d) == hash((0.86, 1.02, 1.28, 33.0, 6.0))  # the five numbers' hash, as before
    assert repr(d) == ("Design(thigh_scale=0.86, shank_scale=1.02, foot_scale=1.28, wheel_diameter_mm=33.0, "
                       "spring_offset_mm=6.0)")
    back = pickle.loads(pickle.dumps(d))
    assert back == d and hash(back) == hash(d) and back.space == d.space
    # a design pickled before spaces existed has no `space` or `extra` in its state
    old = object.__new__(Design)
    old.__dict__.update({f: getattr(d, f) for f in FIELDS})
    revived = pickle.loads(pickle.dumps(old))
    assert revived == d and revived.space == default_space() and revived.extra == ()
    assert d.robot_spec() is __import__("geometry.spec", fromlist=["default_spec"]).default_spec()
    assert Design.named("d1n").absent_parts() == {"spring_wheel", "wire_clamp"}
    assert Design.named("d2n").absent_parts() == frozenset()


def test_designs_of_two_spaces_are_never_equal():
    other = parse_space(THESIS_TEXT.replace('name = "thesis"', 'name = "copy"'), file="copy.toml")
    a, b = Design.named("d2n"), Design.named("d2n", other)
    assert a.as_vector().tolist() == b.as_vector().tolist() and a != b
    assert "space='copy'" in repr(b)


def test_constraints_limit_designs():
    text = space_text(LAMBDA1, LAMBDA2, constraints=(
        '[[constraints]]\nname = "long_thigh_short_shank"\nexpr = {thigh_scale = 1.0, shank_scale = -1.0}\n'
        'max = 0.4\n'))
    s = parse_space(text, file="c.toml")
    assert s.constraints[0].text(s.symbols) == "λ1 - λ2 ≤ 0.4"
    Design.from_vector([1.1, 0.7], s)
    with pytest.raises(DesignError, match=r"breaks constraint long_thigh_short_shank .*λ1 - λ2 ≤ 0.4 .*0\.6"):
        Design.from_vector([1.3, 0.7], s)
    assert s.feasible(np.array([[1.1, 0.7], [1.3, 0.7]])).tolist() == [True, False]
    assert any("constraint" in c for c in s.checks)


# ----- refusals: one per rule, one line naming the file, the parameter and the rule ---------------
def test_refuses_an_unknown_spec_field():
    m = refusal(space_text(LAMBDA1.replace("legs.thigh_length", "legs.thigh_lenght")))
    assert m == ("spaces/bad.toml: parameter thigh_scale: drives unknown spec field 'legs.thigh_lenght' "
                 "(did you mean legs.thigh_length?): robot_spec.toml has no such number")


def test_refuses_empty_bounds():
    m = refusal(space_text(LAMBDA1.replace("high = 1.3", "high = 0.7").replace("nominal = 1.0", "nominal = 0.7")))
    assert m == ("spaces/bad.toml: parameter thigh_scale: empty bounds: low = high = 0.7; a value that does not "
                 "vary belongs in the robot spec, not in the design space")


def test_refuses_inverted_bounds():
    m = refusal(space_text(LAMBDA1.replace("low = 0.7", "low = 1.4")))
    assert m == "spaces/bad.toml: parameter thigh_scale: inverted bounds: low = 1.4 > high = 1.3"


def test_refuses_a_nominal_outside_its_bounds():
    m = refusal(space_text(LAMBDA1.replace("nominal = 1.0", "nominal = 1.5")))
    assert m == ("spaces/bad.toml: parameter thigh_scale: nominal = 1.5 is outside its bounds; "
                 "allowed: 0.7 to 1.3")


def test_refuses_two_parameters_driving_one_dimension():
    second = LAMBDA2.replace("legs.shank_length", "legs.thigh_length")
    m = refusal(space_text(LAMBDA1, second))
    assert m == ("spaces/bad.toml: parameter shank_scale: drives legs.thigh_length, which parameter thigh_scale "
                 "already drives: one spec field takes one parameter")


def test_refuses_a_constraint_no_point_satisfies():
    text = space_text(LAMBDA1, LAMBDA2, constraints=(
        '[[constraints]]\nname = "impossible"\nexpr = {thigh_scale = 1.0, shank_scale = 1.0}\nmax = 1.2\n'))
    m = refusal(text)
    assert m == ("spaces/bad.toml: constraint impossible: no point of the box satisfies λ1 + λ2 ≤ 1.2 "
                 "(thigh_scale, shank_scale): the left side only takes values in [1.4, 2.6]")


def test_refuses_constraints_that_only_fail_together():
    text = space_text(LAMBDA1, LAMBDA2, constraints=(
        '[[constraints]]\nname = "a"\nexpr = {thigh_scale = 1.0, shank_scale = 1.0}\nmin = 2.4\n'
        '[[constraints]]\nname = "b"\nexpr = {thigh_scale = 1.0, shank_scale = -1.0}\nmin = 0.55\n'))
    m = refusal(text)
    assert m == ("spaces/bad.toml: constraints a, b: each is satisfiable, but no point of the box satisfies "
                 "all of them")


@pytest.mark.parametrize("edit, expected", [
    (lambda t: t.replace("[space]\n", "[spaces]\n"), "unknown table(s) spaces; allowed: constraints, designs, "
                                                     "parameters, space"),
    (lambda t: t.replace('unit = ""\n', 'unit = ""\ncolour = "red"\n', 1),
     "parameter thigh_scale: unknown key(s) colour; keys: name, symbol, unit, low, high, nominal, resolution, "
     "off, off_label, removes, drives, format, description"),
    (lambda t: t.replace("nominal = 1.0\n", "", 1), "parameter thigh_scale: missing key nominal"),
    (lambda t: t.replace("low = 0.7", 'low = "0.7"', 1), "parameter thigh_scale: low = '0.7' must be a finite number"),
    (lambda t: t.replace("low = 0.7", "low = nan", 1), "parameter thigh_scale: low = nan must be a finite number"),
    (lambda t: t.replace('drives = { scale = "legs.thigh_length" }', 'drives = { scale = "spring.clamp_offset" }'),
     "parameter thigh_scale: spring.clamp_offset is taken as a value the design sets by every stage: "
     'write {set = "spring.clamp_offset"}'),
    (lambda t: t.replace('drives = { scale = "legs.thigh_length" }', 'drives = { set = "legs.thigh_length" }'),
     "parameter thigh_scale: legs.thigh_length is taken as a scale of its nominal length by every stage: "
     'write {scale = "legs.thigh_length"}'),
    (lambda t: t.replace('drives = { scale = "legs.thigh_length" }', 'drives = { scale = "joints.hip_z" }'),
     "parameter thigh_scale: drives unknown spec field 'joints.hip_z'"),
    (lambda t: t.replace('drives = { scale = "legs.thigh_length" }', 'drives = { scale = "body.hip_z" }'),
     'parameter thigh_scale: {scale = "body.hip_z"} needs a positive spec length; body.hip_z = 0.0'),
    (lambda t: t.replace('drives = { scale = "legs.thigh_length" }', 'drives = { move = "legs.thigh_length" }'),
     'parameter thigh_scale: drives must be {scale = "<spec field>"} or {set = "<spec field>"} (or a list of '
     "them), got {'move': 'legs.thigh_length'}"),
    (lambda t: t.replace('unit = ""', 'unit = "mm"', 1),
     'parameter thigh_scale: a scale is a factor of the spec length: unit must be "", got \'mm\''),
    (lambda t: t.replace('unit = "mm"', 'unit = "cm"'),
     "parameter spring_offset_mm: spring.clamp_offset is in mm: unit must be 'mm', got 'cm'"),
    (lambda t: t.replace('name = "spring_offset_mm"', 'name = "thigh_scale"'),
     "parameter thigh_scale: declared twice: each parameter is one number of the vector"),
    (lambda t: t.replace('name = "thigh_scale"', 'name = "Thigh"'),
     "name 'Thigh' must be a lower-case identifier (a-z, 0-9, _; a letter first)"),
    (lambda t: t.replace('name = "mini"', 'title = "mini"'), '[space] must give name = "<name>"'),
    (lambda t: t.replace("nominal = 1.0", "nominal = 1.0\nresolution = 0.25", 1),
     "parameter thigh_scale: resolution = 0.25 does not divide high - low = 0.6 into whole steps"),
    (lambda t: t.replace("nominal = 1.0", "nominal = 1.05\nresolution = 0.1", 1),
     "parameter thigh_scale: nominal = 1.05 is not on its resolution grid; allowed: 0.7 to 1.3 in steps of 0.1"),
    (lambda t: t.replace("nominal = 0.0\n", "nominal = 0.0\noff = 0.0\n"),
     "parameter spring_offset_mm: off = 0 must lie below the bounds (low = 0): off is the value outside them "
     "that switches a part off"),
    (lambda t: t.replace("nominal = 0.0\n", "nominal = 0.0\nremoves = [\"wire_clamp\"]\n"),
     "parameter spring_offset_mm: off_label and removes need an off value"),
    (lambda t: t.replace("nominal = 1.0\n", 'nominal = 1.0\nformat = "q"\n', 1),
     "parameter thigh_scale: format = 'q' is not a number format (e.g. \".2f\", \"g\")"),
    (lambda t: t + "[[constraints]]\nname = \"c\"\nexpr = {thigh = 1.0}\nmax = 1.0\n",
     "constraint c: unknown parameter 'thigh'; parameters: thigh_scale, spring_offset_mm"),
    (lambda t: t + "[[constraints]]\nname = \"c\"\nexpr = {thigh_scale = 1.0}\n",
     "constraint c: needs max (Σ ≤ max), min (Σ ≥ min) or both"),
    (lambda t: t + "[[constraints]]\nname = \"c\"\nexpr = {thigh_scale = 1.0}\nmin = 1.0\nmax = 0.9\n",
     "constraint c: min = 1 > max = 0.9: no value satisfies it"),
    (lambda t: t + "[[constraints]]\nname = \"c\"\nexpr = {thigh_scale = 1.0}\nmax = 0.9\n",
     "constraint c: the nominal design breaks λ1 ≤ 0.9 (its left side is 1)"),
    (lambda t: t + "[designs]\nshort = [0.6, 0.0]\n",
     "parameter thigh_scale: design short: thigh_scale (λ1) = 0.6 is out of range; allowed: 0.7 to 1.3"),
    (lambda t: t + "[designs]\nshort = [0.8]\n", "design short must list 2 values [λ1, o], got [0.8]"),
    (lambda t: "[space\n", "malformed TOML"),
    (lambda t: t.split("[[parameters]]")[0], "no [[parameters]]: a design space declares at least one parameter"),
])
def test_refusals_name_file_parameter_and_rule(edit, expected):
    m = refusal(edit(space_text()))
    assert m.startswith("spaces/bad.toml: " + expected) or ("spaces/bad.toml: " + expected) in m


def test_refuses_an_off_value_for_the_spring_other_than_zero_and_a_wheel_of_zero_size():
    wheel = ('name = "wheel_diameter_mm"\nsymbol = "ø"\nunit = "mm"\nlow = 5.0\nhigh = 50.0\nnominal = 5.0\n'
             'drives = { set = "spring.wheel_diameter" }')
    assert refusal(space_text(wheel.replace("low = 5.0", "low = 0.0").replace("nominal = 5.0", "nominal = 0.0"))) \
        == ("spaces/bad.toml: parameter wheel_diameter_mm: a spring wheel needs a positive diameter: low = 0 must "
            "be > 0 (use off = 0 for no spring)")
    assert refusal(space_text(wheel.replace("nominal = 5.0", "nominal = 5.0\noff = 1.0"))) \
        == "spaces/bad.toml: parameter wheel_diameter_mm: off = 1: the spring is absent at ø = 0 only (off = 0)"
    assert "removes unknown part 'spring_wheels'" in refusal(space_text(wheel.replace(
        "nominal = 5.0", 'nominal = 5.0\noff = 0.0\nremoves = ["spring_wheels"]')))


def test_unreadable_and_unknown_spaces(tmp_path):
    with pytest.raises(DesignSpaceError, match=r"missing.toml: cannot read design space file"):
        load_space(str(tmp_path / "missing.toml"))
    with pytest.raises(DesignSpaceError, match=r"unknown design space 'nope'; shipped: .*thesis"):
        load_space("nope")
    assert issubclass(DesignSpaceError, GeometryError) and issubclass(DesignSpaceError, ValueError)


def test_an_undriven_thesis_quantity_stays_at_the_nominal_robot():
    s = parse_space(space_text(), file="mini.toml")
    d = Design.from_vector([0.9, 4.0], s)
    assert d.as_vector().tolist() == [0.9, 1.0, 1.0, 0.0, 4.0] and d.values == {"thigh_scale": 0.9,
                                                                                  "spring_offset_mm": 4.0}
    with pytest.raises(DesignError, match=r"foot_scale = 1.2 is fixed at 1 in design space mini"):
        Design(0.9, 1.0, 1.2, 0.0, 4.0, space=s)
    assert d.label() == "d[0.9,4]"


def test_one_constraint_is_decided_exactly_without_scipy_and_agrees_with_the_lp():
    """A single constraint is checked by interval arithmetic (a base install has no scipy); it agrees
    with the LP on random constraints over the thesis's parameters (ø's off value included)."""
    import geometry.space as gs

    s = default_space()
    rng = np.random.default_rng(4)
    seen = set()
    for _ in range(300):
        k = rng.integers(1, 4)
        names = tuple(rng.choice(s.names, size=k, replace=False))
        terms = tuple(sorted(((n, float(rng.choice([-1, 1]) * rng.uniform(0.5, 50))) for n in names),
                             key=lambda t: s.index(t[0])))
        bound = float(rng.uniform(-200, 200))
        c = gs.Constraint("c", terms, max=bound) if rng.random() < 0.5 else gs.Constraint("c", terms, min=bound)
        exact = gs._single_feasible(s.parameters, s.names, c)
        lp = gs._lp_feasible(s.parameters, s.names, [c, gs.Constraint("free", ((names[0], 1.0),), max=1e9)])
        assert exact == lp, c
        seen.add(exact)
    assert seen == {True, False}
    # ø's off value 0 is a point apart from [5, 50]: ø ≤ 2 holds only there
    only_off = gs.Constraint("c", (("wheel_diameter_mm", 1.0),), max=2.0)
    assert gs._single_feasible(s.parameters, s.names, only_off)
    gap = gs.Constraint("c", (("wheel_diameter_mm", 1.0),), min=1.0, max=4.0)  # inside the unprintable gap
    assert not gs._single_feasible(s.parameters, s.names, gap)
