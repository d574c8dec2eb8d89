"""The jitted PPO core: training state, initialisation and one training iteration.

One iteration (``make_training_step``), on each device for its share of the envs:

1. unroll ``unrolls_per_iteration * unroll_length`` steps with ``lax.scan`` over the vmapped,
   auto-resetting env, sampling from the tanh-Gaussian policy with per-env keys;
2. GAE over the whole unroll (``losses.compute_gae``), bootstrapping from ``V(final_obs)``;
3. ``num_updates_per_batch`` epochs: shuffle the transitions, split them into ``num_minibatches``
   minibatches, one Adam step each, gradients averaged over devices;
4. merge the unroll's observations into the normaliser (used from the next iteration on, so the
   rollout and the gradient steps of one iteration see the same normalisation).

Randomness that decides what the envs see (reset keys, action noise) is per env, so a run gives the
same trajectories whatever the number of devices; only the minibatch shuffle is per device.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax
from flax import struct
from jax import lax
from jax.sharding import NamedSharding

from codesign.ppo import distribution, losses
from codesign.ppo.config import PPOConfig
from codesign.ppo.env_api import State
from codesign.ppo.networks import PPONetworks, PPOParams
from codesign.ppo.normalizer import NormalizerState, init_normalizer, normalize, update_normalizer
from codesign.ppo.parallel import AXIS, REPLICATED, SHARDED, shard_map

Metrics = dict[str, jax.Array]


@struct.dataclass
class TrainState:
    """Everything a training run carries from one iteration to the next (and checkpoints)."""

    params: PPOParams
    opt_state: Any
    normalizer: NormalizerState
    env_state: State
    act_keys: jax.Array
    episode_return: jax.Array
    episode_length: jax.Array
    rng: jax.Array
    iteration: jax.Array


ENV_FIELDS = ("env_state", "act_keys", "episode_return", "episode_length")


def state_specs() -> TrainState:
    """Partition specs: env fields sharded on their leading (env) axis, the rest replicated."""
    return TrainState(
        params=REPLICATED, opt_state=REPLICATED, normalizer=REPLICATED, env_state=SHARDED, act_keys=SHARDED,
        episode_return=SHARDED, episode_length=SHARDED, rng=REPLICATED, iteration=REPLICATED,
    )


@struct.dataclass
class Transition:
    """One step of every local env (leading axes ``(T, E)`` once stacked by the scan)."""

    obs: jax.Array
    raw_action: jax.Array
    noise: jax.Array
    log_prob: jax.Array
    value: jax.Array
    next_value: jax.Array
    reward: jax.Array
    done: jax.Array
    truncation: jax.Array


@dataclass(frozen=True)
class Core:
    """What the jitted functions close over. `bind` (None: the env has no bank) rebuilds `env` on the
    env data passed in as an argument (`env_data`, the bank's arrays: `QuadrupedEnv.bank_arrays`)."""

    env: Any
    networks: PPONetworks
    optimizer: optax.GradientTransformation
    config: PPOConfig
    bind: Callable[[Any], Any] | None = None

    def with_data(self, data: Any) -> "Core":
        """This core with its env drawing from `data` (inside a traced function)."""
        return self if self.bind is None or data is None else replace(self, env=self.bind(data))

    def prep(self, normalizer: NormalizerState, obs: jax.Array) -> jax.Array:
        """Observation as the networks see it."""
        return normalize(normalizer, obs) if self.config.normalize_observations else obs


def make_optimizer(config: PPOConfig) -> optax.GradientTransformation:
    """Adam, after clipping the global gradient norm when ``max_grad_norm > 0``.

    Wrapped in ``optax.flatten``: the update runs on one concatenated vector rather than per layer
    (the same arithmetic, elementwise), which means fewer kernels per gradient step and a smaller
    program to compile.
    """
    adam = optax.adam(config.learning_rate, eps=config.adam_eps)
    if config.max_grad_norm > 0:
        adam = optax.chain(optax.clip_by_global_norm(config.max_grad_norm), adam)
    return optax.flatten(adam)


def init_env_fields(core: Core, key: jax.Array) -> dict[str, Any]:
    """Fresh envs (reset with per-env keys), per-env action keys and zeroed episode counters."""
    num_envs = core.config.num_envs
    reset_key, act_key = jax.random.split(key)
    return {
        "env_state": jax.vmap(core.env.reset)(jax.random.split(reset_key, num_envs)),
        "act_keys": jax.random.split(act_key, num_envs),
        "episode_return": jnp.zeros((num_envs,), jnp.float32),
        "episode_length": jnp.zeros((num_envs,), jnp.int32),
    }


def init_train_state(core: Core, key: jax.Array) -> TrainState:
    """A fresh training state (not yet sharded: jit it with ``out_shardings``)."""
    params_key, env_key, rng = jax.random.split(key, 3)
    params = core.networks.init(params_key)
    return TrainState(
        params=params,
        opt_state=core.optimizer.init(params),
        normalizer=init_normalizer(core.env.observation_size),
        rng=rng,
        iteration=jnp.zeros((), jnp.int32),
        **init_env_fields(core, env_key),
    )


def _unroll(core: Core, ts: TrainState) -> tuple[TrainState, Transition, Metrics]:
    """Step the local envs; return the advanced state, the stacked transitions and rollout metrics."""
    cfg, nets = core.config, core.networks

    def one_step(carry: tuple, _: None) -> tuple[tuple, tuple]:
        env_state, act_keys, ep_return, ep_length = carry
        obs_n = core.prep(ts.normalizer, env_state.obs)
        loc, scale = distribution.loc_and_scale(nets.policy_apply(ts.params.policy, obs_n), cfg.network.min_std)
        keys = jax.vmap(jax.random.split)(act_keys)
        noise = jax.vmap(lambda k, x: jax.random.normal(k, x.shape, x.dtype))(keys[:, 1], loc)
        raw_action = loc + scale * noise
        nxt = jax.vmap(core.env.step)(env_state, jnp.tanh(raw_action))
        done = nxt.done
        ep_return = ep_return + nxt.reward
        ep_length = ep_length + 1
        transition = Transition(
            obs=env_state.obs, raw_action=raw_action, noise=noise,
            log_prob=distribution.log_prob(raw_action, loc, scale),
            value=nets.value_apply(ts.params.value, obs_n),
            next_value=nets.value_apply(ts.params.value, core.prep(ts.normalizer, nxt.info.final_obs)),
            reward=nxt.reward * cfg.reward_scaling, done=done, truncation=nxt.info.truncation,
        )
        stats = {
            "episode_return_sum": jnp.sum(ep_return * done),
            "episode_length_sum": jnp.sum(ep_length * done),
            "episode_count": jnp.sum(done),
            "reward_mean": jnp.mean(nxt.reward),
            **{f"reward/{k}": jnp.mean(v) for k, v in nxt.metrics.items()},
        }
        carry = (nxt, keys[:, 0], ep_return * (1.0 - done), jnp.where(done > 0, 0, ep_length))
        return carry, (transition, stats)

    env_state = jax.vmap(core.env.refresh)(ts.env_state)  # next episode starts, once per unroll
    carry = (env_state, ts.act_keys, ts.episode_return, ts.episode_length)
    steps = cfg.unrolls_per_iteration * cfg.unroll_length
    carry, (data, stats) = lax.scan(one_step, carry, None, length=steps)
    ts = ts.replace(env_state=carry[0], act_keys=carry[1], episode_return=carry[2], episode_length=carry[3])
    return ts, data, _rollout_metrics(stats)


def _rollout_metrics(stats: Metrics) -> Metrics:
    """Reduce per-step sums and means over time and devices."""
    count = lax.psum(jnp.sum(stats["episode_count"]), AXIS)
    safe = jnp.maximum(count, 1.0)
    out = {
        "episode/count": count,
        "episode/return": lax.psum(jnp.sum(stats["episode_return_sum"]), AXIS) / safe,
        "episode/length": lax.psum(jnp.sum(stats["episode_length_sum"]), AXIS) / safe,
        "train/reward_per_step": lax.pmean(jnp.mean(stats["reward_mean"]), AXIS),
    }
    for key, value in stats.items():
        if key.startswith("reward/"):
            out[key] = lax.pmean(jnp.mean(value), AXIS)
    return out


def _global_norm(tree: Any) -> jax.Array:
    """L2 norm over all leaves (the norm gradient clipping sees)."""
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree_util.tree_leaves(tree)))


