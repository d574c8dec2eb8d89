"""A bundle of a design over the second design space (hips_and_feet): deploy.toml and the manifest carry
the 8 values with the space's names and box, the runtime observes them by the box exactly as the env
does, and `robot check` / `robot sim` run it on the plant built from its own model/ (which follows the
design's hips and feet)."""

import json
import tomllib

import numpy as np
import pytest

pytest.importorskip("mujoco")

from typer.testing import CliRunner  # noqa: E402

from codesign.cli import app  # noqa: E402
from geometry import Design  # noqa: E402
from geometry.space import load_space  # noqa: E402
from robot import bundle as rb  # noqa: E402
from robot.errors import BundleError  # noqa: E402
from robot.observation import layout_for  # noqa: E402

SPACE = load_space("hips_and_feet")
VECTOR = [1.0, 1.0, 1.0, 25.0, 5.0, 200.0, 80.0, 22.0]  # off the nominal hips and feet
runner = CliRunner()
SCHEDULE = "[[schedule]]\nt = 0\nvx = 0.2\nvy = 0\nyaw = 0\n[[schedule]]\nt = 1.0\nvx = 0\nvy = 0\nyaw = 0\n"


def _arrays(size, seed=0):
    """A random SiLU MLP in the trainer's export format for an input `size` wide (tests/robot/conftest.py's
    `policy_arrays`, for the layout of 8 design entries)."""
    rng = np.random.default_rng(seed)
    sizes = (size, 32, 32, 24)
    layers = [{"w": rng.normal(0, 0.05 if i == 2 else 1 / np.sqrt(a), (a, b)), "b": np.zeros(b)}
              for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:]))]
    return {"obs_mean": np.zeros(size), "obs_std": np.ones(size), "layers": layers, "activation": "silu"}


@pytest.fixture(scope="module")
def space_bundle(tmp_path_factory):
    from codesign.bundle import deploy_params_from_spec, write_bundle
    from codesign.env.config import EnvConfig
    from mjcf_builder.writer import write_model_dir

    tmp = tmp_path_factory.mktemp("space_bundle")
    design = Design.from_vector(VECTOR, SPACE)
    write_model_dir(design, tmp / "mjcf", meshes=False)
    params = deploy_params_from_spec(design, env=EnvConfig(design_space="hips_and_feet"))
    params["control"]["stand_up_s"] = 0.0  # the policy from the first tick (the observation test reads it)
    return write_bundle(_arrays(layout_for(8).size), design.space_vector(), params, tmp / "mjcf",
                        tmp / "bundle", space=SPACE)


def test_deploy_toml_and_manifest_carry_the_design_over_its_space(space_bundle):
    deploy = tomllib.loads((space_bundle / rb.DEPLOY_FILE).read_text())
    d = deploy["design"]
    assert d["vector"] == VECTOR and d["space"] == "hips_and_feet" and d["observation"] == "box"
    assert d["parameters"] == list(SPACE.names) and len(d["parameters"]) == 8
    assert d["low"] == [0.7, 0.7, 0.7, 0.0, 0.0, 150.0, 60.0, 15.0]
    assert d["high"] == [1.3, 1.3, 1.3, 50.0, 10.0, 220.0, 90.0, 25.0]
    assert d["quantities"] == [1.0, 1.0, 1.0, 25.0, 5.0]
    assert deploy["observation"]["sizes"] == [8, 3, 3, 1, 12, 12]
    m = json.loads((space_bundle / rb.MANIFEST_FILE).read_text())
    assert m["design"] == VECTOR
    assert m["design_space"] == {"low": d["low"], "high": d["high"], "parameters": d["parameters"],
                                 **SPACE.record()}
    b = rb.load_bundle(space_bundle)
    assert b.config.observation.size == 15 * 39 == 585
    # the box observation: (v - low) / (high - low), here [0.5, 0.5, 0.5, 0.5, 0.5, 50/70, 20/30, 0.7]
    assert np.allclose(b.config.design.observed(), [0.5] * 5 + [50 / 70, 2 / 3, 0.7], rtol=0, atol=1e-7)
    assert b.config.design.core == (1.0, 1.0, 1.0, 25.0, 5.0)


