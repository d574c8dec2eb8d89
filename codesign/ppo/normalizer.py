"""Running observation mean/variance, merged batch-wise and across devices.

``normalize(obs) = clip((obs - mean) / std, -5, 5)`` with ``std = sqrt(var + 1e-8)`` and ``var`` the
population variance (numpy's ``var``, ddof 0) of every observation seen so far. The bundle exporter
reproduces exactly this formula; ``obs_std`` below is the single place it is computed.

Updates use the parallel (Chan et al.) merge of (count, mean, variance): the statistics after an
update equal numpy's mean/var of all data seen, whatever the batch and device split.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct
from jax import lax

STD_EPS = 1e-8
CLIP = 5.0


@struct.dataclass
class NormalizerState:
    """Running statistics of the observations.

    Attributes:
        mean: ``(n,)`` float32 running mean.
        var: ``(n,)`` float32 running population variance (1 before any data: the identity).
        count: float32 scalar, number of observations merged so far.
    """

    mean: jax.Array
    var: jax.Array
    count: jax.Array


def init_normalizer(size: int) -> NormalizerState:
    """Statistics of no data: mean 0, var 1 (so ``normalize`` is nearly the identity, then clipped)."""
    return NormalizerState(
        mean=jnp.zeros((size,), jnp.float32), var=jnp.ones((size,), jnp.float32), count=jnp.zeros((), jnp.float32)
    )


def _sum(x: jax.Array, axis_name: str | None) -> jax.Array:
    return x if axis_name is None else lax.psum(x, axis_name)


def update_normalizer(
    state: NormalizerState, batch: jax.Array, axis_name: str | None = None
) -> NormalizerState:
    """Merge a batch ``(..., n)`` into the running statistics.

    Args:
        state: current statistics.
        batch: observations; all leading axes are data axes.
        axis_name: a mapped device axis to merge over (inside ``shard_map``/``pmap``); every device
            passes its own shard and all get the statistics of the union.

    Returns:
        Statistics of all data seen plus ``batch`` (and the other devices' batches).
    """
    flat = jnp.reshape(batch, (-1, batch.shape[-1])).astype(jnp.float32)
    n = _sum(jnp.asarray(flat.shape[0], jnp.float32), axis_name)
    batch_mean = _sum(jnp.sum(flat, axis=0), axis_name) / n
    batch_m2 = _sum(jnp.sum(jnp.square(flat - batch_mean), axis=0), axis_name)
    total = state.count + n
    delta = batch_mean - state.mean
    mean = state.mean + delta * (n / total)
    m2 = state.var * state.count + batch_m2 + jnp.square(delta) * (state.count * n / total)
    return NormalizerState(mean=mean, var=m2 / total, count=total)


def obs_std(state: NormalizerState) -> jax.Array:
    """``sqrt(var + 1e-8)``."""
    return jnp.sqrt(state.var + STD_EPS)


def normalize(state: NormalizerState, obs: jax.Array) -> jax.Array:
    """``clip((obs - mean) / sqrt(var + 1e-8), -5, 5)``."""
    return jnp.clip((obs - state.mean) / obs_std(state), -CLIP, CLIP)
