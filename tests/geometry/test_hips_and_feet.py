"""The second shipped space, hips_and_feet: the thesis's five numbers plus hip spacing and foot-pad
radius, checked over its whole box: corners and a seeded sample keep the front/rear clearance and the
other kinematic checks, build models that compile with closed loops and stand, and print."""

import itertools
import json

import mujoco
import numpy as np
import pytest

from geometry import Design
from geometry.space import load_space
from mjcf_builder import names
from mjcf_builder.build import compile_model
from mjcf_builder.loops import loop_gaps
from mjcf_builder.params import model_params
from printable.checks import design_checks
from robot.spring import spring_feedforward

SPACE = load_space("hips_and_feet")
THESIS = load_space("thesis")


def corners() -> list[Design]:
    """Every corner of the box (ø at its off value 0 and at 50) that keeps the space's constraint."""
    out = []
    for point in itertools.product(*[(p.box_low, p.box_high) for p in SPACE.parameters]):
        if SPACE.feasible(np.array([point]))[0]:
            out.append(Design.from_vector(point, SPACE))
    return out


def sample(n: int, seed: int) -> list[Design]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        v = SPACE.snap(rng.uniform(SPACE.box_low, SPACE.box_high))
        if SPACE.feasible(v[None])[0]:
            out.append(Design.from_vector(v.tolist(), SPACE))
    return out


def stand(design: Design, seconds: float = 4.0):
    """Hold the home targets with the spring feed-forward (tests/mjcf_builder/test_build.py's stand,
    on the design's own robot spec)."""
    m = compile_model(design)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(names.HOME_KEY).id)
    kp = m.actuator_gainprm[:, 0]
    params = model_params(design.as_vector()[None], design.robot_spec())
    home = d.ctrl - spring_feedforward(np, params.standing_motor[0], design.wheel_diameter_mm,
                                       design.spring_offset_mm) / kp
    qadr = [m.jnt_qposadr[m.actuator_trnid[i, 0]] for i in range(m.nu)]
    worst = 0.0
    for i in range(int(seconds / m.opt.timestep)):
        tau = spring_feedforward(np, d.qpos[qadr], design.wheel_diameter_mm, design.spring_offset_mm)
        d.ctrl[:] = home + tau / kp
        mujoco.mj_step(m, d)
        if i * m.opt.timestep > 1.0:
            worst = max(worst, loop_gaps(m, d).max())
    return m, d, worst, params.home_height[0]


def test_the_space_frees_three_dimensions_the_thesis_fixed():
    assert SPACE.names[:5] == THESIS.names and SPACE.parameters[:5] == THESIS.parameters
    assert SPACE.names[5:] == ("hip_x", "hip_y", "foot_radius")
    nominal = Design.nominal(SPACE)
    assert nominal.spec_overrides() == {"body.hip_x": 185.0, "body.hip_y": 75.0, "legs.foot_radius": 20.0,
                                        "parts.foot_pad.radius": 20.0}
    spec = nominal.robot_spec()
    assert (spec.hip_x, spec.hip_y, spec.foot_radius) == (0.185, 0.075, 0.020)  # the packaged spec's values
    # the nominal design of the new space builds the thesis's nominal robot, byte for byte
    from mjcf_builder.build import build

    assert build(Design.named("d1n", SPACE)).to_xml() == build(Design.named("d1n")).to_xml()
    assert not SPACE.core_only  # its designs are more than the five thesis quantities: no five-number form
    with pytest.raises(Exception, match=r"hip_x, hip_y, foot_radius drive robot-spec fields beyond"):
        SPACE.core_vectors(np.array([SPACE.nominal]))
    v = np.array([SPACE.nominal, [0.8, 0.9, 1.1, 0.0, 3.0, 200.0, 61.0, 16.0]])
    assert SPACE.quantities(v).tolist() == [[1, 1, 1, 0, 0], [0.8, 0.9, 1.1, 0.0, 3.0]]
    values = SPACE.spec_values(v)
    assert {k: a.tolist() for k, a in values.items()} == {
        "body.hip_x": [185, 200], "body.hip_y": [75, 61], "legs.foot_radius": [20, 16],
        "parts.foot_pad.radius": [20, 16]}
    assert Design.from_vector(v[1], SPACE).spec_overrides() == {k: a[1] for k, a in values.items()}


def test_the_constraint_keeps_the_legs_clear_at_every_corner_and_a_seeded_sample():
    designs = corners()
    assert 100 < len(designs) < 256  # the constraint cuts the corners of long legs on close hips
    for d in designs + sample(200, seed=3):
        checks = {c.check: c for c in design_checks(d, d.robot_spec())}  # raises PrintabilityError if any fails
        assert checks["front/rear leg clearance"].value >= 5.0
    # where it cuts: long legs on the closest hips would collide
    with pytest.raises(Exception, match="breaks constraint legs_clear"):
        Design.from_values({**dict(zip(SPACE.names, SPACE.nominal)), "hip_x": 150.0, "thigh_scale": 1.3,
                            "shank_scale": 1.3, "foot_scale": 1.3}, SPACE)
    # every thesis design at the thesis's hips is in the space
    for name in ("d1n", "d2n", "d1star", "d2star"):
        assert Design.named(name, SPACE).as_vector().tolist() == Design.named(name).as_vector().tolist()


def _model_corners() -> list[Design]:
    """Corners of the three new dimensions × the extreme leg lengths × spring off / strongest."""
    out = []
    for lam, (wheel, offset), hx, hy, rf in itertools.product((0.7, 1.3), ((0.0, 0.0), (50.0, 10.0)), (150.0, 220.0),
                                                           (60.0, 90.0), (15.0, 25.0)):
        v = [lam, lam, lam, wheel, offset, hx, hy, rf]
        if SPACE.feasible(np.array([v]))[0]:
            out.append(Design.from_vector(v, SPACE))
    return out


