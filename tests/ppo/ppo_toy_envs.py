"""Tiny pure-JAX envs for the PPO tests (single-env functions, as the protocol asks)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from codesign.ppo.env_api import State


class PointMass:
    """A 2-D point mass that must reach and hold a commanded velocity.

    Per episode, ``reset`` draws the command (vx, vy) in [-1, 1]^2 and a mass in [0.5, 2] (the
    "design", observed). Action = force / 2 N. Reward = exp(-|v - cmd|^2 / 0.25) - 0.01 |a|^2.
    No termination: episodes end on the time limit only.
    """

    observation_size = 5
    action_size = 2
    dt = 0.1
    damping = 0.5
    max_force = 2.0

    def reset(self, rng: jax.Array) -> State:
        cmd_key, mass_key = jax.random.split(rng)
        cmd = jax.random.uniform(cmd_key, (2,), minval=-1.0, maxval=1.0)
        mass = jax.random.uniform(mass_key, (), minval=0.5, maxval=2.0)
        info = {"cmd": cmd, "mass": mass}
        vel = jnp.zeros((2,))
        zero = jnp.zeros(())
        return State(obs=self._obs(vel, info), reward=zero, done=zero,
                     metrics={"tracking": zero, "action_cost": zero}, info=info, pipeline_state=vel)

    def step(self, state: State, action: jax.Array) -> State:
        vel, info = state.pipeline_state, state.info
        force = self.max_force * action
        vel = vel + self.dt * (force / info["mass"] - self.damping * vel)
        tracking = jnp.exp(-jnp.sum(jnp.square(vel - info["cmd"])) / 0.25)
        action_cost = -0.01 * jnp.sum(jnp.square(action))
        return state.replace(obs=self._obs(vel, info), reward=tracking + action_cost, done=jnp.zeros(()),
                             metrics={"tracking": tracking, "action_cost": action_cost}, pipeline_state=vel)

    @staticmethod
    def _obs(vel: jax.Array, info: dict) -> jax.Array:
        return jnp.concatenate([vel, info["cmd"], info["mass"][None]])


class Fast:
    """brax-``fast``-like plumbing env: reward for matching a per-episode target, random termination.

    ``reset`` draws ``target`` in [-0.8, 0.8] and ``horizon`` in {3..8}; the episode terminates
    (done = 1, not a truncation) when ``t`` reaches ``horizon``. With episode_length 6, episodes with
    horizon 7 or 8 end by truncation instead. obs = [t / 10, target, 1].
    """

    observation_size = 3
    action_size = 1

    def reset(self, rng: jax.Array) -> State:
        target_key, horizon_key = jax.random.split(rng)
        info = {"target": jax.random.uniform(target_key, (), minval=-0.8, maxval=0.8),
                "horizon": jax.random.randint(horizon_key, (), 3, 9), "t": jnp.zeros((), jnp.int32)}
        zero = jnp.zeros(())
        return State(obs=self._obs(info), reward=zero, done=zero, metrics={"match": zero}, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        info = dict(state.info)
        info["t"] = info["t"] + 1
        match = 1.0 - jnp.square(action[0] - info["target"])
        done = (info["t"] >= info["horizon"]).astype(jnp.float32)
        return state.replace(obs=self._obs(info), reward=match, done=done, metrics={"match": match}, info=info)

    @staticmethod
    def _obs(info: dict) -> jax.Array:
        return jnp.stack([info["t"] / 10.0, info["target"], jnp.ones(())])
