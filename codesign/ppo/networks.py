"""Actor and critic networks and the ``network_factory`` hook.

A network factory is ``factory(observation_size, action_size, network_config) -> PPONetworks``. The
trainer only calls the four functions of ``PPONetworks``; the default factory ``make_ppo_networks``
builds two plain MLPs (SiLU by default) whose parameters the exporter can read layer by layer:
``params["params"]["hidden_<i>"]`` then ``params["params"]["output"]``, each ``{"kernel": (in, out),
"bias": (out,)}``. The policy's output has ``2 * action_size`` entries: ``loc`` then the raw scale
(see ``codesign.ppo.distribution``). The critic's output is one value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

import jax
import jax.numpy as jnp
from flax import linen as nn
from flax import struct

from codesign.ppo.config import NetworkConfig

Params = Any

ACTIVATION_FNS: dict[str, Callable[[jax.Array], jax.Array]] = {
    "silu": jax.nn.silu,
    "tanh": jnp.tanh,
    "relu": jax.nn.relu,
    "elu": jax.nn.elu,
}


class MLP(nn.Module):
    """Dense layers ``hidden_0 .. hidden_{k-1}`` with an activation between, then a linear ``output``."""

    hidden_sizes: Sequence[int]
    output_size: int
    activation: str = "silu"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        act = ACTIVATION_FNS[self.activation]
        init = nn.initializers.lecun_uniform()
        for i, width in enumerate(self.hidden_sizes):
            x = act(nn.Dense(width, kernel_init=init, name=f"hidden_{i}")(x))
        return nn.Dense(self.output_size, kernel_init=init, name="output")(x)


@struct.dataclass
class PPOParams:
    """Trainable parameters: ``policy`` and ``value`` pytrees."""

    policy: Params
    value: Params


@dataclass(frozen=True)
class PPONetworks:
    """The four functions the trainer needs.

    Attributes:
        policy_init: ``key -> policy params``.
        policy_apply: ``(params, normalised obs (..., n)) -> (..., 2 * action_size)``.
        value_init: ``key -> value params``.
        value_apply: ``(params, normalised obs (..., n)) -> (...)`` state values.
        config: the network config the factory was given (stored in checkpoints).
        kind: "mlp" for the default factory (exportable); anything else for a custom one.
    """

    policy_init: Callable[[jax.Array], Params]
    policy_apply: Callable[[Params, jax.Array], jax.Array]
    value_init: Callable[[jax.Array], Params]
    value_apply: Callable[[Params, jax.Array], jax.Array]
    config: NetworkConfig
    kind: str = "mlp"

    def init(self, key: jax.Array) -> PPOParams:
        """Initialise both networks from one key."""
        policy_key, value_key = jax.random.split(key)
        return PPOParams(policy=self.policy_init(policy_key), value=self.value_init(value_key))


class NetworkFactory(Protocol):
    """``(observation_size, action_size, network_config) -> PPONetworks``."""

    def __call__(self, observation_size: int, action_size: int, config: NetworkConfig) -> PPONetworks:
        ...


def make_ppo_networks(observation_size: int, action_size: int, config: NetworkConfig) -> PPONetworks:
    """Default factory: MLP actor (``2 * action_size`` outputs) and MLP critic (1 output).

    Args:
        observation_size: input width.
        action_size: number of actions.
        config: hidden sizes and activation.

    Returns:
        The networks' init/apply functions.
    """
    policy = MLP(tuple(config.policy_hidden_sizes), 2 * action_size, config.activation)
    value = MLP(tuple(config.value_hidden_sizes), 1, config.activation)
    dummy = jnp.zeros((1, observation_size), jnp.float32)

    def value_apply(params: Params, obs: jax.Array) -> jax.Array:
        return jnp.squeeze(value.apply(params, obs), axis=-1)

    return PPONetworks(
        policy_init=lambda key: policy.init(key, dummy),
        policy_apply=policy.apply,
        value_init=lambda key: value.init(key, dummy),
        value_apply=value_apply,
        config=config,
        kind="mlp",
    )
