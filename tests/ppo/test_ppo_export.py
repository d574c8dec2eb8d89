"""Export arrays reproduce load_policy; format checks and refusals."""

from __future__ import annotations

import dataclasses
import functools
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from codesign.ppo import ExportError, PPOConfig, list_checkpoints, load_policy, policy_arrays
from codesign.ppo.networks import make_ppo_networks
from codesign.ppo.normalizer import init_normalizer, update_normalizer


def _numpy_policy(arrays, obs):
    """What the bundle writer builds, in float64 numpy."""
    x = np.clip((obs - arrays["obs_mean"]) / arrays["obs_std"], -5.0, 5.0).astype(np.float64)
    layers = arrays["layers"]
    for layer in layers[:-1]:
        x = x @ layer["w"] + layer["b"]
        x = x / (1.0 + np.exp(-x))  # silu
    out = x @ layers[-1]["w"] + layers[-1]["b"]
    return np.tanh(out[..., : out.shape[-1] // 2])


def _observations(arrays):
    rng = np.random.default_rng(0)
    n = arrays["obs_mean"].shape[0]
    typical = arrays["obs_mean"] + arrays["obs_std"] * rng.normal(size=(256, n))
    extreme = arrays["obs_mean"] + arrays["obs_std"] * rng.normal(scale=40.0, size=(64, n))  # hits the clip
    return np.concatenate([typical, extreme]).astype(np.float32)


def test_arrays_format(fast_run):
    path = list_checkpoints(fast_run["out"] / "checkpoints")[-1]
    arrays = policy_arrays(path)
    assert set(arrays) == {"obs_mean", "obs_std", "layers", "activation"}
    assert arrays["activation"] == "silu"
    assert arrays["obs_mean"].shape == arrays["obs_std"].shape == (3,)
    assert [(layer["w"].shape, layer["b"].shape) for layer in arrays["layers"]] == [
        ((3, 16), (16,)), ((16, 16), (16,)), ((16, 2), (2,))]  # last layer: loc and raw scale of 1 action
    assert all(layer["w"].dtype == np.float32 for layer in arrays["layers"])
    var = np.asarray(fast_run["result"].normalizer.var, np.float32)
    np.testing.assert_array_equal(arrays["obs_std"], np.sqrt(var + np.float32(1e-8)))
    # from the in-memory result: the same arrays
    from_result = policy_arrays(fast_run["result"])
    np.testing.assert_array_equal(from_result["obs_mean"], arrays["obs_mean"])
    for a, b in zip(from_result["layers"], arrays["layers"]):
        np.testing.assert_array_equal(a["w"], b["w"])


def test_arrays_reproduce_load_policy(fast_run):
    path = list_checkpoints(fast_run["out"] / "checkpoints")[-1]
    arrays = policy_arrays(path)
    policy = load_policy(path)
    obs = _observations(arrays)
    expected = _numpy_policy(arrays, obs)
    np.testing.assert_allclose(np.asarray(policy(obs)), expected, atol=2e-6)
    np.testing.assert_allclose(np.asarray(jax.jit(policy)(obs)), expected, atol=2e-6)
    np.testing.assert_allclose(np.asarray(policy(obs[0])), expected[0], atol=2e-6)  # unbatched obs
    np.testing.assert_allclose(np.asarray(fast_run["result"].policy()(obs)), expected, atol=2e-6)
    assert np.all(np.abs(expected) < 1.0) and np.std(expected) > 1e-3  # a real, non-constant policy


@functools.lru_cache(maxsize=None)
def _fake_result():
    """A TrainResult-like object with random parameters and a fitted normaliser (no training)."""
    cfg = PPOConfig(num_envs=4, batch_size=2, num_minibatches=2,
                    network={"policy_hidden_sizes": [8], "value_hidden_sizes": [8]})
    networks = make_ppo_networks(4, 2, cfg.network)
    data = jax.random.normal(jax.random.key(2), (50, 4)) * 3.0 + 1.0
    normalizer = jax.jit(update_normalizer)(init_normalizer(4), data)
    return SimpleNamespace(params=jax.jit(networks.init)(jax.random.key(1)), normalizer=normalizer, config=cfg,
                           networks=networks)


def test_exports_a_result_without_training():
    fake = _fake_result()
    arrays = policy_arrays(fake)
    obs = _observations(arrays)

    @jax.jit
    def direct(o):  # the network applied by hand: normalise, MLP, tanh of the first half
        x = jnp.clip((o - fake.normalizer.mean) / jnp.sqrt(fake.normalizer.var + 1e-8), -5, 5)
        return jnp.tanh(fake.networks.policy_apply(fake.params.policy, x)[..., :2])

    ours = np.asarray(direct(obs))
    np.testing.assert_allclose(_numpy_policy(arrays, obs), ours, atol=2e-6)


def test_export_refusals():
    fake = _fake_result()
    unnormalised = SimpleNamespace(**{**vars(fake), "config": fake.config.replace(normalize_observations=False)})
    with pytest.raises(ExportError, match="without observation normalisation"):
        policy_arrays(unnormalised)
    custom = SimpleNamespace(**{**vars(fake), "networks": dataclasses.replace(fake.networks, kind="transformer")})
    with pytest.raises(ExportError, match="network kind 'transformer' is not the default MLP"):
        policy_arrays(custom)
    with pytest.raises(TypeError, match="expected a checkpoint path, Checkpoint or TrainResult"):
        policy_arrays(42)
