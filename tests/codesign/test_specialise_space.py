"""`dogger specialise` over the policy's design space: a specialised policy's [env] fixes the design's
vector over the universal policy's space (every bank row that design), without training anything."""

import tomllib
from types import SimpleNamespace

import numpy as np
import pytest

from codesign.comparisons import specialise, specialised_env
from codesign.env.config import EnvConfig
from geometry import Design
from geometry.errors import DesignSpaceError
from geometry.space import default_space, load_space

HIPS = load_space("hips_and_feet")
VECTOR = [1.1, 0.9, 1.2, 25.0, 5.0, 200.0, 80.0, 22.0]


def _run(tmp_path, env_table):
    run = tmp_path / "universal"
    run.mkdir()
    lines = "".join(f'{k} = "{v}"\n' for k, v in env_table.items())
    (run / "config.toml").write_text("[env]\n" + lines)
    return run


def test_the_specialised_env_fixes_the_design_over_the_policy_s_space(tmp_path):
    run = _run(tmp_path, {"design_space": "hips_and_feet", "design_space_sha256": HIPS.sha256})
    table = specialised_env(run, Design.from_vector(VECTOR, HIPS))
    assert table == {"env": {"design_space": "hips_and_feet", "design_space_sha256": HIPS.sha256,
                             "fixed_design": VECTOR}}
    cfg = EnvConfig.from_dict(dict(table["env"], design_bank_size=3))
    assert cfg.space == HIPS and cfg.fixed_design == tuple(VECTOR)
    pytest.importorskip("mujoco")
    from codesign.env.bank import build_bank

    bank = build_bank(cfg, seed=0)
    assert bank.values.shape == (3, 8) and np.array_equal(bank.values, np.tile(VECTOR, (3, 1)))
    assert np.array_equal(bank.designs, np.tile([1.1, 0.9, 1.2, 25.0, 5.0], (3, 1)))  # its five quantities


def test_the_thesis_s_table_is_as_before(tmp_path):
    run = _run(tmp_path, {})
    d = Design.named("d1star")
    assert specialised_env(run, d) == {"env": {"fixed_design": [0.86, 1.02, 1.28, 33.0, 6.0]}}
    assert EnvConfig.from_dict(specialised_env(run, d)["env"]).space == default_space()


def test_a_design_of_another_space_is_refused_before_anything_is_written(tmp_path, monkeypatch):
    run = _run(tmp_path, {"design_space": "hips_and_feet"})
    out = tmp_path / "specialised"
    with pytest.raises(DesignSpaceError) as err:
        specialise(run, {"d1n": Design.named("d1n")}, preset="smoke", out=out, task=None)
    assert "\n" not in str(err.value) and "design space hips_and_feet" in str(err.value)
    assert "design d1n is of design space thesis" in str(err.value)
    assert not out.exists()


def test_specialise_hands_training_the_space_vector(tmp_path, monkeypatch):
    from codesign import training

    run = _run(tmp_path, {"design_space": "hips_and_feet"})
    seen = []

    def fake_run(preset, run_dir, *, config_file, **kwargs):
        seen.append((preset, run_dir.name, tomllib.loads(config_file.read_text())))
        return SimpleNamespace(complete=False, env_steps=0)

    monkeypatch.setattr(training, "run", fake_run)
    named = Design.named("d2star", HIPS)
    rows, complete = specialise(run, {"d2*": named}, preset="smoke", out=tmp_path / "s", task=None, say=lambda _: None)
    assert (rows, complete) == ([], False)
    assert seen == [("smoke", "d2star", {"env": {"design_space": "hips_and_feet", "design_space_sha256": HIPS.sha256,
                                                  "fixed_design": [1.3, 0.7, 1.3, 38.0, 2.0, 185.0, 75.0, 20.0]}})]
