"""Episode limits and auto-reset for single-env states (the trainer vmaps them).

``EpisodeWrapper`` counts steps, ends an episode at ``episode_length`` and marks that end as a
*truncation* (so the value is bootstrapped rather than cut to zero). ``AutoReset`` re-runs the
inner env's ``reset`` with a fresh per-env key whenever that env is done: the env re-draws all its
per-episode randomisation (its design, friction...) there, and the other envs are untouched. Both
keep the wrapped env's own ``info`` untouched in ``EpisodeInfo.env``. There is no action repeat:
one wrapper step is one env step.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from codesign.ppo.env_api import Env, State


@struct.dataclass
class EpisodeInfo:
    """``State.info`` of a wrapped env.

    Attributes:
        env: the wrapped env's own ``info``, untouched.
        steps: int32 steps since the last reset (0 after a reset).
        truncation: float32, 1.0 where the transition that produced this state hit the time limit
            without the env terminating; 0.0 otherwise (and after a reset).
        final_obs: the observation the transition produced, before any auto-reset; equal to
            ``obs`` unless the env was just reset. The trainer bootstraps the value from it.
        reset_key: per-env PRNG key from which the next reset draws; ``AutoReset`` consumes it.
        pending: the episode start ``AutoReset`` swaps in when this env is done (a ``Pending``,
            computed from ``reset_key`` by ``AutoReset.refresh``); None below ``AutoReset``.
    """

    env: Any
    steps: jax.Array
    truncation: jax.Array
    final_obs: jax.Array
    reset_key: jax.Array
    pending: Any = None


@struct.dataclass
class Pending:
    """A precomputed episode start: what ``reset(reset_key)`` returned."""

    obs: jax.Array
    pipeline_state: Any
    env: Any
    reset_key: jax.Array


class _Wrapper:
    """Passes the wrapped env's observation and action sizes through."""

    env: Any

    @property
    def observation_size(self) -> int:
        """Same as the wrapped env."""
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        """Same as the wrapped env."""
        return self.env.action_size

    @property
    def design_space(self) -> dict | None:
        """The wrapped env's design space record (name, sha256, file), if it has one: what the trainer
        writes into checkpoint meta and checks on a resume."""
        return getattr(self.env, "design_space", None)


class EpisodeWrapper(_Wrapper):
    """Ends episodes after ``episode_length`` steps and flags those ends as truncations.

    Args:
        env: the env to wrap (see ``codesign.ppo.env_api``).
        episode_length: steps per episode, >= 1.

    Raises:
        ValueError: ``episode_length`` is not a positive int.
    """

    def __init__(self, env: Env, episode_length: int) -> None:
        if isinstance(episode_length, bool) or not isinstance(episode_length, int) or episode_length < 1:
            raise ValueError(f"episode_length must be an int >= 1, got {episode_length!r}")
        self.env = env
        self.episode_length = episode_length

    def reset(self, rng: jax.Array) -> State:
        """Reset the env with a key split from ``rng``; keep the other half for the next reset."""
        next_key, env_key = jax.random.split(rng)
        state = self.env.reset(env_key)
        info = EpisodeInfo(
            env=state.info,
            steps=jnp.zeros((), jnp.int32),
            truncation=jnp.zeros((), jnp.float32),
            final_obs=state.obs,
            reset_key=next_key,
        )
        return state.replace(info=info, done=jnp.asarray(state.done, jnp.float32))

    def step(self, state: State, action: jax.Array) -> State:
        """Step the env; set ``done`` and ``truncation`` on the time limit."""
        info: EpisodeInfo = state.info
        inner = self.env.step(state.replace(info=info.env), action)
        steps = info.steps + 1
        env_done = jnp.asarray(inner.done, jnp.float32)
        time_up = (steps >= self.episode_length).astype(jnp.float32)
        truncation = time_up * (1.0 - env_done)
        new_info = info.replace(env=inner.info, steps=steps, truncation=truncation, final_obs=inner.obs)
        return inner.replace(info=new_info, done=jnp.maximum(env_done, time_up))


def _merges_itself(x: Any) -> bool:
    """A pytree node with its own ``where(done, other)`` (``mjx.Data``), merged by it as a whole."""
    return not isinstance(x, jax.Array) and callable(getattr(x, "where", None))


