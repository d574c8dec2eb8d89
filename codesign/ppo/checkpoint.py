"""Checkpoints that resume a run exactly and refuse to load when damaged.

File layout (``<out_dir>/checkpoints/checkpoint_<iteration:08d>.ckpt``)::

    header  = struct "<8sIQ32s": magic b"DPPOCKPT", format version, payload length, sha256(payload)
    payload = flax.serialization msgpack of
        meta:       {format_version, iteration, env_steps, observation_size, action_size,
                     network_kind, has_env_state, jax_version, created}
        ppo_config: PPOConfig.to_dict() (its "network" table is the network config)
        policy:     {params, normalizer: {mean, var, count}}   <- all load_policy/export need
        value:      {params}
        state:      {leaves: {"00000": array, ...}, key_impls: {"00003": "threefry2x32", ...}}
                    every leaf of the TrainState (params, Adam state, normaliser, env states, per-env
                    keys, episode counters, iteration key, iteration) in tree-flatten order;
                    the env fields are absent when ``checkpoint_env_state`` is false
        history:    [{metric: float, ...}, ...] one dict per logged iteration

A file is written to a temporary name, fsynced and ``os.replace``\\ d into place, so a run killed at any
moment leaves only complete checkpoints (and perhaps a stale ``.tmp`` file, ignored and removed).
Loading checks magic, version, length and sha256 before parsing anything: a damaged file raises
``CheckpointError`` and nothing of it is used.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import logging
import os
import re
import struct as _struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import jax
import numpy as np
from flax import serialization

from codesign.ppo.ppo import ENV_FIELDS, TrainState

log = logging.getLogger(__name__)

MAGIC = b"DPPOCKPT"
FORMAT_VERSION = 1
HEADER = _struct.Struct("<8sIQ32s")
_NAME = re.compile(r"^checkpoint_(\d{8})\.ckpt$")


class CheckpointError(ValueError):
    """A checkpoint file is missing, damaged, or does not fit this env/config."""


@dataclass(frozen=True)
class Checkpoint:
    """A verified, parsed checkpoint (host numpy arrays)."""

    path: Path
    meta: dict[str, Any]
    ppo_config: dict[str, Any]
    policy: dict[str, Any]
    value: dict[str, Any]
    state: dict[str, Any]
    history: list[dict[str, float]]

    @property
    def iteration(self) -> int:
        """Iterations completed when it was written."""
        return int(self.meta["iteration"])

    @property
    def env_steps(self) -> int:
        """Env steps completed when it was written."""
        return int(self.meta["env_steps"])


def checkpoint_path(directory: Path, iteration: int) -> Path:
    """Canonical file name for an iteration."""
    return Path(directory) / f"checkpoint_{iteration:08d}.ckpt"


def _is_key(x: Any) -> bool:
    return jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key)


def _saved_part(state: TrainState, include_env: bool) -> TrainState:
    return state if include_env else state.replace(**{name: None for name in ENV_FIELDS})


def state_to_leaves(state: TrainState, include_env: bool) -> dict[str, Any]:
    """Flatten a train state into numbered host arrays (keys as raw key data)."""
    leaves = jax.tree_util.tree_leaves(_saved_part(state, include_env))
    arrays, impls = {}, {}
    for i, leaf in enumerate(leaves):
        name = f"{i:05d}"
        if _is_key(leaf):
            impls[name] = str(jax.random.key_impl(leaf))
            leaf = jax.random.key_data(leaf)
        arrays[name] = np.asarray(jax.device_get(leaf))
    return {"leaves": arrays, "key_impls": impls}


def encode(payload: dict[str, Any]) -> bytes:
    """Header + msgpack payload."""
    body = serialization.msgpack_serialize(payload)
    return HEADER.pack(MAGIC, FORMAT_VERSION, len(body), hashlib.sha256(body).digest()) + body


def decode(data: bytes, where: str) -> dict[str, Any]:
    """Verify and parse; raise ``CheckpointError`` on any damage."""
    if len(data) < HEADER.size:
        raise CheckpointError(f"{where}: truncated checkpoint ({len(data)} bytes; the header alone is {HEADER.size})")
    magic, version, length, digest = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise CheckpointError(f"{where}: not a Dogger PPO checkpoint (bad magic {magic!r})")
    if version != FORMAT_VERSION:
        raise CheckpointError(f"{where}: checkpoint format {version}, this code reads {FORMAT_VERSION}")
    body = data[HEADER.size:]
    if len(body) != length:
        raise CheckpointError(f"{where}: truncated or padded checkpoint: header says {length} payload bytes, "
                              f"file holds {len(body)}")
    if hashlib.sha256(body).digest() != digest:
        raise CheckpointError(f"{where}: checkpoint corrupted (sha256 of the payload does not match its header)")
    try:
        payload = serialization.msgpack_restore(body)
    except Exception as exc:  # noqa: BLE001 - any parse failure means the file is unusable
        raise CheckpointError(f"{where}: checkpoint payload does not parse: {exc}") from exc
    missing = {"meta", "ppo_config", "policy", "value", "state", "history"} - set(payload)
    if missing:
        raise CheckpointError(f"{where}: checkpoint lacks {', '.join(sorted(missing))}")
    return payload


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def save_checkpoint(
    directory: str | os.PathLike[str],
    state: TrainState,
    *,
    meta: dict[str, Any],
    ppo_config: dict[str, Any],
    history: list[dict[str, float]],
    keep: int,
) -> Path:
    """Write a checkpoint atomically and delete all but the newest ``keep``.

    Args:
        directory: the checkpoint folder (created if needed).
        state: the train state after ``meta["iteration"]`` iterations.
        meta: iteration, env_steps, observation_size, action_size, network_kind, has_env_state.
        ppo_config: ``PPOConfig.to_dict()``.
        history: logged metrics so far.
        keep: how many checkpoints to keep.

    Returns:
        The written file.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    params = jax.device_get(state.params)
    norm = jax.device_get(state.normalizer)
    payload = {
        "meta": {**meta, "format_version": FORMAT_VERSION, "jax_version": jax.__version__,
                 "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")},
        "ppo_config": ppo_config,
        "policy": {"params": serialization.to_state_dict(params.policy),
                   "normalizer": {"mean": np.asarray(norm.mean), "var": np.asarray(norm.var),
                                  "count": np.asarray(norm.count)}},
        "value": {"params": serialization.to_state_dict(params.value)},
        "state": state_to_leaves(state, bool(meta["has_env_state"])),
        "history": [dict(entry) for entry in history],
    }
    path = checkpoint_path(directory, int(meta["iteration"]))
    _write_atomic(path, encode(payload))
    for old in list_checkpoints(directory)[:-keep]:
        old.unlink(missing_ok=True)
    for stale in directory.glob(".checkpoint_*.tmp-*"):
        stale.unlink(missing_ok=True)
    log.info("checkpoint %s (iteration %d, %d env steps)", path, meta["iteration"], meta["env_steps"])
    return path


