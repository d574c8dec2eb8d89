"""Every stage records the design space (name, sha256, file), and the thesis's outputs are unchanged."""

import json
from importlib import resources

import numpy as np
import pytest

from geometry import Design
from geometry.errors import DesignSpaceError
from geometry.space import default_space, parse_space

THESIS_TEXT = resources.files("geometry").joinpath("spaces/thesis.toml").read_text(encoding="utf-8")


def _copy_space(name="copy"):
    return parse_space(THESIS_TEXT.replace('name = "thesis"', f'name = "{name}"'), file=f"{name}.toml")


def test_model_readme_and_summary_record_the_space(tmp_path):
    from mjcf_builder.writer import write_model_dir

    summary = write_model_dir(Design.named("d2n"), tmp_path / "m", meshes=False)
    s = default_space()
    assert summary["design_space"] == {"name": "thesis", "sha256": s.sha256, "file": "geometry/spaces/thesis.toml"}
    readme = (tmp_path / "m" / "README.md").read_text()
    assert f"Design space `thesis` (`geometry/spaces/thesis.toml`, sha256\n`{s.sha256}`)" in readme


@pytest.mark.parametrize("name", ["d1n", "d2n", "d1star", "d2star"])
def test_the_model_depends_on_the_design_values_not_on_how_the_space_was_loaded(name):
    """The thesis's designs build the same XML whichever way they are made: by name, from the vector,
    from name=value pairs, or over an equal space read from another file (the bytes before design
    spaces existed were compared at the change: docs/design_spaces.md)."""
    from mjcf_builder.build import build

    d = Design.named(name)
    pairs = ",".join(f"{k}={v!r}" for k, v in d.as_dict().items())
    same = parse_space(THESIS_TEXT, file="elsewhere/thesis.toml")
    xmls = {build(x).to_xml() for x in (d, Design.from_vector(d.as_vector()), Design.parse(pairs),
                                         Design.named(name, same))}
    assert len(xmls) == 1
    assert Design.named(name, same) == d  # an equal space (same sha256) is the same space


def test_env_config_records_and_pins_the_space(tmp_path):
    from codesign.env.config import EnvConfig, EnvConfigError

    cfg = EnvConfig()
    assert cfg.design_space == "thesis" and cfg.space == default_space()
    assert EnvConfig.from_dict({"design_space": "thesis", "design_space_sha256": default_space().sha256}).space \
        == default_space()
    with pytest.raises(EnvConfigError, match=r"env.design_space = 'thesis' has sha256 162a8eb410ac, but this "
                                             r"config was written for 000000000000"):
        EnvConfig(design_space_sha256="0" * 64)
    with pytest.raises(EnvConfigError, match="env.design_space must be a string"):
        EnvConfig.from_dict({"design_space": 3})
    with pytest.raises(DesignSpaceError, match="unknown design space 'nope'"):
        EnvConfig(design_space="nope")
    path = tmp_path / "mini.toml"
    path.write_text(THESIS_TEXT.replace('name = "thesis"', 'name = "mini"'))
    with pytest.raises(EnvConfigError, match=r"env.fixed_design must be 5 numbers λ1,λ2,λ3,ø,o"):
        EnvConfig(design_space=str(path), fixed_design=(1.0, 1.0))


def test_bank_draws_of_the_thesis_space_are_the_old_draws():
    from codesign.env.bank import core_vectors, sample_designs
    from geometry.design import BOX_HIGH, BOX_LOW, snap_wheel_diameter

    old = np.random.default_rng(3).uniform(BOX_LOW, BOX_HIGH, size=(500, 5))
    old[:, 3] = snap_wheel_diameter(old[:, 3])
    assert sample_designs(500, np.random.default_rng(3)).tobytes() == old.tobytes()
    assert sample_designs(500, np.random.default_rng(3), default_space()).tobytes() == old.tobytes()
    # the generic path (any other space) gives the same draws for the same box
    assert sample_designs(500, np.random.default_rng(3), _copy_space()).tobytes() == old.tobytes()
    assert core_vectors(old, default_space()) is old


