"""Tanh-squashed Gaussian: log-prob and entropy against float64 numerical references."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from codesign.ppo import distribution


def _reference_log_density(action, loc, scale):
    """float64 change of variables: p_a(a) = N(atanh a; loc, scale) / (1 - a^2), per dimension."""
    u = np.arctanh(action)
    gauss = -0.5 * ((u - loc) / scale) ** 2 - np.log(scale) - 0.5 * np.log(2 * np.pi)
    return np.sum(gauss - np.log1p(-action**2), axis=-1)


def test_log_prob_matches_change_of_variables():
    rng = np.random.default_rng(0)
    loc = rng.normal(size=(64, 3))
    scale = rng.uniform(0.1, 1.5, size=(64, 3))
    u = loc + scale * rng.normal(size=(64, 3))
    u = np.clip(u, -4.0, 4.0)  # keep atanh(tanh(u)) exact in float64 for the reference
    ours = distribution.log_prob(jnp.asarray(u, jnp.float32), jnp.asarray(loc, jnp.float32),
                                 jnp.asarray(scale, jnp.float32))
    reference = _reference_log_density(np.tanh(u), loc, scale)
    np.testing.assert_allclose(np.asarray(ours), reference, rtol=1e-4, atol=2e-4)


def test_density_integrates_to_one_and_entropy_matches_quadrature():
    loc, scale = 0.7, 0.9
    u = np.linspace(-9.0, 9.0, 200_001)  # integrate in u: da = (1 - tanh^2 u) du
    logp = np.asarray(distribution.log_prob(jnp.asarray(u[:, None]), jnp.full((1, 1), loc), jnp.full((1, 1), scale)))
    da_du = 1.0 - np.tanh(u) ** 2
    density_a = np.exp(logp)
    assert abs(np.trapezoid(density_a * da_du, u) - 1.0) < 1e-4
    entropy_ref = -np.trapezoid(density_a * da_du * logp, u)
    noise = jax.random.normal(jax.random.key(1), (200_000, 1))
    estimate = distribution.entropy(jnp.full((1,), loc), jnp.full((1,), scale), noise)
    assert abs(float(jnp.mean(estimate)) - entropy_ref) < 5e-3
    # the tanh correction matters: the plain Gaussian entropy is far off
    gaussian_only = 0.5 + 0.5 * np.log(2 * np.pi) + np.log(scale)
    assert abs(gaussian_only - entropy_ref) > 0.3


def test_scale_mode_sample_and_stability():
    out = jnp.array([[0.3, -2.0, 0.0, 5.0]])
    loc, scale = distribution.loc_and_scale(out, 1e-3)
    np.testing.assert_allclose(np.asarray(loc), [[0.3, -2.0]])
    np.testing.assert_allclose(np.asarray(scale), [[np.log(2.0) + 1e-3, np.log1p(np.exp(5.0)) + 1e-3]], rtol=1e-6)
    np.testing.assert_allclose(np.asarray(distribution.mode(loc)), np.tanh([[0.3, -2.0]]), rtol=1e-6)
    raw, noise = distribution.sample(jax.random.key(0), loc, scale)
    np.testing.assert_allclose(np.asarray(raw), np.asarray(loc + scale * noise), rtol=1e-6)
    far = distribution.log_prob(jnp.array([[30.0, -30.0]]), loc, scale)
    assert np.isfinite(float(far[0]))
    # log|d tanh/du| at 30 is about 2 log 2 - 60 per dimension
    np.testing.assert_allclose(float(distribution.log_det_jacobian(jnp.array([30.0]))), 2 * np.log(2) - 60, rtol=1e-5)
