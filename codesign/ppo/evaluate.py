"""Deterministic evaluation rollouts (``tanh(loc)`` actions) on a separate set of envs.

Every evaluation of a run uses the same key, so successive evaluations see the same designs, commands
and noise and their returns are comparable. Each env counts only its first episode.
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
from jax import lax

from codesign.ppo import distribution
from codesign.ppo.networks import PPONetworks, PPOParams
from codesign.ppo.normalizer import NormalizerState, normalize
from codesign.ppo.wrappers import wrap_for_training


def make_evaluator(
    env: Any,
    networks: PPONetworks,
    *,
    num_envs: int,
    episode_length: int,
    min_std: float,
    normalize_observations: bool,
) -> Callable[[PPOParams, NormalizerState, jax.Array], dict[str, jax.Array]]:
    """Build a jitted ``(params, normalizer, key) -> metrics`` evaluation.

    Args:
        env: the raw (unwrapped) evaluation env.
        networks: the trained networks' functions.
        num_envs: envs evaluated in parallel.
        episode_length: steps per evaluation episode.
        min_std: the policy's minimum scale (only ``loc`` is used, but the split needs it).
        normalize_observations: whether the policy expects normalised observations.

    Returns:
        A function ``(params, normalizer, key, env_data=None)`` giving ``eval/episode_return``, ``eval/episode_length`` and ``eval/reward/<name>``
        (means over envs of the first episode).
    """
    def run(params: PPOParams, normalizer: NormalizerState, key: jax.Array, env_data: Any = None) -> dict[str, jax.Array]:
        # env_data: the env's bank arrays as an argument (`QuadrupedEnv.bank_arrays`), not constants
        wrapped = wrap_for_training(env if env_data is None else env.with_bank_arrays(env_data), episode_length)
        state = jax.vmap(wrapped.reset)(jax.random.split(key, num_envs))

        def one_step(carry: tuple, _: None) -> tuple[tuple, None]:
            state, alive, ret, length, sums = carry
            obs = normalize(normalizer, state.obs) if normalize_observations else state.obs
            loc, _ = distribution.loc_and_scale(networks.policy_apply(params.policy, obs), min_std)
            nxt = jax.vmap(wrapped.step)(state, distribution.mode(loc))
            ret = ret + alive * nxt.reward
            length = length + alive
            sums = {k: sums[k] + alive * v for k, v in nxt.metrics.items()}
            return (nxt, alive * (1.0 - nxt.done), ret, length, sums), None

        zeros = jnp.zeros((num_envs,), jnp.float32)
        sums = {k: zeros for k in state.metrics}
        carry = (state, jnp.ones((num_envs,), jnp.float32), zeros, zeros, sums)
        (_, _, ret, length, sums), _ = lax.scan(one_step, carry, None, length=episode_length)
        out = {"eval/episode_return": jnp.mean(ret), "eval/episode_length": jnp.mean(length)}
        out.update({f"eval/reward/{k}": jnp.mean(v / jnp.maximum(length, 1.0)) for k, v in sums.items()})
        return out

    return jax.jit(run)