def _normalized_advantage(advantage: jax.Array) -> jax.Array:
    """Standardise with the statistics of the whole (cross-device) minibatch."""
    mean = lax.pmean(jnp.mean(advantage), AXIS)
    var = lax.pmean(jnp.mean(jnp.square(advantage - mean)), AXIS)
    return (advantage - mean) / (jnp.sqrt(var) + 1e-8)


def _sgd(core: Core, params: PPOParams, opt_state: Any, data: losses.Minibatch, key: jax.Array) -> tuple:
    """All epochs and minibatches of one iteration; returns params, optimiser state, mean metrics."""
    cfg, nets = core.config, core.networks
    loss_cfg = losses.LossConfig(cfg.clipping_epsilon, cfg.entropy_cost, cfg.value_loss_coef, cfg.network.min_std)
    grad_fn = jax.value_and_grad(losses.ppo_loss, has_aux=True)

    def minibatch_step(carry: tuple, batch: losses.Minibatch) -> tuple[tuple, Metrics]:
        params, opt_state = carry
        if cfg.normalize_advantage:
            batch = batch.replace(advantage=_normalized_advantage(batch.advantage))
        (loss, aux), grads = grad_fn(params, batch, nets.policy_apply, nets.value_apply, loss_cfg)
        grads = lax.pmean(grads, AXIS)
        updates, opt_state = core.optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        aux = lax.pmean({**aux, "loss/total": loss}, AXIS)
        return (params, opt_state), {**aux, "policy/grad_norm": _global_norm(grads)}

    num_samples = data.advantage.shape[0]
    per_batch = num_samples // cfg.num_minibatches

    def epoch(carry: tuple, epoch_key: jax.Array) -> tuple[tuple, Metrics]:
        order = jax.random.permutation(epoch_key, num_samples)
        shuffled = jax.tree.map(
            lambda x: jnp.reshape(x[order], (cfg.num_minibatches, per_batch) + x.shape[1:]), data
        )
        return lax.scan(minibatch_step, carry, shuffled)

    epoch_keys = jax.random.split(key, cfg.num_updates_per_batch)
    (params, opt_state), metrics = lax.scan(epoch, (params, opt_state), epoch_keys)
    return params, opt_state, jax.tree.map(jnp.mean, metrics)