def list_checkpoints(directory: str | os.PathLike[str]) -> list[Path]:
    """Checkpoint files in ``directory``, oldest first (temporary files excluded)."""
    directory = Path(directory)
    if not directory.is_dir():
        return []
    return sorted(p for p in directory.iterdir() if _NAME.match(p.name))


def load_checkpoint(path: str | os.PathLike[str]) -> Checkpoint:
    """Read and verify one checkpoint file.

    Raises:
        CheckpointError: missing, truncated, corrupted or of another format.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint: {exc}") from exc
    payload = decode(data, str(path))
    return Checkpoint(path=path, meta=payload["meta"], ppo_config=payload["ppo_config"],
                      policy=payload["policy"], value=payload["value"], state=payload["state"],
                      history=list(payload["history"]))


def latest_checkpoint(directory: str | os.PathLike[str]) -> Checkpoint | None:
    """The newest checkpoint in ``directory`` that verifies; damaged newer ones are skipped with a warning."""
    for path in reversed(list_checkpoints(directory)):
        try:
            return load_checkpoint(path)
        except CheckpointError as exc:
            log.warning("skipping damaged checkpoint: %s", exc)
    return None


def restore_train_state(
    ckpt: Checkpoint,
    abstract: TrainState,
    shardings: TrainState,
    fresh_env_fields: Callable[[], dict[str, Any]] | None = None,
) -> TrainState:
    """Rebuild the device train state from a checkpoint, checking every leaf against the template.

    Args:
        ckpt: a loaded checkpoint.
        abstract: ``jax.eval_shape`` of a fresh state for this env and config.
        shardings: a ``NamedSharding`` per leaf of ``abstract``.
        fresh_env_fields: called when the checkpoint holds no env state; returns new env fields.

    Raises:
        CheckpointError: the checkpoint's arrays do not fit this env/network/optimiser.
    """
    has_env = bool(ckpt.meta["has_env_state"])
    template_leaves, treedef = jax.tree_util.tree_flatten(_saved_part(abstract, has_env))
    sharding_leaves = jax.tree_util.tree_leaves(_saved_part(shardings, has_env))
    saved, impls = ckpt.state["leaves"], ckpt.state["key_impls"]
    if len(saved) != len(template_leaves):
        raise CheckpointError(f"{ckpt.path}: holds {len(saved)} state arrays, this env/config needs "
                              f"{len(template_leaves)} (different env, network or optimiser?)")
    leaves = []
    for i, (tmpl, sharding) in enumerate(zip(template_leaves, sharding_leaves)):
        name = f"{i:05d}"
        value = np.asarray(saved[name])
        if _is_key(tmpl):
            value = jax.random.wrap_key_data(value, impl=impls[name])
        if value.shape != tmpl.shape or value.dtype != tmpl.dtype:
            raise CheckpointError(f"{ckpt.path}: state array {name} is {value.dtype}{list(value.shape)}, "
                                  f"this env/config needs {tmpl.dtype}{list(tmpl.shape)}")
        leaves.append(jax.device_put(value, sharding))
    state = jax.tree_util.tree_unflatten(treedef, leaves)
    if not has_env:
        if fresh_env_fields is None:
            raise CheckpointError(f"{ckpt.path}: holds no env state and no way to make one was given")
        state = state.replace(**fresh_env_fields())
    return state