def _select(done: jax.Array, on_done: Any, otherwise: Any) -> Any:
    """Leaf-wise ``where(done, on_done, otherwise)``, broadcasting ``done`` over trailing axes.

    For one env (a scalar ``done``, as under the trainer's vmap), a node that merges itself
    (``mjx.Data``) does: MJX-Warp's Data holds buffers shared by all envs of a call (the contact
    pool), which a leaf-wise ``where`` would wrongly give an env axis; for MJX-JAX it is the same
    leaf-wise ``where``.
    """

    def pick(a: Any, b: Any) -> Any:
        if _merges_itself(b) and jnp.ndim(done) == 0:
            return b.where(done, a)
        if _merges_itself(b):
            return jax.tree.map(pick, a, b)
        cond = jnp.reshape(done, done.shape + (1,) * (jnp.ndim(b) - done.ndim))
        return jnp.where(cond, a, b)

    return jax.tree.map(pick, on_done, otherwise, is_leaf=_merges_itself)


class AutoReset(_Wrapper):
    """Starts a new episode for an env the step it is done, from a precomputed reset.

    ``reset`` under ``vmap`` would run for every env on every step (the result is only selected
    where done), which costs about a quarter of an MJX step here. So each env carries its next
    episode start in ``info.pending``, computed by ``refresh`` from its ``reset_key``; the trainer
    calls ``refresh`` once per unroll, not per step. The draws are those of calling ``reset`` at
    the step itself (same key, same result), except that an env done twice within one unroll
    starts both episodes alike.

    The returned state keeps the finished transition's ``reward``, ``done``, ``metrics`` and
    ``info.truncation`` and ``info.final_obs``; its ``obs``, ``pipeline_state``, ``info.env``,
    ``info.steps`` and ``info.reset_key`` are the fresh episode's. Not-done envs pass through
    unchanged.

    Args:
        env: an ``EpisodeWrapper`` (or any env whose ``info`` is an ``EpisodeInfo``).
    """

    def __init__(self, env: Any) -> None:
        self.env = env

    def reset(self, rng: jax.Array) -> State:
        """Reset the inner env and precompute the next episode start.

        Raises:
            TypeError: the inner env does not produce an ``EpisodeInfo``.
        """
        state = self.env.reset(rng)
        if not isinstance(state.info, EpisodeInfo):
            raise TypeError("AutoReset must wrap an EpisodeWrapper (its state.info must be an EpisodeInfo)")
        return self.refresh(state)

    def refresh(self, state: State) -> State:
        """Recompute ``info.pending`` from ``info.reset_key`` (the next episode start)."""
        fresh = self.env.reset(state.info.reset_key)
        pending = Pending(obs=fresh.obs, pipeline_state=fresh.pipeline_state, env=fresh.info.env,
                          reset_key=fresh.info.reset_key)
        return state.replace(info=state.info.replace(pending=pending))

    def step(self, state: State, action: jax.Array) -> State:
        """Step; where done, replace the episode by the pending start."""
        stepped = self.env.step(state, action)
        fresh: Pending = stepped.info.pending
        done = stepped.done > 0
        info = stepped.info.replace(
            env=_select(done, fresh.env, stepped.info.env),
            steps=jnp.where(done, jnp.zeros_like(stepped.info.steps), stepped.info.steps),
            final_obs=stepped.obs,
            reset_key=_select(done, fresh.reset_key, stepped.info.reset_key),
        )
        return stepped.replace(
            obs=_select(done, fresh.obs, stepped.obs),
            pipeline_state=_select(done, fresh.pipeline_state, stepped.pipeline_state),
            info=info,
        )


def wrap_for_training(env: Env, episode_length: int) -> AutoReset:
    """The wrapper stack the trainer and evaluator use: ``AutoReset(EpisodeWrapper(env))``.

    Raises:
        TypeError: ``env`` is already wrapped (pass the raw env).
    """
    if isinstance(env, (EpisodeWrapper, AutoReset)):
        raise TypeError("pass the raw env: the trainer adds EpisodeWrapper and AutoReset itself")
    return AutoReset(EpisodeWrapper(env, episode_length))
