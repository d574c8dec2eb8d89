"""Deterministic-policy episodes of many designs in parallel, with common random numbers.

Every design in one call sees the same noise, pushes and commands: all envs start from the same
key (only the bank row differs) and the command schedule is imposed on all of them. Used by
`dogger policy eval` and by the design-selection evaluator.

With several local devices (GPUs, or CPU devices made with XLA's
`--xla_force_host_platform_device_count`: `codesign.cli.cpu_devices`) and a batch they divide,
each device runs the whole episode for its own share of the designs, with no communication between
them. On a 2-core CPU that runs 20 designs 2.1x faster than one device (docs/selection.md). A
design's result then differs from the one-device run by float rounding only, by as much as
changing the batch size does (up to 1.7 % of CoT over a 1500-step task-2 episode, either way).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from codesign.env.quadruped import DISTURBANCES, QuadrupedEnv, power_terms
from mjcf_builder.loops import connect_gaps, connect_ids
from robot.energy import motor_power


@dataclasses.dataclass(frozen=True)
class Episode:
    """Per design (rows) and step (columns) where noted; host arrays."""

    forward_velocity: np.ndarray  # (B, T) body-frame vx
    lateral_velocity: np.ndarray  # (B, T)
    yaw_rate: np.ndarray  # (B, T)
    power_mech: np.ndarray  # (B, T) W, Eq. 4 at the end of each control step (Eq. 8's sample)
    power_mech_mean: np.ndarray  # (B, T) W, Eq. 4 averaged over each control step's physics steps
    xy: np.ndarray  # (B, T, 2) torso position
    fell: np.ndarray  # (B,) bool: terminated at some step
    nan: np.ndarray  # (B,) bool
    loop_gap: np.ndarray  # (B,) m: the widest any closed loop opened over the episode (mjcf_builder.loops)
    reward_terms: dict[str, np.ndarray]  # name -> (B,) episode sums
    dt: float
    # Eq. 4's two terms (winding loss, back-EMF term), (B, T) W each: "sampled" at the step's end, "mean"
    # over its physics steps (their sums are power_mech and power_mech_mean)
    power_terms: dict = dataclasses.field(default_factory=dict)  # copper, emf, copper_mean, emf_mean


_ENVS: dict[tuple[str, int], QuadrupedEnv] = {}


def episode_env(config, bank) -> tuple[QuadrupedEnv, dict]:
    """(env, rows) to run `bank`'s designs with `run_episode(env, policy, commands, rows=rows)`.

    One env per env config (but for its disturbance sizes) and bank size in this process: a later bank
    of that size (other designs, another policy, another task of the same config) reuses its compiled
    episode (see `_episode_fn`). The sizes of `config`'s pushes and noise travel in the rows
    (`codesign.env.quadruped.disturbances`), so a selection's episode and an evaluation without the
    task's disturbances are one program, compiled once.
    """
    base = dataclasses.replace(config, **{name: 0.0 for name in DISTURBANCES})
    key = (repr(base), int(bank.size))
    if key not in _ENVS:
        _ENVS[key] = QuadrupedEnv(base, bank=bank)
    env = _ENVS[key]
    return env, env.rows_of(bank, config)


def run_episode(env: QuadrupedEnv, policy: Callable[[jax.Array], jax.Array], commands: np.ndarray, *,
                seed: int = 0, rows: dict | None = None) -> Episode:
    """Run `len(commands)` control steps for bank entries `rows` (default: the env's whole bank).

    `rows` comes from `env.rows_of(bank)`: new designs of the same count reuse the compiled episode.
    """
    rows = env.row(jnp.arange(env.bank.size)) if rows is None else rows
    # MJWarp's contact pool is shared by the envs of one call: one device (codesign/env/backend.py)
    devices = 1 if getattr(env, "backend", "jax") == "warp" else _devices_for(len(rows["bank_index"]))
    fn = _episode_fn(env, policy, devices)
    out = jax.device_get(fn(rows, jnp.asarray(commands, dtype=jnp.float32), jax.random.PRNGKey(seed),
                            policy_args(policy)))
    done = np.asarray(out["done"]).T > 0
    power, xy = np.asarray(out["power"]).T, np.transpose(np.asarray(out["xy"]), (1, 0, 2))
    finite = (np.isfinite(power).all(axis=1) & np.isfinite(np.asarray(out["power_mean"])).all(axis=0)
              & np.isfinite(xy).all(axis=(1, 2)))
    return Episode(
        forward_velocity=np.asarray(out["vx"]).T, lateral_velocity=np.asarray(out["vy"]).T,
        yaw_rate=np.asarray(out["wz"]).T, power_mech=power, power_mech_mean=np.asarray(out["power_mean"]).T, xy=xy, fell=done.any(axis=1), nan=~finite,
        reward_terms={k: np.asarray(v).sum(axis=0) for k, v in out["terms"].items()}, dt=env.dt,
        loop_gap=np.asarray(out["loop"]).max(axis=0),
        power_terms={k: np.asarray(out[k]).T for k in ("copper", "emf", "copper_mean", "emf_mean")},
    )


_CACHE: dict[tuple, Callable] = {}


def policy_args(policy: Callable):
    """What `_episode_fn`'s program takes as its last argument for `policy` (see there)."""
    return policy.args if getattr(policy, "structure", None) is not None else ()


def _devices_for(batch: int) -> int:
    """How many local devices share a batch of `batch` designs: all of them if they divide it, else one."""
    n = jax.local_device_count()
    return n if n > 1 and batch % n == 0 else 1


def _episode_fn(env: QuadrupedEnv, policy: Callable, devices: int = 1) -> Callable:
    """The jitted episode `(rows, commands, key, args)` for (env, policy) on the first `devices` local
    devices, compiled once per batch size and episode length.

    A `codesign.ppo.export.Policy` with a `structure` is applied as `policy.apply(args, obs)` with its
    `args` (parameters, normaliser) passed in: one program serves every policy of that architecture on
    this env. Any other callable is closed over (`args` is then `()`), one program per policy.
    """
    structure = getattr(policy, "structure", None)
    key = (id(env), ("shared", structure) if structure is not None else id(policy), devices)
    if key in _CACHE:
        return _CACHE[key]
    if structure is not None:
        apply = policy.apply
    else:
        def apply(_args, obs):
            return policy(obs)
    loops = connect_ids(env.model)
    widest = jax.vmap(lambda eq, xpos, xmat: jnp.max(connect_gaps(jnp, loops, eq, xpos, xmat)))

    def one_step(env, args, state, command):
        state = state.replace(info=state.info.replace(command=jnp.broadcast_to(command, state.info.command.shape)))
        nxt = jax.vmap(env.step)(state, apply(args, state.obs))
        data = nxt.pipeline_state
        out = {
            "vx": nxt.metrics["forward_velocity"],
            "vy": jax.vmap(lambda r, v: (r.T @ v)[1])(data.xmat[:, env._torso], data.qvel[:, :3]),
            "wz": data.qvel[:, 5],
            "power": motor_power(jnp, data.actuator_force, data.qvel[:, env._dadr]),
            "power_mean": nxt.metrics["power_motor_mean"],
            "copper_mean": nxt.metrics["power_copper_mean"], "emf_mean": nxt.metrics["power_emf_mean"],
            "copper": jax.vmap(lambda f, v: power_terms(f, v)[0])(data.actuator_force, data.qvel[:, env._dadr]),
            "emf": jax.vmap(lambda f, v: power_terms(f, v)[1])(data.actuator_force, data.qvel[:, env._dadr]),
            "xy": data.qpos[:, :2],
            "done": nxt.done,
            "loop": widest(nxt.info.model["eq_data"], data.xpos, data.xmat),
            "terms": {k: nxt.metrics[k] for k in env.config.reward_weights},
        }
        return nxt, out

    def episode(rows, commands, key, args):
        # the rows' disturbance sizes (one config per call) as data of this call: `env.with_disturbances`
        e = env.with_disturbances(rows["disturbance"][0]) if "disturbance" in rows else env
        reset = jax.vmap(e.reset_from, in_axes=(None, 0))  # the same key for every design: CRN
        _, out = jax.lax.scan(lambda state, command: one_step(e, args, state, command), reset(key, rows), commands)
        return out

    if devices > 1:  # designs split over the devices (rows and outputs' design axis), the rest copied
        from jax.sharding import PartitionSpec as P

        from codesign.ppo.parallel import AXIS, make_mesh, shard_map

        episode = shard_map(episode, make_mesh(devices), in_specs=(P(AXIS), P(), P(), P()),
                            out_specs=P(None, AXIS))
    _CACHE[key] = jax.jit(episode)
    return _CACHE[key]
