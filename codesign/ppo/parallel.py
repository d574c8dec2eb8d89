"""Data parallelism over the local devices of one host, written for jax 0.9 and 0.11 alike.

The env axis is sharded over a 1-D mesh (axis ``AXIS``); parameters, optimiser state, normaliser and
the iteration key are replicated. The training step runs under ``shard_map``: each device steps
its own envs and computes gradients on its own share of each minibatch; ``lax.pmean`` over
``AXIS`` averages gradients, loss metrics and advantage statistics, and ``lax.psum`` merges the
normaliser statistics, so every device applies the same update and parameters stay identical.
Neither ``jax.pmap`` nor ``device_put_replicated``/``device_put_sharded`` (gone in jax 0.10) is used.
"""

from __future__ import annotations

import inspect
from typing import Any, Callable

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from codesign.ppo.config import ConfigError

AXIS = "devices"
REPLICATED = P()
SHARDED = P(AXIS)


def resolve_num_devices(requested: int) -> int:
    """``requested`` devices, or all local ones when 0.

    Raises:
        ConfigError: more devices requested than this host has.
    """
    available = len(jax.local_devices())
    if requested == 0:
        return available
    if requested > available:
        raise ConfigError(f"num_devices = {requested} is not allowed: this host has {available} device(s)")
    return requested


def make_mesh(num_devices: int) -> Mesh:
    """A 1-D mesh over the first ``num_devices`` local devices."""
    return Mesh(np.asarray(jax.local_devices()[:num_devices]), (AXIS,))


def shard_map(fn: Callable[..., Any], mesh: Mesh, in_specs: Any, out_specs: Any) -> Callable[..., Any]:
    """``shard_map`` without replication checking, under whichever name this jax provides."""
    if hasattr(jax, "shard_map"):
        params = inspect.signature(jax.shard_map).parameters
        extra = {"check_vma": False} if "check_vma" in params else {}
        return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=out_specs, **extra)
    from jax.experimental.shard_map import shard_map as legacy  # jax < 0.6

    return legacy(fn, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_rep=False)


def full_shardings(mesh: Mesh, specs: Any, tree: Any) -> Any:
    """A ``NamedSharding`` for every leaf of ``tree``, from a prefix tree of ``PartitionSpec``."""
    return jax.tree.map(
        lambda spec, sub: jax.tree.map(lambda _: NamedSharding(mesh, spec), sub),
        specs,
        tree,
        is_leaf=lambda x: isinstance(x, P),
    )
