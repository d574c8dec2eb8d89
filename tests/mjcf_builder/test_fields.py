"""design_fields row i == the model build(designs[i]) compiles, field by field."""

import numpy as np
import pytest

from geometry import Design
from geometry.space import load_space, parse_space
from mjcf_builder import names
from mjcf_builder.build import compile_model
from mjcf_builder.fields import (DERIVED_FIELDS, EXPLICIT_FIELDS, TRAINING_CONTACTS, design_fields, nominal_model,
                                 unbatched)

SPACE2 = load_space("hips_and_feet")

NOT_BATCHED = {"bvh_aabb"}  # documented in mjcf_builder/fields.py


def float_fields(m):
    return {k: getattr(m, k) for k in dir(m) if not k.startswith("_")
            and isinstance(getattr(m, k), np.ndarray) and getattr(m, k).dtype.kind == "f"}


def space2_designs() -> list[Design]:
    """Designs of the second space: its nominal, the far corners of hip spacing and foot radius (with the
    shortest and longest legs the constraint allows there, spring off and on), and 3 seeded ones."""
    nominal = dict(zip(SPACE2.names, SPACE2.nominal))
    out = [Design.nominal(SPACE2),
           Design.from_values({**nominal, "hip_x": 220.0, "hip_y": 60.0, "foot_radius": 15.0, "thigh_scale": 1.3,
                               "shank_scale": 1.3, "foot_scale": 1.3, "wheel_diameter_mm": 50.0,
                               "spring_offset_mm": 10.0}, SPACE2),
           Design.from_values({**nominal, "hip_x": 150.0, "hip_y": 90.0, "foot_radius": 25.0, "thigh_scale": 0.7,
                               "shank_scale": 0.7, "foot_scale": 0.7, "wheel_diameter_mm": 5.0}, SPACE2)]
    rng = np.random.default_rng(13)
    while len(out) < 6:
        v = SPACE2.snap(rng.uniform(SPACE2.box_low, SPACE2.box_high))
        if SPACE2.feasible(v[None])[0]:
            out.append(Design.from_vector(v.tolist(), SPACE2))
    return out


def assert_rows_equal_compiled(designs, fields, payload):
    base = float_fields(nominal_model(payload))
    for i, design in enumerate(designs):
        compiled = float_fields(compile_model(design, payload_kg=payload, contacts=TRAINING_CONTACTS))
        for name, value in compiled.items():
            if name in NOT_BATCHED:
                continue
            ref = fields[name][i] if name in fields else base[name]
            scale = max(float(np.abs(value).max(initial=0.0)), 1e-9)
            err = float(np.abs(value - ref).max(initial=0.0)) / scale
            assert err <= 1e-6, f"{design.label()}: {name} differs by {err:.2e} (relative)"


@pytest.mark.parametrize("payload", [0.0, 2.0])
def test_rows_equal_compiled_models(test_designs, payload):
    fields, in_axes = design_fields(test_designs, payload_kg=payload)
    assert set(in_axes) == set(fields) == set(EXPLICIT_FIELDS + DERIVED_FIELDS)
    assert_rows_equal_compiled(test_designs, fields, payload)


@pytest.mark.parametrize("payload", [0.0, 2.0])
def test_rows_of_the_second_space_equal_their_compiled_models(payload):
    """Hip spacing and foot radius per design: every batched field is the single build's."""
    designs = space2_designs()
    fields, in_axes = design_fields(designs, payload_kg=payload)
    assert set(in_axes) == set(fields) == set(EXPLICIT_FIELDS + DERIVED_FIELDS)
    assert_rows_equal_compiled(designs, fields, payload)
    # the same rows from the space's vectors
    again, _ = design_fields(np.array([d.space_vector() for d in designs]), payload_kg=payload, space=SPACE2)
    assert all(np.array_equal(again[k], fields[k]) for k in fields)
    # and they move what the design moves: the hips, the feet's spheres, the torso height
    m = nominal_model(payload)
    hip, foot = m.body(names.body("RR", "hip")).id, m.geom(names.foot_geom("FL")).id
    for i, d in enumerate(designs):
        v = d.values
        assert np.allclose(fields["body_pos"][i, hip, :2], [-v["hip_x"] / 1000, -v["hip_y"] / 1000], atol=1e-15)
        assert fields["geom_size"][i, foot, 0] == pytest.approx(v["foot_radius"] / 1000, abs=1e-15)
    assert len({round(float(h), 9) for h in fields["body_pos"][:, m.body(names.TORSO).id, 2]}) == len(designs)