def test_bank_of_a_smaller_space_keeps_undriven_quantities_nominal_and_meets_constraints():
    from codesign.env.bank import core_vectors, sample_designs

    text = ("[space]\nname = \"two\"\n[[parameters]]\nname = \"thigh_scale\"\nsymbol = \"λ1\"\nunit = \"\"\n"
            "low = 0.8\nhigh = 1.2\nnominal = 1.0\nresolution = 0.1\ndrives = {scale = \"legs.thigh_length\"}\n"
            "[[parameters]]\nname = \"spring_offset_mm\"\nsymbol = \"o\"\nunit = \"mm\"\nlow = 0.0\nhigh = 10.0\n"
            "nominal = 0.0\ndrives = {set = \"spring.clamp_offset\"}\n"
            "[[constraints]]\nname = \"c\"\nexpr = {thigh_scale = 10.0, spring_offset_mm = 1.0}\nmax = 15.0\n")
    space = parse_space(text, file="two.toml")
    d = sample_designs(400, np.random.default_rng(0), space)
    assert d.shape == (400, 2) and space.feasible(d).all()
    assert np.allclose(np.round(d[:, 0] * 10), d[:, 0] * 10) and set(np.round(d[:, 0], 6)) <= {0.8, 0.9, 1.0, 1.1, 1.2}
    assert (10 * d[:, 0] + d[:, 1] <= 15.0 + 1e-9).all()
    core = core_vectors(d, space)
    assert core.shape == (400, 5) and (core[:, 1:4] == [1.0, 1.0, 0.0]).all()
    assert (core[:, 0] == d[:, 0]).all() and (core[:, 4] == d[:, 1]).all()


def test_bank_refuses_designs_of_another_space():
    from codesign.env.bank import build_bank
    from codesign.env.config import EnvConfig

    other = Design.named("d2n", _copy_space())
    with pytest.raises(DesignSpaceError, match=r"design d2n is of design space copy \(copy.toml\), but this env "
                                               r"draws from design space thesis \(geometry/spaces/thesis.toml\)"):
        build_bank(EnvConfig(), designs=[other])


def test_a_policy_refuses_designs_of_another_space(tmp_path):
    from codesign.bundle import check_policy_designs, policy_space

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.toml").write_text(f'[env]\ndesign_space = "thesis"\ndesign_space_sha256 = "{default_space().sha256}"\n')
    assert policy_space(run) == default_space()
    assert check_policy_designs(run, [Design.named("d1star")]) == default_space()
    with pytest.raises(DesignSpaceError) as err:
        check_policy_designs(run, [Design.named("d1n", _copy_space())])
    message = str(err.value)
    assert "\n" not in message
    assert message == (f"{run}: the policy was trained on design space thesis (geometry/spaces/thesis.toml, sha256 "
                       f"{default_space().sha256[:12]}); design d1n is of design space copy (copy.toml, sha256 "
                       f"{_copy_space().sha256[:12]})")
    # a run folder written before design spaces existed was trained on the thesis's box
    (run / "config.toml").write_text("[env]\ndesign_bank_size = 64\n")
    assert policy_space(run) == default_space()


