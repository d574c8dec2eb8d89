"""The environment protocol the PPO trainer consumes.

An environment is any object with these four members::

    observation_size: int            # length of State.obs (a flat float vector)
    action_size: int                 # length of the action vector, each entry in [-1, 1]
    reset(rng) -> State              # pure, jit-able
    step(state, action) -> State     # pure, jit-able

**Single-env, not batched.** ``reset`` and ``step`` describe ONE environment: ``rng`` is a single
JAX PRNG key (a typed key from ``jax.random.key``; every ``jax.random`` function accepts it), ``obs``
has shape ``(observation_size,)``, ``reward`` and ``done`` are scalars. The trainer ``jax.vmap``\\ s
them over the env axis and shards that axis over devices, so an env never sees a batch dimension
and never needs to know how many copies run.

**State fields** (``State`` below, a ``flax.struct.dataclass``):

- ``obs``: float32 ``(observation_size,)``.
- ``reward``: float32 scalar, the reward of the transition that produced this state
  (0 after ``reset``).
- ``done``: float32 scalar, 1.0 when the transition ended the episode by *termination* (fall,
  joint limit...). Time limits are not the env's job: ``EpisodeWrapper`` adds them.
- ``metrics``: ``dict[str, jax.Array]`` of float32 scalars, e.g. each weighted reward term. The keys
  must be the same after ``reset`` and after ``step`` (fill them with 0 in ``reset``). The trainer
  logs the per-step mean of each key as ``reward/<name>``.
- ``info``: env-private pytree (any structure, the same after ``reset`` and ``step``). Wrappers never
  put keys into it; they nest it (see ``codesign.ppo.wrappers.EpisodeInfo.env``).
- ``pipeline_state``: env-private pytree, typically the physics state (``mjx.Data``).

**Randomisation.** Everything an env randomises per episode (a design, friction, gains...) must be
drawn inside ``reset`` from its ``rng`` and kept in ``info``/``pipeline_state``. The trainer never
calls a separate randomisation function: ``AutoReset`` calls ``reset`` again with a fresh per-env key
whenever that env's episode ends, so each env re-draws its design at every reset (brax draws once
per run).

**Wrapped state.** The trainer runs ``AutoReset(EpisodeWrapper(env, episode_length))``. Its states
are ``State``\\ s whose ``info`` is an ``EpisodeInfo`` with ``truncation`` (1.0 where the episode
ended on the time limit, used to bootstrap the value), ``steps``, ``final_obs`` (the observation
before an auto-reset) and ``reset_key``; the env's own info is ``info.env``.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import jax
from flax import struct


@struct.dataclass
class State:
    """One environment's state (see the module docstring for each field's contract)."""

    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict[str, jax.Array]
    info: Any
    pipeline_state: Any = None


@runtime_checkable
class Env(Protocol):
    """A single, unbatched environment with pure ``reset`` and ``step``."""

    @property
    def observation_size(self) -> int:
        """Length of ``State.obs``."""
        ...

    @property
    def action_size(self) -> int:
        """Length of the action vector (entries in [-1, 1])."""
        ...

    def reset(self, rng: jax.Array) -> State:
        """Start an episode; draw all per-episode randomisation from ``rng``."""
        ...

    def step(self, state: State, action: jax.Array) -> State:
        """Advance one control step."""
        ...


def check_env(env: Any) -> None:
    """Refuse an object that does not follow the protocol, before anything is compiled.

    Args:
        env: the candidate environment.

    Raises:
        TypeError: a member is missing or a size is not a positive int.
    """
    missing = [name for name in ("observation_size", "action_size", "reset", "step") if not hasattr(env, name)]
    if missing:
        raise TypeError(f"env {type(env).__name__} lacks {', '.join(missing)} (see codesign/ppo/env_api.py)")
    for name in ("observation_size", "action_size"):
        value = getattr(env, name)
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise TypeError(f"env.{name} must be a positive int, got {value!r}")
    for name in ("reset", "step"):
        if not callable(getattr(env, name)):
            raise TypeError(f"env.{name} must be callable")
