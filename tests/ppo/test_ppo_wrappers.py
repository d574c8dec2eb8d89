"""EpisodeWrapper time limits and AutoReset's per-env re-draw of the episode's randomisation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from codesign.ppo.wrappers import AutoReset, EpisodeInfo, EpisodeWrapper, wrap_for_training
from ppo_toy_envs import Fast, PointMass

NUM_ENVS = 8


def _run(env, steps, action=0.0, refresh=True):
    """Step NUM_ENVS envs; an AutoReset's pending starts are refreshed after every step (an unroll of 1)."""
    state = jax.vmap(env.reset)(jax.random.split(jax.random.key(7), NUM_ENVS))
    step = jax.jit(jax.vmap(env.step))
    actions = jnp.full((NUM_ENVS, env.action_size), action)
    states = [state]
    for _ in range(steps):
        if refresh and isinstance(env, AutoReset):
            state = jax.vmap(env.refresh)(state)
        state = step(state, actions)
        states.append(state)
    return states


def test_episode_wrapper_sets_done_and_truncation():
    states = _run(EpisodeWrapper(Fast(), episode_length=6), 6)
    horizon = np.asarray(states[0].info.env["horizon"])
    assert set(horizon) & {3, 4, 5, 6} and set(horizon) & {7, 8}  # both kinds of ending occur
    for t in range(1, 7):
        s = states[t]
        assert np.all(np.asarray(s.info.steps) == t)
        terminated = (t >= horizon).astype(np.float32)
        np.testing.assert_array_equal(np.asarray(s.done), np.maximum(terminated, float(t >= 6)))
        np.testing.assert_array_equal(np.asarray(s.info.truncation), float(t >= 6) * (1.0 - terminated))
        np.testing.assert_array_equal(np.asarray(s.info.final_obs), np.asarray(s.obs))


def test_auto_reset_redraws_only_the_done_envs():
    env = wrap_for_training(Fast(), episode_length=6)
    states = _run(env, 12)
    seen_done = seen_running = 0
    for before, after in zip(states, states[1:]):
        done = np.asarray(after.done) > 0
        target_before = np.asarray(before.info.env["target"])
        target_after = np.asarray(after.info.env["target"])
        # running envs keep their design; done envs got a fresh draw and a fresh episode
        np.testing.assert_array_equal(target_after[~done], target_before[~done])
        assert np.all(target_after[done] != target_before[done])
        assert np.all(np.asarray(after.info.steps)[done] == 0) and np.all(np.asarray(after.info.env["t"])[done] == 0)
        # the transition's own outcome survives the reset: obs before reset, truncation flag, reward
        final_t = np.asarray(after.info.final_obs)[:, 0] * 10
        np.testing.assert_allclose(final_t[done], np.asarray(before.info.env["t"])[done] + 1, atol=1e-5)
        np.testing.assert_allclose(np.asarray(after.obs)[done, 0], 0.0)
        assert np.all(np.asarray(after.reward) != 0.0)
        seen_done += int(done.sum())
        seen_running += int((~done).sum())
    assert seen_done >= 8 and seen_running >= 8
    truncs = np.stack([np.asarray(s.info.truncation) for s in states[1:]])
    dones = np.stack([np.asarray(s.done) for s in states[1:]])
    assert 0 < truncs.sum() < dones.sum()  # some ends are truncations, some terminations


def test_pending_start_is_what_reset_draws_at_that_step():
    env = wrap_for_training(Fast(), episode_length=6)
    inner = env.env
    states = _run(env, 12)
    checked = 0
    for before, after in zip(states, states[1:]):
        for i in np.flatnonzero(np.asarray(after.done) > 0):
            key = jax.tree.map(lambda x: x[i], before.info.reset_key)
            direct = inner.reset(key)
            np.testing.assert_array_equal(np.asarray(after.obs[i]), np.asarray(direct.obs))
            assert float(after.info.env["target"][i]) == float(direct.info.env["target"])
            checked += 1
    assert checked >= 8


def test_without_refresh_a_second_end_repeats_the_start():
    # the documented cost of refreshing once per unroll: two ends in one unroll start alike
    env = wrap_for_training(Fast(), episode_length=2)
    states = _run(env, 4, refresh=False)
    targets = [np.asarray(s.info.env["target"]) for s in states]
    np.testing.assert_array_equal(targets[2], targets[4])
    assert np.all(targets[2] != targets[0])


def test_successive_resets_of_one_env_draw_new_designs():
    env = wrap_for_training(PointMass(), episode_length=2)
    state = env.reset(jax.random.key(0))
    step = jax.jit(env.step)
    masses = [float(state.info.env["mass"])]
    for _ in range(10):
        state = step(env.refresh(state), jnp.zeros(2))
        if float(state.done):
            masses.append(float(state.info.env["mass"]))
    assert len(masses) == 6 and len(set(masses)) == 6  # every reset a new design


def test_wrapping_rules():
    with pytest.raises(TypeError, match="pass the raw env"):
        wrap_for_training(EpisodeWrapper(Fast(), 3), 3)
    with pytest.raises(TypeError, match="must wrap an EpisodeWrapper"):
        AutoReset(Fast()).reset(jax.random.key(0))
    with pytest.raises(ValueError, match="episode_length must be an int >= 1"):
        EpisodeWrapper(Fast(), 0)
    assert isinstance(wrap_for_training(Fast(), 4).reset(jax.random.key(1)).info, EpisodeInfo)