def test_the_nominal_design_of_the_second_space_batches_the_thesis_rows():
    a, _ = design_fields([Design.named(n, SPACE2) for n in ("d1n", "d2star")])
    b, _ = design_fields([Design.named(n) for n in ("d1n", "d2star")])
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_fields_that_vary_are_all_batched(test_designs):
    a, b = float_fields(compile_model(test_designs[0])), float_fields(compile_model(test_designs[-1]))
    varying = {k for k in a if not np.array_equal(a[k], b[k])}
    assert varying - set(EXPLICIT_FIELDS + DERIVED_FIELDS) <= NOT_BATCHED
    assert {"body_mass", "body_pos", "eq_data", "tendon_stiffness", "body_invweight0"} <= varying
    # the second space's hips and feet alone (the thesis's five at nominal)
    nominal = dict(zip(SPACE2.names, SPACE2.nominal))
    c = float_fields(compile_model(Design.from_values({**nominal, "hip_x": 220.0, "hip_y": 60.0, "foot_radius": 25.0},
                                                      SPACE2)))
    varying = {k for k in a if not np.array_equal(a[k], c[k])}
    assert varying - set(EXPLICIT_FIELDS + DERIVED_FIELDS) <= NOT_BATCHED
    assert {"body_pos", "body_mass", "body_inertia", "geom_size", "geom_rbound", "geom_aabb", "key_qpos",
            "body_invweight0"} <= varying


def test_written_and_training_contacts_differ_in_contype_only(test_designs):
    """The trainer's feet-only model is the written one with the other geoms' contype switched off."""
    design = test_designs[4]
    written, training = compile_model(design), compile_model(design, contacts=TRAINING_CONTACTS)
    for name, value in float_fields(written).items():
        assert name in NOT_BATCHED or np.array_equal(value, getattr(training, name)), name
    floor = written.geom("floor").id
    touching = {written.geom(g).name for g in range(written.ngeom) if g != floor and written.geom_contype[g]}
    assert len(touching) == 4 + 1 + 4 + 4 * 5  # feet, torso box, hip housings, 5 link capsules per leg
    assert {training.geom(g).name for g in range(training.ngeom) if g != floor and training.geom_contype[g]} == {
        f"{leg}_foot_contact" for leg in ("FL", "FR", "RL", "RR")}


def test_refusals():
    with pytest.raises(ValueError, match="shape"):
        design_fields(np.zeros((3, 4)))
    with pytest.raises(ValueError, match="thigh_scale"):
        design_fields(np.array([[1.5, 1, 1, 0, 0]]))
    with pytest.raises(ValueError, match="payload_kg"):
        design_fields(np.array([[1, 1, 1, 0, 0]]), payload_kg=11)
    with pytest.raises(ValueError, match=r"hips_and_feet must have shape \(N, 8\)"):
        design_fields(np.zeros((2, 5)), space=SPACE2)
    with pytest.raises(ValueError, match="breaks constraint legs_clear"):
        design_fields(np.array([[1.3, 1.3, 1.3, 0, 0, 150, 75, 20]]), space=SPACE2)
    with pytest.raises(ValueError, match="designs of 2 design spaces in one batch"):
        design_fields([Design.named("d1n"), Design.named("d1n", SPACE2)])


OTHER_FIELD = """
[space]
name = "wide_torso"
[[parameters]]
name = "thigh_scale"
symbol = "λ1"
unit = ""
low = 0.7
high = 1.3
nominal = 1.0
drives = { scale = "legs.thigh_length" }
[[parameters]]
name = "leg_plane"
symbol = "y_l"
unit = "mm"
low = 50.0
high = 70.0
nominal = 60.0
drives = { set = "body.leg_plane_y" }
[[parameters]]
name = "pad"
symbol = "r_p"
unit = "mm"
low = 12.0
high = 25.0
nominal = 20.0
drives = [{ set = "legs.foot_radius" }, { set = "parts.foot_pad.radius" }]
"""


def test_spec_numbers_the_batch_cannot_vary_are_refused_naming_space_parameter_and_field():
    assert unbatched(SPACE2) == [] and unbatched(load_space("thesis")) == []
    space = parse_space(OTHER_FIELD, file="wide.toml")
    lines = unbatched(space)
    assert lines == [
        "design space wide_torso (wide.toml): parameter leg_plane drives spec field body.leg_plane_y, which the "
        "batched model fields cannot vary per design (they vary λ1, λ2, λ3, ø, o and body.hip_x, body.hip_y, "
        "legs.foot_radius, parts.foot_pad.radius)",
        "design space wide_torso (wide.toml): parameter pad drives spec field parts.foot_pad.radius over 12 to 25; "
        "the driven mass table holds the foot_pad over 15 to 25 only (geometry.mass_table.DRIVEN_PARTS)"]
    with pytest.raises(ValueError, match="parameter leg_plane drives spec field body.leg_plane_y"):
        design_fields(np.array([[1.0, 60.0, 20.0]]), space=space)
