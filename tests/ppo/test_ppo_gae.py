"""GAE against a hand-computed example (termination vs truncation) and a Monte-Carlo case."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from codesign.ppo.losses import compute_gae


def test_hand_computed_termination_and_truncation():
    # Two envs, T = 4, gamma 0.9, lambda 0.8 (gamma * lambda = 0.72). Both episodes end at t = 2:
    # env 0 by termination (no bootstrap), env 1 by truncation (bootstrap from V(final_obs) = 9).
    rewards = jnp.array([[1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0]])
    values = jnp.array([[0.5, 0.5], [1.0, 1.0], [1.5, 1.5], [2.0, 2.0]])
    next_values = jnp.array([[1.0, 1.0], [1.5, 1.5], [9.0, 9.0], [3.0, 3.0]])
    done = jnp.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [0.0, 0.0]])
    truncation = jnp.array([[0.0, 0.0], [0.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    adv, ret = compute_gae(rewards, values, next_values, done, truncation, 0.9, 0.8)
    # env 0: d3 = 4 + .9*3 - 2 = 4.7; d2 = 3 - 1.5 = 1.5; A1 = (2 + .9*1.5 - 1) + .72*1.5 = 3.43;
    #        A0 = (1 + .9*1 - .5) + .72*3.43 = 3.8696
    # env 1: A2 = 3 + .9*9 - 1.5 = 9.6; A1 = 2.35 + .72*9.6 = 9.262; A0 = 1.4 + .72*9.262 = 8.06864
    expected = np.array([[3.8696, 8.06864], [3.43, 9.262], [1.5, 9.6], [4.7, 4.7]])
    np.testing.assert_allclose(np.asarray(adv), expected, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(ret), expected + np.asarray(values), rtol=1e-6)


def test_lambda_one_is_discounted_return_with_bootstrap():
    rng = np.random.default_rng(0)
    rewards = rng.normal(size=(6, 3))
    values = rng.normal(size=(6, 3))
    next_values = np.concatenate([values[1:], rng.normal(size=(1, 3))])
    zeros = np.zeros((6, 3))
    _, ret = compute_gae(jnp.asarray(rewards), jnp.asarray(values), jnp.asarray(next_values), jnp.asarray(zeros),
                         jnp.asarray(zeros), 0.97, 1.0)
    gammas = 0.97 ** np.arange(6)
    expected_0 = np.sum(gammas[:, None] * rewards, axis=0) + 0.97**6 * next_values[-1]
    np.testing.assert_allclose(np.asarray(ret)[0], expected_0, rtol=1e-5)
