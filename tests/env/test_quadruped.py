"""The MJX env on the CPU: shapes, no NaN, per-env design re-draws, pushes, the spring offset noise."""

import numpy as np
import pytest

jax = pytest.importorskip("jax")
import jax.numpy as jnp  # noqa: E402

from codesign.env.config import EnvConfig  # noqa: E402
from codesign.env.quadruped import QuadrupedEnv  # noqa: E402
from codesign.ppo.wrappers import AutoReset, EpisodeWrapper  # noqa: E402

N = 4


@pytest.fixture(scope="module")
def env():
    return QuadrupedEnv(EnvConfig(design_bank_size=64), seed=3)


@pytest.fixture(scope="module")
def rollout(env):
    """N envs as the trainer steps them (episode limit, auto-reset), their jitted reset and step: the
    module's two env programs, which every test here uses."""
    wrapped = AutoReset(EpisodeWrapper(env, 1000))
    reset, step = jax.jit(jax.vmap(wrapped.reset)), jax.jit(jax.vmap(wrapped.step))
    s0 = reset(jax.random.split(jax.random.PRNGKey(0), N))
    states = [s0]
    rng = np.random.default_rng(0)
    for _ in range(30):
        states.append(step(states[-1], jnp.asarray(rng.uniform(-1, 1, (N, 12)), dtype=jnp.float32)))
    return wrapped, reset, step, states


def test_shapes_and_finite(env, rollout):
    *_, states = rollout
    s = states[-1]
    assert s.obs.shape == (N, env.observation_size) == (N, 540)
    assert s.reward.shape == (N,) and s.done.shape == (N,)
    for st in states:
        assert bool(jnp.all(jnp.isfinite(st.obs))) and bool(jnp.all(jnp.isfinite(st.reward)))
    assert set(s.metrics) >= {"tracking_lin_vel", "torques", "power_motor", "feet_air_time"}
    design = s.info.env.design
    assert np.allclose(np.asarray(s.obs[:, :5]), np.asarray(design))  # design observed without noise


def test_each_env_carries_its_bank_design(env, rollout):
    *_, states = rollout
    info = states[0].info.env
    idx = np.asarray(info.bank_index)
    assert np.allclose(np.asarray(info.design), env.bank.designs[idx], atol=1e-6)
    masses = np.asarray(info.model["body_mass"])
    assert np.allclose(masses, env.bank.fields["body_mass"][idx], rtol=1e-6)


def test_reset_redraws_the_design_of_that_env_only(rollout):
    wrapped, _, step, states = rollout
    s = jax.jit(jax.vmap(wrapped.refresh))(states[-1])  # the trainer refreshes the pending starts per unroll
    forced = s.replace(done=s.done.at[1].set(1.0))
    # Make env 1 terminate on the next step by putting its torso below the termination height.
    data = forced.pipeline_state
    data = data.replace(qpos=data.qpos.at[1, 2].set(0.01))
    nxt = step(forced.replace(pipeline_state=data), jnp.zeros((N, 12)))
    before, after = np.asarray(s.info.env.bank_index), np.asarray(nxt.info.env.bank_index)
    assert after[1] != before[1] or not np.allclose(np.asarray(nxt.info.env.design[1]), np.asarray(s.info.env.design[1]))
    assert np.array_equal(after[[0, 2, 3]], before[[0, 2, 3]])
    assert int(nxt.info.steps[1]) == 0 and int(nxt.info.steps[0]) == int(s.info.steps[0]) + 1


def test_push_and_spring_noise_schedules(env, rollout):
    cfg = env.config
    _, reset, step, _ = rollout
    s = reset(jax.random.split(jax.random.PRNGKey(5), N))
    springs = [np.asarray(s.info.env.model["tendon_lengthspring"])]
    for i in range(1, 101):
        s = step(s, jnp.zeros((N, 12)))
        assert not np.asarray(s.done).any(), i  # standing still under the pushes: no env restarts
        springs.append(np.asarray(s.info.env.model["tendon_lengthspring"]))
    assert cfg.push_interval_steps == 10 and cfg.kick_velocity == pytest.approx(0.12)
    # each env's spring onset is re-drawn exactly at step 100 (when its design has a spring), constant before
    assert all(np.array_equal(springs[0], x) for x in springs[1:100])
    sprung = np.asarray(s.info.env.design[:, 3]) > 0
    assert sprung.any()
    for i in np.flatnonzero(sprung):
        assert not np.array_equal(springs[99][i], springs[100][i]), i


def test_stepping_model_drops_rows_the_env_never_needs(env):
    """Sensors off, joint ranges enforced by termination: 40 constraint rows instead of the built 60
    (16 joint ranges, and the knee flexion stop on each leg's knee rod too)."""
    import mujoco
    from mujoco import mjx

    from codesign.env.quadruped import stepping_model

    flags = mujoco.mjtDisableBit
    built = env.model
    assert not built.opt.disableflags & flags.mjDSBL_LIMIT  # the env leaves the model as built untouched
    rows = {}
    for limit_rows in (False, True):
        m = stepping_model(built, EnvConfig(joint_limit_rows=limit_rows))
        assert m.opt.disableflags & flags.mjDSBL_SENSOR
        rows[limit_rows] = mjx.make_data(mjx.put_model(m))._impl.efc_J.shape[0]
    n_limited = int(built.jnt_limited.sum())
    assert n_limited == 20 and rows[True] - rows[False] == n_limited and rows[False] == 40


def test_a_joint_past_its_range_ends_the_episode(env, rollout):
    _, reset, step, _ = rollout
    s = reset(jax.random.split(jax.random.PRNGKey(2), N))
    adr, dadr = env._qadr[0], env._dadr[0]  # FL hip abduction
    hi = float(env._hi[0])
    data = s.pipeline_state  # env 1 past the upper end and still moving outwards: no limit row stops it
    past = s.replace(pipeline_state=data.replace(qpos=data.qpos.at[1, adr].set(hi + 0.3),
                                                 qvel=data.qvel.at[1, dadr].set(20.0)))
    assert np.asarray(step(past, jnp.zeros((N, 12))).done).tolist() == [0.0, 1.0, 0.0, 0.0]
    assert not np.asarray(step(s, jnp.zeros((N, 12))).done).any()