@pytest.mark.parametrize("design", _model_corners() + sample(4, seed=5), ids=lambda d: d.label())
def test_models_compile_close_their_loops_and_stand(design):
    m, d, worst_loop, height = stand(design)
    assert m.nu == 12 and m.neq == 8
    assert all(d.warning[i].number == 0 for i in range(len(d.warning)))
    assert worst_loop < 1e-3, f"loop open by {worst_loop * 1e3:.2f} mm"
    assert abs(d.qpos[2] - height) < 0.002, f"torso at {d.qpos[2]:.4f}, design height {height:.4f}"
    up = d.xmat[m.body(names.TORSO).id].reshape(3, 3)[:, 2]
    assert up[2] > 0.999
    values = design.values
    hip = m.body(names.body("FL", "hip")).pos  # the front left hip axis in the torso frame
    assert np.allclose(hip[:2], [values["hip_x"] / 1000, values["hip_y"] / 1000])
    foot = m.geom(names.foot_geom("FL"))
    assert foot.size[0] == pytest.approx(values["foot_radius"] / 1000)


def test_the_foot_pad_is_built_in_cad_at_its_radius_and_prints():
    pytest.importorskip("cadquery")
    trimesh = pytest.importorskip("trimesh")
    from geometry.parts import leg_parts
    from printable.checks import fits_bed, mesh_ok
    from printable.export import mesh_of

    masses = {}
    for rf in (15.0, 25.0):
        d = Design.from_values({**dict(zip(SPACE.names, SPACE.nominal)), "foot_radius": rf}, SPACE)
        spec = d.robot_spec()
        pad = leg_parts(d, with_solids=True)["foot_pad"]
        mesh = mesh_of(pad)
        mesh_ok("foot_pad", mesh)
        assert isinstance(mesh, trimesh.Trimesh)
        assert max(mesh.extents) == pytest.approx(2 * rf, abs=0.05)
        assert fits_bed("foot_pad", np.sort(mesh.extents)[::-1], spec).ok
        table = leg_parts(d)["foot_pad"]  # the model's mass: the driven table's at this radius
        assert table.moments.mass == pytest.approx(pad.moments.mass, rel=1e-9)
        masses[rf] = table.moments.mass
    nominal = leg_parts(Design.named("d1n"))["foot_pad"].moments.mass
    assert masses[15.0] < nominal < masses[25.0]


def test_the_driven_table_holds_the_pad_exactly_between_its_samples():
    """The pad's moments from the driven table (what model builds and batched fields use) are its CAD
    solid's at radii between the fit's samples; at the file's 20 mm they are the packaged table's."""
    pytest.importorskip("cadquery")
    from geometry.mass_table import _cad_moments, _group_scale, changed_raw, default_table, driven_table
    from geometry.spec import spec_with

    assert driven_table().domains == {"foot_pad": (SPACE["foot_radius"].low, SPACE["foot_radius"].high)}
    for rf in (15.7, 22.9):
        spec = spec_with({"parts.foot_pad.radius": rf})
        cad = _cad_moments("foot_pad", 0.0, spec)
        table = changed_raw("foot_pad", np.zeros(1), spec)
        for want, got in zip(cad, table):
            assert np.abs(got[0] - want).max() / _group_scale(want[None]).min() < 1e-9
    packaged = default_table().raw("foot_pad", np.zeros(1))[0]
    at_file = changed_raw("foot_pad", np.zeros(1), spec_with({"parts.foot_pad.radius": 20.0, "body.hip_x": 190.0}))
    assert np.array_equal(at_file[0], packaged)  # the file's own radius: the packaged table's pad, exactly
    assert not np.array_equal(changed_raw("foot_pad", np.zeros(1), spec_with({"parts.foot_pad.radius": 21.0}))[0],
                              packaged)


def test_a_corner_design_exports_print_files_recording_its_space(tmp_path):
    pytest.importorskip("cadquery")
    from printable.export import export_design

    d = Design.from_values({**dict(zip(SPACE.names, SPACE.nominal)), "hip_x": 150.0, "hip_y": 60.0,
                            "foot_radius": 25.0, "thigh_scale": 0.7, "shank_scale": 0.7, "foot_scale": 0.7,
                            "wheel_diameter_mm": 50.0, "spring_offset_mm": 10.0}, SPACE)
    manifest = export_design(d, tmp_path / "print", formats=("stl",))
    saved = json.loads((tmp_path / "print" / "manifest.json").read_text())
    assert saved["design_space"] == SPACE.record() and saved["design"]["hip_x"] == 150.0
    pad = next(p for p in manifest["parts"] if p["name"] == "foot_pad")
    assert max(pad["bbox_mm"]) == pytest.approx(50.0, abs=0.1)
    assert {c["check"] for c in manifest["design_checks"]} >= {"front/rear leg clearance"}


def test_the_model_folder_of_a_corner_records_the_space(tmp_path):
    from mjcf_builder.writer import write_model_dir

    d = Design.from_values({**dict(zip(SPACE.names, SPACE.nominal)), "hip_x": 220.0, "hip_y": 90.0,
                            "foot_radius": 15.0}, SPACE)
    summary = write_model_dir(d, tmp_path / "m", meshes=False)
    assert summary["design_space"] == SPACE.record() and summary["design"]["foot_radius"] == 15.0
    assert "Design space `hips_and_feet`" in (tmp_path / "m" / "README.md").read_text()
    assert mujoco.MjModel.from_xml_path(str(tmp_path / "m" / "scene.xml")).nu == 12
