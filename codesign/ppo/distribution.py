"""Tanh-squashed diagonal Gaussian policy distribution (pure functions).

The policy network outputs ``2 * action_size`` numbers: the first half is ``loc``, the second a raw
scale turned into ``scale = softplus(raw) + min_std``. A pre-squash sample is
``u = loc + scale * noise`` with ``noise ~ N(0, I)``; the action is ``tanh(u)``; the deterministic
action is ``tanh(loc)``. Log-probabilities are of the squashed action, written in terms of ``u``
(the trainer stores ``u``, so no ``atanh`` of a saturated action is ever needed)::

    log p(tanh(u)) = log N(u; loc, scale) - sum_i log(1 - tanh(u_i)^2)

with ``log(1 - tanh(u)^2) = 2 * (log 2 - u - softplus(-2u))``, stable for large ``|u|``.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def loc_and_scale(output: jax.Array, min_std: float) -> tuple[jax.Array, jax.Array]:
    """Split a policy output ``(..., 2A)`` into ``loc`` and ``scale`` ``(..., A)``."""
    loc, raw_scale = jnp.split(output, 2, axis=-1)
    return loc, jax.nn.softplus(raw_scale) + min_std


def log_det_jacobian(raw_action: jax.Array) -> jax.Array:
    """``sum_i log |d tanh(u_i) / d u_i|`` over the last axis."""
    per_dim = 2.0 * (math.log(2.0) - raw_action - jax.nn.softplus(-2.0 * raw_action))
    return jnp.sum(per_dim, axis=-1)


def gaussian_log_prob(raw_action: jax.Array, loc: jax.Array, scale: jax.Array) -> jax.Array:
    """Log-density of the pre-squash Gaussian, summed over the last axis."""
    z = (raw_action - loc) / scale
    return jnp.sum(-0.5 * z * z - jnp.log(scale) - _HALF_LOG_2PI, axis=-1)


def log_prob(raw_action: jax.Array, loc: jax.Array, scale: jax.Array) -> jax.Array:
    """Log-density of the squashed action ``tanh(raw_action)``, with the tanh Jacobian correction."""
    return gaussian_log_prob(raw_action, loc, scale) - log_det_jacobian(raw_action)


def sample(key: jax.Array, loc: jax.Array, scale: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Draw ``(raw_action, noise)``; the env action is ``tanh(raw_action)``."""
    noise = jax.random.normal(key, loc.shape, loc.dtype)
    return loc + scale * noise, noise


def entropy(loc: jax.Array, scale: jax.Array, noise: jax.Array) -> jax.Array:
    """Single-sample estimate of the squashed distribution's entropy.

    ``H[tanh(u)] = H[u] + E[log |d tanh(u)/du|]``: the Gaussian part is exact, the Jacobian term is
    evaluated at the reparameterised sample ``loc + scale * noise`` (noise passed in, so the estimate
    is a deterministic, differentiable function of the policy output).
    """
    gaussian = jnp.sum(0.5 + _HALF_LOG_2PI + jnp.log(scale), axis=-1)
    return gaussian + log_det_jacobian(loc + scale * noise)


def mode(loc: jax.Array) -> jax.Array:
    """Deterministic action ``tanh(loc)``."""
    return jnp.tanh(loc)
