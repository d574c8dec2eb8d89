"""The env's physics step (Newton iterations unrolled) against `mjx.step`, on the model the env steps."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from codesign.env import physics
from codesign.env.config import EnvConfig
from codesign.env.quadruped import stepping_model
from mjcf_builder.fields import nominal_model

STEPS = 100  # 0.4 s


def _trajectories(iterations: int, ctrl_noise: float):
    """qpos of STEPS steps from the standing keyframe under noisy controls: (mjx.step, physics.step)."""
    m = stepping_model(nominal_model(), EnvConfig())
    m.opt.iterations = iterations
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, 0)
    rng = np.random.default_rng(0)
    ctrl = jnp.asarray(d.ctrl + ctrl_noise * rng.standard_normal((STEPS, m.nu)), dtype=jnp.float32)
    mx, dx = mjx.put_model(m), mjx.put_data(m, d)

    def roll(step):
        def one(x, c):
            x = step(mx, x.replace(ctrl=c))
            return x, x.qpos
        return jax.lax.scan(one, dx, ctrl)[1]

    ref, ours = jax.jit(lambda: (roll(mjx.step), roll(physics.step)))()
    return np.asarray(ref), np.asarray(ours)


def test_with_one_iteration_the_step_is_mjx_step_exactly():
    ref, ours = _trajectories(1, ctrl_noise=0.3)
    np.testing.assert_array_equal(ours, ref)


def test_with_two_iterations_the_step_follows_mjx_step_under_changing_contacts():
    ref, ours = _trajectories(2, ctrl_noise=0.3)  # ±0.3 rad position targets: the feet slide and lift
    assert np.isfinite(ours).all()
    assert np.abs(ref[:, 7:] - ref[0, 7:]).max() > 0.1  # the joints did move
    assert np.abs(ours[:, :3] - ref[:, :3]).max() < 1e-4  # torso position, m (seen: 9e-7)
    assert np.abs(ours[:, 7:] - ref[:, 7:]).max() < 1e-3  # joint angles, rad (seen: 1e-5)


def test_an_unsupported_integrator_is_named():
    m = stepping_model(nominal_model(), EnvConfig())
    m.opt.integrator = mujoco.mjtIntegrator.mjINT_RK4
    d = mujoco.MjData(m)
    with pytest.raises(ValueError, match="RK4.*allowed: Euler, implicitfast"):
        physics.step(mjx.put_model(m), mjx.put_data(m, d))
