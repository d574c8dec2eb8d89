"""Joint frames, solids and mass properties of the printed parts."""

import numpy as np
import pytest

from geometry import Design, SolidError, default_spec
from geometry.catalogue import CATALOGUE, cad_value
from geometry.kinematics import LegLengths, frame_points, standing_pose
from geometry.mass_table import cad_moments, default_table, tabulate
from geometry.massprops import MassProps, Moments, mesh_moments, occ_moments, printed_moments
from geometry.parts import leg_parts

cq = pytest.importorskip("cadquery")
trimesh = pytest.importorskip("trimesh")
SPEC = default_spec()


@pytest.mark.parametrize("design", [Design(0.7, 1.3, 1.0, 0, 0), Design.named("d2star"), Design(1.17, 0.81, 0.93, 12, 3)])
def test_frame_distances_scale_and_holes_do_not(design):
    f = frame_points(LegLengths.of(design, SPEC), SPEC)
    dist = lambda part, a, b: np.linalg.norm(f[part][a] - f[part][b])  # noqa: E731
    assert dist("thigh", "hip", "knee") == pytest.approx(design.thigh_scale * 0.100, abs=1e-9)
    assert dist("shank", "knee", "ankle") == pytest.approx(design.shank_scale * 0.120, abs=1e-9)
    assert dist("foot", "ankle", "foot_contact") == pytest.approx(design.foot_scale * 0.100, abs=1e-9)
    assert dist("parallel_bar", "thigh_pivot", "heel_pivot") == pytest.approx(design.shank_scale * 0.120, abs=1e-9)
    assert dist("knee_rod", "crank_pin", "lever_pin") == pytest.approx(design.thigh_scale * 0.100, abs=1e-9)
    assert dist("thigh", "knee", "bar_pivot") == pytest.approx(0.040, abs=1e-12)  # fixed linkage size
    from geometry.solids import shank_profile, thigh_profile

    for profile in (thigh_profile(design.thigh_scale * 100, SPEC), shank_profile(design.shank_scale * 120, SPEC)):
        radii = sorted({round(h.r, 9) for h in profile.holes})
        assert set(radii) <= {1.6, 1.7, 5.0, 6.0}  # 3.2 shaft, 3.4 bolt, 10 bearing, 12 hub bore: absolute


def test_analytic_box_and_cylinder_mass_properties():
    box = cq.Workplane().box(40, 20, 10).val()  # mm
    m = occ_moments(box).props()
    v = 40 * 20 * 10 * 1e-9
    assert m.mass == pytest.approx(v, rel=1e-12)
    expected = v / 12 * np.array([0.02**2 + 0.01**2, 0.04**2 + 0.01**2, 0.04**2 + 0.02**2])
    assert np.allclose(np.diag(m.inertia), expected, rtol=1e-6, atol=0)
    cyl = cq.Workplane().cylinder(30, 10).val()  # height 30 mm, radius 10 mm
    c = occ_moments(cyl).props()
    vol = np.pi * 0.01**2 * 0.03
    assert c.mass == pytest.approx(vol, rel=1e-6)
    assert c.inertia[2, 2] == pytest.approx(vol * 0.01**2 / 2, rel=1e-6)
    assert c.inertia[0, 0] == pytest.approx(vol * (3 * 0.01**2 + 0.03**2) / 12, rel=1e-6)
    mesh = trimesh.creation.box(extents=[0.04, 0.02, 0.01])
    assert np.allclose(mesh_moments(mesh).props().inertia, m.inertia, rtol=1e-6, atol=1e-15)


def test_moments_shift_and_mirror_are_consistent():
    p = MassProps(0.2, np.array([0.01, 0.02, -0.03]), np.diag([1e-4, 2e-4, 2.5e-4]))
    q = p.to_moments().moved(np.array([0.1, 0.0, 0.0])).props()
    assert np.allclose(q.com, [0.11, 0.02, -0.03]) and np.allclose(q.inertia, p.inertia)
    r = p.to_moments().mirrored_y().props()
    assert r.com[1] == pytest.approx(-0.02) and np.allclose(np.diag(r.inertia), np.diag(p.inertia))


def test_degenerate_and_open_solids_are_refused():
    with pytest.raises(SolidError, match="positive definite|triangle"):
        MassProps(1.0, np.zeros(3), np.diag([1.0, 1.0, 3.0])).check("rod")
    open_mesh = trimesh.creation.box(extents=[1, 1, 1])
    open_mesh.faces = open_mesh.faces[:-2]
    with pytest.raises(SolidError, match="watertight"):
        mesh_moments(open_mesh, what="open box")
    with pytest.raises(SolidError, match="mass"):
        Moments(0.0, np.zeros(3), np.zeros((3, 3))).props("empty")