def test_bundle_manifest_design_space_entry():
    from codesign.bundle import manifest_design_space
    from robot.bundle import BundleError

    entry = manifest_design_space()
    assert entry == {"low": [0.7, 0.7, 0.7, 0.0, 0.0], "high": [1.3, 1.3, 1.3, 50.0, 10.0],
                     "parameters": ["thigh_scale", "shank_scale", "foot_scale", "wheel_diameter_mm", "spring_offset_mm"],
                     "name": "thesis", "sha256": default_space().sha256, "file": "geometry/spaces/thesis.toml"}
    assert json.dumps(entry)  # plain JSON
    small = parse_space("[space]\nname = \"one\"\n[[parameters]]\nname = \"thigh_scale\"\nsymbol = \"λ1\"\n"
                        "unit = \"\"\nlow = 0.8\nhigh = 1.2\nnominal = 1.0\ndrives = {scale = \"legs.thigh_length\"}\n",
                        file="one.toml")
    # any space's box and names, in its vector order (a bundle carries the design over its space)
    assert manifest_design_space(small) == {"low": [0.8], "high": [1.2], "parameters": ["thigh_scale"],
                                            "name": "one", "sha256": small.sha256, "file": "one.toml"}
    from codesign.bundle import design_table
    with pytest.raises(BundleError, match=r"^design vector has 5 numbers; design space one \(one.toml\) takes 1: λ1$"):
        design_table([1.0, 1.0, 1.0, 0.0, 0.0], small)


def test_a_resume_on_another_design_space_is_refused():
    pytest.importorskip("jax")
    from types import SimpleNamespace

    from codesign.ppo.config import ConfigError, load_preset
    from codesign.ppo.trainer import _check_resume_config

    cfg = load_preset("smoke").ppo
    thesis, other = default_space().record(), _copy_space().record()
    env = SimpleNamespace(observation_size=540, action_size=12, design_space=thesis)
    run = SimpleNamespace(config=cfg, core=SimpleNamespace(env=env))

    def ckpt(space):
        meta = {"observation_size": 540, "action_size": 12} | ({"design_space": space} if space else {})
        return SimpleNamespace(ppo_config=cfg.to_dict(), meta=meta, path="run/checkpoints/c.ckpt")

    _check_resume_config(ckpt(thesis), run)
    _check_resume_config(ckpt(None), run)  # a checkpoint written before design spaces existed
    with pytest.raises(ConfigError, match=r"cannot resume run/checkpoints/c.ckpt: it was trained on design space "
                                          r"copy \(sha256 .{12}\), the env draws from thesis"):
        _check_resume_config(ckpt(other), run)


def test_the_env_takes_the_second_space_and_refuses_a_spec_number_its_batched_fields_cannot_vary(tmp_path):
    from codesign.env.config import EnvConfig, EnvConfigError

    assert EnvConfig(design_space="hips_and_feet").space.name == "hips_and_feet"
    path = tmp_path / "planes.toml"
    path.write_text(THESIS_TEXT.replace('name = "thesis"', 'name = "planes"').split("[designs]")[0] + (
        '[[parameters]]\nname = "leg_plane"\nsymbol = "y_l"\nunit = "mm"\nlow = 50.0\nhigh = 70.0\n'
        'nominal = 60.0\ndrives = { set = "body.leg_plane_y" }\n'))
    with pytest.raises(EnvConfigError) as err:
        EnvConfig(design_space=str(path))
    assert str(err.value) == (
        f"env.design_space = '{path}': design space planes ({path}): parameter leg_plane drives spec field "
        "body.leg_plane_y, which the batched model fields cannot vary per design (they vary λ1, λ2, λ3, ø, o and "
        "body.hip_x, body.hip_y, legs.foot_radius, parts.foot_pad.radius)")


def test_the_trainer_s_wrapped_env_passes_its_design_space_on():
    """The trainer writes `env.design_space` of its wrapped env into checkpoint meta and checks it on
    a resume: the wrappers pass the quadruped env's record through (None for an env without one)."""
    pytest.importorskip("jax")
    from types import SimpleNamespace

    from codesign.ppo.wrappers import wrap_for_training

    record = {"name": "hips_and_feet", "sha256": "ab" * 32, "file": "geometry/spaces/hips_and_feet.toml"}
    env = SimpleNamespace(observation_size=585, action_size=12, design_space=record)
    assert wrap_for_training(env, 32).design_space == record
    assert wrap_for_training(SimpleNamespace(observation_size=3, action_size=1), 8).design_space is None
