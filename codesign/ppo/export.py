"""Policy export: plain numpy arrays for the ONNX bundle writer, and a standalone policy loader.

``policy_arrays`` returns exactly::

    {"obs_mean": (n,), "obs_std": (n,),
     "layers": [{"w": (in, out), "b": (out,)}, ...],
     "activation": "silu"}

all float32, where the policy is::

    x = clip((obs - obs_mean) / obs_std, -5, 5)          # obs_std = sqrt(var + 1e-8), precomputed
    for layer in layers[:-1]: x = activation(x @ w + b)
    out = x @ layers[-1]["w"] + layers[-1]["b"]           # 2 * action_size numbers
    action = tanh(out[:action_size])                      # deterministic action = tanh(loc)
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, Callable, Hashable

import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization

from codesign.ppo import distribution
from codesign.ppo.config import PPOConfig, config_from_dict
from codesign.ppo.networks import NetworkFactory, PPONetworks, make_ppo_networks
from codesign.ppo.normalizer import NormalizerState, normalize, obs_std


class ExportError(ValueError):
    """The policy cannot be exported in the bundle format."""


@dataclasses.dataclass(frozen=True, eq=False)
class Policy:
    """A deterministic, jit-able ``obs (..., n) -> tanh(loc) (..., action_size)``.

    ``apply(args, obs)`` is one function for every policy of one ``structure`` (network kind, sizes,
    activation, normalisation) and ``args`` holds what differs (parameters, normaliser). A compiled
    program that takes ``args`` as an argument (``codesign.rollout``) so serves every policy of that
    architecture, and its XLA program is the same from one process to the next (the persistent
    compilation cache finds it), where weights closed over as constants make a new program per policy.
    """

    apply: Callable[[Any, jax.Array], jax.Array]
    args: Any
    structure: Hashable | None  # None: a custom network, shared by nothing

    def __call__(self, obs: jax.Array) -> jax.Array:
        return self.apply(self.args, obs)


def make_policy(
    networks: PPONetworks, policy_params: Any, normalizer: NormalizerState, config: PPOConfig
) -> Policy:
    """The deterministic policy of `networks` with these parameters and normaliser."""
    normalize_obs, min_std = bool(config.normalize_observations), config.network.min_std

    def apply(args: Any, obs: jax.Array) -> jax.Array:
        params, norm = args
        x = jnp.asarray(obs, jnp.float32)
        if normalize_obs:
            x = normalize(norm, x)
        loc, _ = distribution.loc_and_scale(networks.policy_apply(params, x), min_std)
        return distribution.mode(loc)

    structure = None
    if networks.kind == "mlp":  # the default factory: its functions follow from the config alone
        shapes = tuple((tuple(map(str, path)), tuple(leaf.shape))
                       for path, leaf in jax.tree_util.tree_leaves_with_path(policy_params))
        structure = ("mlp", shapes, networks.config, normalize_obs)
    return Policy(apply=apply, args=(policy_params, normalizer), structure=structure)


def _normalizer_from(saved: dict[str, Any]) -> NormalizerState:
    return NormalizerState(mean=jnp.asarray(saved["mean"]), var=jnp.asarray(saved["var"]),
                           count=jnp.asarray(saved["count"]))


def _parts(source: Any) -> tuple[Any, NormalizerState, PPOConfig, str]:
    """(policy params, normaliser, config, network kind) of a checkpoint path, Checkpoint or TrainResult."""
    from codesign.ppo.checkpoint import Checkpoint, load_checkpoint

    if isinstance(source, (str, os.PathLike)):
        source = load_checkpoint(Path(source))
    if isinstance(source, Checkpoint):
        config = config_from_dict(source.ppo_config)
        return (source.policy["params"], _normalizer_from(source.policy["normalizer"]), config,
                str(source.meta["network_kind"]))
    if all(hasattr(source, name) for name in ("params", "normalizer", "config", "networks")):
        return source.params.policy, source.normalizer, source.config, source.networks.kind
    raise TypeError(f"expected a checkpoint path, Checkpoint or TrainResult, got {type(source).__name__}")


def _mlp_layers(policy_params: Any) -> list[dict[str, np.ndarray]]:
    tree = serialization.to_state_dict(policy_params).get("params", {})
    hidden = sorted((k for k in tree if k.startswith("hidden_")), key=lambda k: int(k.split("_", 1)[1]))
    if "output" not in tree or [f"hidden_{i}" for i in range(len(hidden))] != hidden:
        raise ExportError(f"policy parameters are not the default MLP (layers {sorted(tree)})")
    layers = [{"w": np.asarray(tree[name]["kernel"], np.float32), "b": np.asarray(tree[name]["bias"], np.float32)}
              for name in hidden + ["output"]]
    for before, after in zip(layers, layers[1:]):
        if before["w"].shape[1] != after["w"].shape[0]:
            raise ExportError("policy layers do not chain (inconsistent widths)")
    return layers


def policy_arrays(source: Any) -> dict[str, Any]:
    """The bundle writer's arrays for a checkpoint path, ``Checkpoint`` or ``TrainResult``.

    Raises:
        ExportError: a custom network, or a run trained without observation normalisation.
        CheckpointError: the checkpoint file is damaged.
    """
    params, normalizer, config, kind = _parts(source)
    if kind != "mlp":
        raise ExportError(f"network kind {kind!r} is not the default MLP; the bundle format needs it")
    if not config.normalize_observations:
        raise ExportError("the run was trained without observation normalisation; the bundle format "
                          "always applies clip((obs - mean) / std, -5, 5)")
    return {
        "obs_mean": np.asarray(normalizer.mean, np.float32),
        "obs_std": np.asarray(obs_std(normalizer), np.float32),
        "layers": _mlp_layers(params),
        "activation": config.network.activation,
    }


def load_policy(path: str | os.PathLike[str], network_factory: NetworkFactory | None = None) -> Policy:
    """A deterministic, jit-able policy ``obs -> action`` from a checkpoint file.

    Args:
        path: a checkpoint written by ``train``.
        network_factory: needed only if the run used a custom factory.

    Raises:
        CheckpointError: the file is damaged.
        ExportError: a custom network and no factory given.
    """
    from codesign.ppo.checkpoint import load_checkpoint

    ckpt = load_checkpoint(path)
    config = config_from_dict(ckpt.ppo_config)
    kind = str(ckpt.meta["network_kind"])
    if kind != "mlp" and network_factory is None:
        raise ExportError(f"{path}: trained with a custom network ({kind!r}); pass its network_factory")
    factory = network_factory or make_ppo_networks
    networks = factory(int(ckpt.meta["observation_size"]), int(ckpt.meta["action_size"]), config.network)
    template = networks.policy_init(jax.random.key(0))
    params = serialization.from_state_dict(template, ckpt.policy["params"])
    return make_policy(networks, params, _normalizer_from(ckpt.policy["normalizer"]), config)
