"""Fixtures for the robot tests: a small quadruped MJCF, a tiny policy, bundles, emulated set-ups."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from robot.observation import ACTUATOR_NAMES, DEFAULT_LAYOUT

# Standing pose of the test model: hip_pitch 0.6, knee (relative hinge) -1.2, feet under the hips.
TEST_STANDING = [0.0, 0.6, -1.2] * 4
LEG_XY = {"FL": (0.15, 0.1), "FR": (0.15, -0.1), "RL": (-0.15, 0.1), "RR": (-0.15, -0.1)}


def _leg_xml(leg: str) -> str:
    x, y = LEG_XY[leg]
    return f"""
      <body name="{leg}_hip" pos="{x} {y} 0">
        <joint name="{leg}_hip_abduction_j" axis="1 0 0" range="-0.8 0.8"/>
        <geom type="sphere" size="0.02" mass="0.1"/>
        <body name="{leg}_thigh">
          <joint name="{leg}_hip_pitch_j" axis="0 1 0" range="-0.6 2.2"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.1" size="0.01" mass="0.1"/>
          <body name="{leg}_shank" pos="0 0 -0.1">
            <joint name="{leg}_knee_motor_j" axis="0 1 0" range="-2.6 0.6"/>
            <geom type="capsule" fromto="0 0 0 0 0 -0.12" size="0.01" mass="0.05"/>
            <geom name="{leg}_foot" type="sphere" pos="0 0 -0.12" size="0.02" mass="0.02" friction="1 0.01 0.001"/>
          </body>
        </body>
      </body>"""


def quadruped_mjcf() -> str:
    legs = "".join(_leg_xml(leg) for leg in LEG_XY)
    motors = "".join(f'\n    <motor name="{n}" joint="{n}_j" ctrlrange="-12 12"/>' for n in ACTUATOR_NAMES)
    qpos = "0 0 0.2 1 0 0 0 " + " ".join(str(v) for v in TEST_STANDING)
    return f"""<mujoco model="test_quadruped">
  <compiler angle="radian"/>
  <option timestep="0.002"/>
  <default><joint damping="0.05" armature="0.005"/></default>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1" friction="1 0.01 0.001"/>
    <body name="torso" pos="0 0 0.2">
      <freejoint/>
      <geom type="box" size="0.17 0.08 0.03" mass="2.0"/>
      <site name="imu" pos="0 0 0.01"/>{legs}
    </body>
  </worldbody>
  <actuator>{motors}
  </actuator>
  <sensor>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
    <gyro name="imu_gyro" site="imu"/>
  </sensor>
  <keyframe><key name="home" qpos="{qpos}"/></keyframe>
</mujoco>
"""


def policy_arrays(seed: int = 0, hidden: tuple[int, ...] = (32, 32), last_scale: float = 0.05) -> dict[str, Any]:
    """A random SiLU MLP in the trainer's export format; a small last layer keeps actions near 0."""
    rng = np.random.default_rng(seed)
    sizes = (DEFAULT_LAYOUT.size, *hidden, 24)
    layers = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        scale = last_scale if i == len(sizes) - 2 else 1.0 / np.sqrt(n_in)
        layers.append({"w": rng.normal(0, scale, (n_in, n_out)), "b": rng.normal(0, 0.1 * scale, n_out)})
    return {"obs_mean": rng.normal(0, 0.1, DEFAULT_LAYOUT.size), "obs_std": rng.uniform(0.5, 2.0, DEFAULT_LAYOUT.size),
            "layers": layers, "activation": "silu"}


TEST_KP, TEST_KD = [20.0] * 12, [0.5] * 12
TEST_LOWER, TEST_UPPER = [-0.8, -0.6, -2.6] * 4, [0.8, 2.2, 0.6] * 4


def deploy_params(**overrides: dict[str, Any]) -> dict[str, Any]:
    """deploy.toml tables for the test model; [trained] as `dogger bundle` writes it for a policy
    trained at Kp 20, Kd 0.5 (Tab. V: Kp [17.5, 22.5], Kd [0.3, 0.85])."""
    from codesign.bundle import trained_table

    params: dict[str, Any] = {
        "action": {"standing_pose": TEST_STANDING, "scale": [0.4, 0.5, 1.2] * 4,
                   "lower": TEST_LOWER, "upper": TEST_UPPER},
        "control": {"kp": TEST_KP, "kd": TEST_KD, "stand_up_s": 0.0},
        "commands": {"timeout_s": 0.5},
        "trained": trained_table(TEST_KP, TEST_KD, TEST_LOWER, TEST_UPPER, 12.0),
    }
    for table, values in overrides.items():
        if values is None:
            params.pop(table, None)  # e.g. trained=None: a bundle from before [trained]
        else:
            params.setdefault(table, {}).update(values)
    return params


@pytest.fixture
def mjcf_dir(tmp_path: Path) -> Path:
    d = tmp_path / "mjcf"
    d.mkdir()
    (d / "scene.xml").write_text(quadruped_mjcf())
    return d


@pytest.fixture
def make_bundle(tmp_path: Path, mjcf_dir: Path) -> Callable[..., Path]:
    """make_bundle(name="bundle", design=..., arrays=..., **table_overrides) -> bundle directory."""
    from codesign.bundle import write_bundle

    def make(name: str = "bundle", design: tuple[float, ...] = (1.0, 1.0, 1.0, 0.0, 0.0),
             arrays: dict[str, Any] | None = None, **overrides: dict[str, Any]) -> Path:
        return write_bundle(arrays or policy_arrays(), design, deploy_params(**overrides), mjcf_dir, tmp_path / name)

    return make


class Kit:
    """The helpers above, handed to tests through the `kit` fixture."""

    standing = TEST_STANDING
    policy_arrays = staticmethod(policy_arrays)
    deploy_params = staticmethod(deploy_params)
    quadruped_mjcf = staticmethod(quadruped_mjcf)


@pytest.fixture
def kit() -> type[Kit]:
    return Kit


def still_schedule(seconds: float = 10.0):
    """Stand still for `seconds`: the command source of the runtime rigs."""
    from robot.commands import ScheduleEntry, ScheduleSource, VelocityCommand

    return ScheduleSource([ScheduleEntry(0.0, VelocityCommand()), ScheduleEntry(seconds, VelocityCommand())])


def zero_policy(obs):
    return np.zeros(12)


@pytest.fixture
def rig():
    """rig(commands=None, policy=zero_policy, design=d1n, emulated_ids=None, telemetry=None, power_board=True,
    **tables) -> (runtime, setup): the runtime on emulated motors over a first-order plant, closed at the end."""
    from codesign.bundle import deploy_config
    from robot.plant import FirstOrderPlant
    from robot.runtime import Runtime
    from robot.sim import build_emulated

    made = []

    def make(commands=None, policy=zero_policy, design=(1.0, 1.0, 1.0, 0.0, 0.0), emulated_ids=None,
             telemetry=None, power_board=True, **tables):
        config = deploy_config(design, deploy_params(**tables))
        plant = FirstOrderPlant(12, q0=config.action.standing_pose)
        setup = build_emulated(config, plant, commands or still_schedule(), telemetry=telemetry,
                               power_board=power_board, emulated_motor_ids=emulated_ids)
        made.append(setup)
        return Runtime(config, policy, setup.hardware, setup.clock), setup

    yield make
    for s in made:
        s.close()