def _flatten(x: jax.Array) -> jax.Array:
    return jnp.reshape(x, (-1,) + x.shape[2:])


def local_training_step(core: Core, ts: TrainState) -> tuple[TrainState, Metrics]:
    """One iteration on one device's shard (runs inside ``shard_map``)."""
    cfg = core.config
    rng, shuffle_key = jax.random.split(ts.rng)
    shuffle_key = jax.random.fold_in(shuffle_key, lax.axis_index(AXIS))
    ts, data, metrics = _unroll(core, ts)
    advantage, returns = losses.compute_gae(
        data.reward, data.value, data.next_value, data.done, data.truncation, cfg.discounting, cfg.gae_lambda
    )
    batch = losses.Minibatch(
        obs=_flatten(core.prep(ts.normalizer, data.obs)), raw_action=_flatten(data.raw_action),
        noise=_flatten(data.noise), log_prob=_flatten(data.log_prob), advantage=_flatten(advantage),
        returns=_flatten(returns),
    )
    params, opt_state, sgd_metrics = _sgd(core, ts.params, ts.opt_state, batch, shuffle_key)
    normalizer = ts.normalizer
    if cfg.normalize_observations:
        normalizer = update_normalizer(normalizer, data.obs, AXIS)
    metrics = {**metrics, **sgd_metrics, "policy/value_mean": lax.pmean(jnp.mean(data.value), AXIS)}
    new_ts = ts.replace(params=params, opt_state=opt_state, normalizer=normalizer, rng=rng,
                        iteration=ts.iteration + 1)
    return new_ts, metrics


def make_training_step(core: Core, mesh: jax.sharding.Mesh, donate: bool,
                       shardings: Any = None) -> Callable[[TrainState], tuple]:
    """The jitted, device-parallel iteration ``(TrainState, env_data) -> (TrainState, metrics)``
    (``env_data``: the env's bank arrays, replicated, or None; `Core.with_data`).

    ``shardings`` (the state's ``NamedSharding`` tree) pins the output state to the input's layout:
    without it, zero-size leaves (an MJX data field of a model without mocap bodies, say) come back
    replicated, and the compiled step then refuses its own output on more than one device.
    """
    specs = state_specs()
    mapped = shard_map(lambda ts, data: local_training_step(core.with_data(data), ts), mesh,
                       in_specs=(specs, REPLICATED), out_specs=(specs, REPLICATED))
    pinned = {} if shardings is None else {
        "in_shardings": (shardings, NamedSharding(mesh, REPLICATED)),
        "out_shardings": (shardings, NamedSharding(mesh, REPLICATED))}
    return jax.jit(mapped, donate_argnums=(0,) if donate else (), **pinned)