def test_print_aware_mass_from_solid_and_core():
    solid = Moments(1e-5, np.zeros(3), np.eye(3) * 1e-9)
    core = Moments(6e-6, np.zeros(3), np.eye(3) * 4e-10)
    m = printed_moments(solid, core, density=1000.0, infill=0.25)
    assert m.mass == pytest.approx(1000 * (1e-5 - 0.75 * 6e-6))
    assert m.second[0, 0] == pytest.approx(1000 * (1e-9 - 0.75 * 4e-10))
    part = leg_parts(Design.named("d1n"))["thigh"]
    assert 0.3 < part.moments.mass / part.solid_mass < 0.8  # a printed part is not solid plastic


@pytest.mark.parametrize("kind, x", [("thigh", 0.83), ("shank", 1.17), ("foot", 0.91), ("parallel_bar", 0.73),
                                     ("knee_rod", 1.21), ("spring_wheel", 33.3), ("wire_clamp", 6.6)])
def test_mass_table_is_exact_between_its_samples(kind, x):
    solid, core = default_table().raw(kind, x)
    cs, cc = cad_moments(kind, x, SPEC)
    assert np.abs(solid - cs).max() <= 1e-9 * np.abs(cs).max()
    assert np.abs(core - cc).max() <= 1e-9 * max(np.abs(cc).max(), 1e-30)


def test_shipped_mass_table_matches_the_spec():
    shipped = default_table()
    fresh = tabulate(SPEC)
    assert shipped.spec_sha256 == SPEC.sha256
    for k in shipped.solid_coef:
        assert np.allclose(shipped.solid_coef[k], fresh.solid_coef[k], rtol=1e-9, atol=1e-18)
        assert np.allclose(shipped.core_coef[k], fresh.core_coef[k], rtol=1e-9, atol=1e-18)


def test_cad_and_mesh_mass_properties_agree():
    from printable.export import mesh_of

    for name, part in leg_parts(Design.named("d1star"), with_solids=True).items():
        occ = occ_moments(part.solid.solid).props(name)
        mesh = mesh_moments(mesh_of(part), what=name).props(name)
        assert mesh.mass * 1e-9 == pytest.approx(occ.mass, rel=5e-3)  # mesh is in mm
        assert np.allclose(mesh.inertia * 1e-15, occ.inertia, rtol=5e-3, atol=5e-3 * np.abs(occ.inertia).max())


def test_nominal_robot_weighs_6_5_kg():
    from printable.export import robot_mass

    d = Design.named("d1n")
    mass = robot_mass(list(leg_parts(d).values()), d, SPEC)
    assert mass["total_kg"] == pytest.approx(6.5, abs=0.3)
    assert mass["non_printed_kg"] == pytest.approx(sum(m.mass_kg * m.count for m in SPEC.masses))


def test_standing_pose_puts_the_foot_under_the_hip():
    for d in (Design.named("d1n"), Design.named("d2star"), Design(0.7, 1.3, 0.7, 0, 0)):
        L = LegLengths.of(d, SPEC)
        pose = standing_pose(L, SPEC)
        x = -(L.thigh + L.foot) * np.sin(pose.hip_pitch) - L.shank * np.sin(pose.knee_motor)
        assert abs(x) < 1e-12
        assert pose.hip_pitch - pose.knee_motor == pytest.approx(SPEC.standing_knee_flexion)


def test_every_part_kind_builds_at_its_range_ends():
    from geometry.catalogue import parameter_range
    from geometry.solids import build_part_solid

    for kind in CATALOGUE:
        for x in parameter_range(kind):
            ps = build_part_solid(kind.name, cad_value(kind, x, SPEC), SPEC, SPEC.print_settings)
            assert ps.solid.isValid() and ps.solid.Volume() > 0


@pytest.mark.parametrize("layers", [4, 10])
def test_foot_pad_core_takes_walls_off_the_radius_and_skins_off_the_height(layers):
    """The pad prints lying flat: perimeters eat the walls on the bore and the rim, the top/bottom
    layers eat the skins on its faces. The core's volume is the exact revolved volume of that section."""
    import dataclasses

    from geometry.solids import build_part_solid

    settings = dataclasses.replace(SPEC.print_settings, top_bottom_layers=layers)
    core = build_part_solid("foot_pad", 0.0, SPEC, settings).core
    d = SPEC.parts_mm["foot_pad"]
    w, tb, e = settings.wall_mm, settings.top_bottom_mm, 3.0
    r, t = d["radius"], SPEC.parts_mm["foot"]["thickness"] / 2 + 3.0
    rim = lambda y: np.where(np.abs(y) <= t - e, r, r - (np.abs(y) - (t - e)))  # noqa: E731  the outline
    # Infill where the perimeters leave it (rim - w) and the section also holds the point tb above and
    # below (a skin otherwise); the bore side loses w.
    y = np.linspace(-(t - tb), t - tb, 400001)
    outer = np.minimum(rim(y) - w, np.minimum(rim(y + tb), rim(y - tb)))
    volume = np.trapezoid(np.pi * (outer**2 - (d["bore"] / 2 + w) ** 2), y)
    assert core.Volume() == pytest.approx(volume, rel=1e-6)
