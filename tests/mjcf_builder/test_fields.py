"""design_fields row i == the model build(designs[i]) compiles, field by field."""

import numpy as np
import pytest

from mjcf_builder.build import compile_model
from mjcf_builder.fields import DERIVED_FIELDS, EXPLICIT_FIELDS, TRAINING_CONTACTS, design_fields, nominal_model

NOT_BATCHED = {"bvh_aabb"}  # documented in mjcf_builder/fields.py


def float_fields(m):
    return {k: getattr(m, k) for k in dir(m) if not k.startswith("_")
            and isinstance(getattr(m, k), np.ndarray) and getattr(m, k).dtype.kind == "f"}


@pytest.mark.parametrize("payload", [0.0, 2.0])
def test_rows_equal_compiled_models(test_designs, payload):
    fields, in_axes = design_fields(test_designs, payload_kg=payload)
    assert set(in_axes) == set(fields) == set(EXPLICIT_FIELDS + DERIVED_FIELDS)
    base = float_fields(nominal_model(payload))
    for i, design in enumerate(test_designs):
        compiled = float_fields(compile_model(design, payload_kg=payload, contacts=TRAINING_CONTACTS))
        for name, value in compiled.items():
            if name in NOT_BATCHED:
                continue
            ref = fields[name][i] if name in fields else base[name]
            scale = max(float(np.abs(value).max(initial=0.0)), 1e-9)
            err = float(np.abs(value - ref).max(initial=0.0)) / scale
            assert err <= 1e-6, f"{design.label()}: {name} differs by {err:.2e} (relative)"


def test_fields_that_vary_are_all_batched(test_designs):
    a, b = float_fields(compile_model(test_designs[0])), float_fields(compile_model(test_designs[-1]))
    varying = {k for k in a if not np.array_equal(a[k], b[k])}
    assert varying - set(EXPLICIT_FIELDS + DERIVED_FIELDS) <= NOT_BATCHED
    assert {"body_mass", "body_pos", "eq_data", "tendon_stiffness", "body_invweight0"} <= varying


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
