"""Running mean/var equals numpy on the concatenated data, whatever the batch or device split."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from codesign.ppo.normalizer import init_normalizer, normalize, obs_std, update_normalizer


def _batches():
    rng = np.random.default_rng(3)
    return [rng.normal(loc=[3.0, -1.0, 100.0], scale=[0.5, 2.0, 7.0], size=(n, 3)).astype(np.float32)
            for n in (5, 64, 1, 300)]


def test_sequential_updates_equal_numpy_of_concatenation():
    state = init_normalizer(3)
    batches = _batches()
    for batch in batches:
        state = update_normalizer(state, jnp.asarray(batch))
    data = np.concatenate(batches).astype(np.float64)
    np.testing.assert_allclose(np.asarray(state.mean), data.mean(axis=0), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(state.var), data.var(axis=0), rtol=1e-4)
    assert float(state.count) == len(data)


def test_leading_axes_and_cross_device_merge():
    rng = np.random.default_rng(4)
    first = (rng.normal(size=(10, 2)) * 3.0 - 1.0).astype(np.float32)
    shards = (rng.normal(size=(4, 7, 6, 2)) * [1.0, 10.0] + [0.0, 5.0]).astype(np.float32)  # (devices, T, E, n)
    start = update_normalizer(init_normalizer(2), jnp.asarray(first))
    merged = jax.vmap(lambda shard: update_normalizer(start, shard, axis_name="d"), axis_name="d")(jnp.asarray(shards))
    data = np.concatenate([first, shards.reshape(-1, 2)]).astype(np.float64)
    for i in range(4):  # every "device" holds the statistics of the union of all shards
        np.testing.assert_allclose(np.asarray(merged.mean[i]), data.mean(axis=0), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(np.asarray(merged.var[i]), data.var(axis=0), rtol=1e-4)
        assert float(merged.count[i]) == len(data)


def test_normalize_formula_and_clip():
    state = update_normalizer(init_normalizer(2), jnp.asarray([[0.0, 1.0], [2.0, 1.0]]))
    # var = [1, 0]; std = sqrt(var + 1e-8)
    np.testing.assert_allclose(np.asarray(obs_std(state)), np.sqrt([1.0 + 1e-8, 1e-8]), rtol=1e-6)
    out = np.asarray(normalize(state, jnp.asarray([[3.0, 1.0], [-20.0, 1.001]])))
    np.testing.assert_allclose(out, [[2.0, 0.0], [-5.0, 5.0]], atol=1e-4)
    fresh = init_normalizer(2)
    np.testing.assert_allclose(np.asarray(normalize(fresh, jnp.asarray([0.5, -7.0]))), [0.5, -5.0], rtol=1e-6)