def test_robot_check_and_sim_accept_it(space_bundle):
    result = runner.invoke(app, ["robot", "check", str(space_bundle), "--legs-file", "/nonexistent/legs.json"],
                           env={"COLUMNS": "250"})
    assert result.exit_code == 0, result.output
    out = " ".join(result.output.split())
    assert "design [1.0, 1.0, 1.0, 25.0, 5.0, 200.0, 80.0, 22.0] over thigh_scale" in out
    assert "observed box" in out and "inside the design space hips_and_feet" in out
    assert "float32 obs [N, 585]" in out
    sched = space_bundle.parent / "s.toml"
    sched.write_text(SCHEDULE)
    result = runner.invoke(app, ["robot", "sim", str(space_bundle), "--schedule", str(sched), "--seconds", "0.6",
                                 "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.stdout)
    assert report["run"]["ticks"] == 30 and report["seconds"] == pytest.approx(0.6)
    assert report["base_height_m"] > 0.15 and report["run"]["trips"] == []  # stood the 0.6 s, nothing tripped
    # the plant is the bundle's model/: the design's hips (200, 80 mm) and feet (22 mm), not the nominal's
    import mujoco

    from mjcf_builder import names

    m = mujoco.MjModel.from_xml_path(str(rb.load_bundle(space_bundle).model_path))
    assert np.allclose(m.body(names.body("FL", "hip")).pos[:2], [0.200, 0.080], rtol=0, atol=1e-12)
    assert m.geom(names.foot_geom("RL")).size[0] == pytest.approx(0.022, abs=1e-12)


def test_the_runtime_observes_the_design_as_the_env_does(space_bundle):
    jax = pytest.importorskip("jax")
    import jax.numpy as jnp

    from codesign.env.config import EnvConfig
    from codesign.env.quadruped import QuadrupedEnv
    from robot.commands import ScheduleSource
    from robot.mujoco_plant import MujocoPlant
    from robot.runtime import Runtime
    from robot.sim import build_emulated

    b = rb.load_bundle(space_bundle)
    seen = []

    def policy(obs):
        seen.append(np.asarray(obs, np.float64).copy())
        return np.zeros(12)

    cfg = b.config
    plant = MujocoPlant(b.model_path, cfg.model.actuators, imu_quat_sensor=cfg.model.imu_quat_sensor,
                        imu_gyro_sensor=cfg.model.imu_gyro_sensor, torso_body=cfg.model.torso_body)
    setup = build_emulated(cfg, plant, ScheduleSource.from_toml(SCHEDULE, cfg.command_bounds))
    try:
        Runtime(cfg, policy, setup.hardware, setup.clock).run(0.1, stop_after_trip_s=0.1, shutdown=False)
    finally:
        setup.close()
    assert seen and seen[0].shape == (585,)
    env = QuadrupedEnv(EnvConfig(design_space="hips_and_feet", design_bank_size=2), seed=0)
    want = np.asarray(env.design_observation(jnp.asarray(VECTOR, jnp.float32)), np.float64)
    assert want.shape == (8,)
    for step in range(15):  # every history step of every observation starts with the same design block
        assert np.array_equal(seen[-1][step * 39: step * 39 + 8], want), step
    del jax


def test_a_design_of_the_wrong_size_or_a_bad_design_table_is_refused_in_one_line(space_bundle, tmp_path):
    from codesign.bundle import deploy_config, deploy_params_from_spec

    design = Design.from_vector(VECTOR, SPACE)
    params = deploy_params_from_spec(design)
    with pytest.raises(BundleError, match=r"^design vector has 5 numbers; design space hips_and_feet "
                                          r"\(geometry/spaces/hips_and_feet.toml\) takes 8: λ1,λ2,λ3,ø,o,x_h,y_h,r_f$"):
        deploy_config(design.as_vector(), params, SPACE)
    good = tomllib.loads((space_bundle / rb.DEPLOY_FILE).read_text())
    from robot.deploy_config import DeployConfig

    for change, message in (
        ({"observation": "log"}, "deploy.toml: design.observation = 'log'; allowed: box, raw"),
        ({"low": [0.0] * 7}, "deploy.toml: design.low must have 8 values (one per design.vector value), got 7"),
        ({"vector": VECTOR[:5] + [300.0] + VECTOR[6:]},
         "deploy.toml: design.vector[5] = 300 (hip_x) outside the box [150, 220]"),
        ({"parameters": []}, "deploy.toml: design: high, low, observation, quantities, space given without "
                             "design.parameters (the space's parameter names)"),
    ):
        data = dict(good, design=dict(good["design"], **change))
        with pytest.raises(BundleError) as err:
            DeployConfig.from_dict(data)
        assert str(err.value) == message
