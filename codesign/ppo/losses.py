"""GAE and the clipped PPO loss (pure functions over arrays).

GAE runs over the time axis (axis 0) of one iteration's rollout::

    termination_t = done_t * (1 - truncation_t)
    delta_t = r_t + gamma * (1 - termination_t) * V(final_obs_t) - V(obs_t)
    A_t     = delta_t + gamma * lambda * (1 - done_t) * A_{t+1},      A_T = 0
    return_t = A_t + V(obs_t)

``V(final_obs_t)`` is the value of the observation the transition produced *before* any auto-reset,
so a time-limit end (truncation) bootstraps from the true next state, a termination does not, and
either end stops the recursion. The last step of the rollout bootstraps from ``V(final_obs)`` too.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from flax import struct
from jax import lax

from codesign.ppo import distribution


def compute_gae(
    rewards: jax.Array,
    values: jax.Array,
    next_values: jax.Array,
    done: jax.Array,
    truncation: jax.Array,
    discounting: float,
    gae_lambda: float,
) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation.

    Args:
        rewards: ``(T, ...)`` rewards (already scaled).
        values: ``(T, ...)`` ``V(obs_t)``.
        next_values: ``(T, ...)`` ``V(final_obs_t)``.
        done: ``(T, ...)`` 1.0 where the episode ended at this step (termination or time limit).
        truncation: ``(T, ...)`` 1.0 where it ended on the time limit.
        discounting: gamma.
        gae_lambda: lambda.

    Returns:
        ``(advantages, returns)``, both ``(T, ...)``.
    """
    termination = done * (1.0 - truncation)
    deltas = rewards + discounting * (1.0 - termination) * next_values - values
    carry_on = discounting * gae_lambda * (1.0 - done)

    def backward(acc: jax.Array, xs: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        delta, cont = xs
        acc = delta + cont * acc
        return acc, acc

    _, advantages = lax.scan(backward, jnp.zeros_like(values[0]), (deltas, carry_on), reverse=True)
    return advantages, advantages + values


@struct.dataclass
class Minibatch:
    """Flat transitions ``(B, ...)`` for one gradient step (obs already normalised)."""

    obs: jax.Array
    raw_action: jax.Array
    noise: jax.Array
    log_prob: jax.Array
    advantage: jax.Array
    returns: jax.Array


@struct.dataclass
class LossConfig:
    """The constants of the loss (static under jit)."""

    clipping_epsilon: float = struct.field(pytree_node=False)
    entropy_cost: float = struct.field(pytree_node=False)
    value_loss_coef: float = struct.field(pytree_node=False)
    min_std: float = struct.field(pytree_node=False)


def ppo_loss(
    params: object,
    batch: Minibatch,
    policy_apply: Callable[..., jax.Array],
    value_apply: Callable[..., jax.Array],
    cfg: LossConfig,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Clipped surrogate + value loss - entropy bonus, averaged over the minibatch.

    ``batch.advantage`` must already be normalised if advantage normalisation is wanted (the
    trainer does it with cross-device statistics).

    Returns:
        ``(total_loss, aux)`` with aux keys ``loss/policy``, ``loss/value``, ``loss/entropy``,
        ``policy/approx_kl``, ``policy/clip_fraction``, ``policy/action_std``.
    """
    loc, scale = distribution.loc_and_scale(policy_apply(params.policy, batch.obs), cfg.min_std)
    new_log_prob = distribution.log_prob(batch.raw_action, loc, scale)
    log_ratio = new_log_prob - batch.log_prob
    ratio = jnp.exp(log_ratio)
    eps = cfg.clipping_epsilon
    surrogate = jnp.minimum(ratio * batch.advantage, jnp.clip(ratio, 1.0 - eps, 1.0 + eps) * batch.advantage)
    policy_loss = -jnp.mean(surrogate)
    value = value_apply(params.value, batch.obs)
    value_loss = 0.5 * jnp.mean(jnp.square(batch.returns - value))
    entropy = jnp.mean(distribution.entropy(loc, scale, batch.noise))
    total = policy_loss + cfg.value_loss_coef * value_loss - cfg.entropy_cost * entropy
    aux = {
        "loss/policy": policy_loss,
        "loss/value": value_loss,
        "loss/entropy": entropy,
        "policy/approx_kl": jnp.mean(ratio - 1.0 - log_ratio),
        "policy/clip_fraction": jnp.mean((jnp.abs(ratio - 1.0) > eps).astype(jnp.float32)),
        "policy/action_std": jnp.mean(scale),
    }
    return total, aux
