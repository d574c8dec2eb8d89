"""``train()``: the public entry point. The python loop only logs, evaluates and checkpoints; each
iteration is one call of the jitted ``ppo.make_training_step`` function."""

from __future__ import annotations

import concurrent.futures
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import jax
from jax.sharding import NamedSharding

from codesign.ppo import checkpoint as ckpt_lib
from codesign.ppo.config import ConfigError, PPOConfig
from codesign.ppo.env_api import Env, check_env
from codesign.ppo.evaluate import make_evaluator
from codesign.ppo.export import make_policy
from codesign.ppo.networks import NetworkFactory, PPONetworks, PPOParams, make_ppo_networks
from codesign.ppo.normalizer import NormalizerState
from codesign.ppo.parallel import REPLICATED, full_shardings, make_mesh, resolve_num_devices
from codesign.ppo.ppo import ENV_FIELDS, Core, TrainState, init_env_fields, init_train_state
from codesign.ppo.ppo import make_optimizer, make_training_step, state_specs
from codesign.ppo.logger import RunLogger
from codesign.ppo.wrappers import wrap_for_training

log = logging.getLogger(__name__)

ProgressFn = Callable[[int, dict[str, float]], None]

# Config keys a resumed run may change; any other difference is refused.
RESUMABLE_CHANGES = frozenset({
    "num_timesteps", "num_devices", "log_every", "checkpoint_every", "keep_checkpoints", "eval_every",
    "num_eval_envs", "eval_episode_length", "progress_bar", "tensorboard", "checkpoint_env_state",
})


class TrainingError(RuntimeError):
    """Training produced non-finite numbers (the state is not checkpointed)."""


@dataclass(frozen=True)
class TrainResult:
    """What a run returns (host arrays).

    Attributes:
        params: final policy and value parameters.
        normalizer: final observation statistics.
        metrics: the last iteration's metrics.
        history: one metrics dict per logged iteration (with "iteration" and "env_steps").
        env_steps: env steps trained.
        iterations: training iterations done.
        checkpoint: the final checkpoint file (None without ``out_dir``).
        config: the run's config.
        networks: the networks' functions.
        complete: all ``num_iterations`` are done (False after a ``stop_after_s`` stop).
    """

    params: PPOParams
    normalizer: NormalizerState
    metrics: dict[str, float]
    history: tuple[dict[str, float], ...]
    env_steps: int
    iterations: int
    checkpoint: Path | None
    config: PPOConfig
    networks: PPONetworks
    complete: bool = True

    def policy(self) -> Callable[[jax.Array], jax.Array]:
        """Deterministic, jit-able ``obs -> tanh(loc)``."""
        return make_policy(self.networks, self.params.policy, self.normalizer, self.config)


@dataclass(frozen=True)
class _Run:
    """Everything one ``train`` call builds before the loop."""

    config: PPOConfig
    core: Core
    step: Callable[[TrainState, Any], tuple[TrainState, dict[str, jax.Array]]]
    init: Callable[[jax.Array, Any], TrainState]
    env_fields: Callable[[jax.Array, Any], dict[str, Any]]
    env_data: Any  # the env's bank arrays on the mesh (an argument of every jitted function), or None
    eval_data: Any
    abstract: TrainState
    shardings: TrainState
    evaluate: Callable[..., dict[str, jax.Array]] | None
    ckpt_dir: Path | None


def _setup(env: Env, config: PPOConfig, network_factory: NetworkFactory | None, eval_env: Env | None,
           out_dir: Path | None) -> _Run:
    """Validate, build networks, mesh and jitted functions (nothing is compiled yet)."""
    check_env(env)
    num_devices = resolve_num_devices(config.num_devices)
    config.check_devices(num_devices)
    factory = network_factory or make_ppo_networks
    networks = factory(env.observation_size, env.action_size, config.network)
    # An env with a design bank (QuadrupedEnv) gets it as an argument of the jitted functions, not as
    # constants of their programs: one program per bank size, whatever its designs (a seed, a fixed
    # design), so the persistent compilation cache serves every run of one config.
    banked = hasattr(env, "bank_arrays")
    bind = (lambda data: wrap_for_training(env.with_bank_arrays(data), config.episode_length)) if banked else None
    core = Core(env=wrap_for_training(env, config.episode_length), networks=networks,
                optimizer=make_optimizer(config), config=config, bind=bind)
    mesh = make_mesh(num_devices)
    replicated = NamedSharding(mesh, REPLICATED)
    env_data = jax.device_put(env.bank_arrays(), replicated) if banked else None
    evaluated = eval_env if eval_env is not None else env
    eval_data = jax.device_put(evaluated.bank_arrays(), replicated) if hasattr(evaluated, "bank_arrays") else None
    # One function object for the shapes and the jitted init: JAX caches a trace per function, so the
    # init (two MJX resets under vmap, ~20 s of tracing on a CPU) is traced once, not twice.
    init_fn = lambda k, data: init_train_state(core.with_data(data), k)  # noqa: E731
    abstract = jax.eval_shape(init_fn, jax.random.key(0), env_data)
    shardings = full_shardings(mesh, state_specs(), abstract)
    env_shardings = {name: getattr(shardings, name) for name in ENV_FIELDS}
    evaluate = None
    if config.eval_every:
        evaluate = make_evaluator(
            evaluated, networks, num_envs=config.num_eval_envs,
            episode_length=config.eval_episode_length or config.episode_length,
            min_std=config.network.min_std, normalize_observations=config.normalize_observations,
        )
    log.info("PPO on %d device(s): %d envs, %d env steps/iteration, %d iterations", num_devices,
             config.num_envs, config.steps_per_iteration, config.num_iterations)
    return _Run(
        config=config, core=core,
        step=make_training_step(core, mesh, donate=jax.default_backend() != "cpu", shardings=shardings),
        init=jax.jit(init_fn, out_shardings=shardings),
        env_fields=jax.jit(lambda k, data: init_env_fields(core.with_data(data), k), out_shardings=env_shardings),
        env_data=env_data, eval_data=eval_data, abstract=abstract, shardings=shardings, evaluate=evaluate,
        ckpt_dir=None if out_dir is None else out_dir / "checkpoints",
    )


def _check_resume_config(ckpt: ckpt_lib.Checkpoint, run: _Run) -> None:
    """Refuse to resume under a config or env that would change the maths."""
    saved, now = ckpt.ppo_config, run.config.to_dict()
    changed = sorted(k for k in set(saved) | set(now) if k not in RESUMABLE_CHANGES and saved.get(k) != now.get(k))
    if changed:
        detail = "; ".join(f"{k}: {saved.get(k)!r} -> {now.get(k)!r}" for k in changed)
        raise ConfigError(f"cannot resume {ckpt.path} with a different config ({detail}); only "
                          f"{', '.join(sorted(RESUMABLE_CHANGES))} may change")
    env = run.core.env
    sizes = (ckpt.meta["observation_size"], ckpt.meta["action_size"])
    if sizes != (env.observation_size, env.action_size):
        raise ConfigError(f"cannot resume {ckpt.path}: it has observation/action sizes {sizes}, the env has "
                          f"{(env.observation_size, env.action_size)}")
    saved_space, now_space = ckpt.meta.get("design_space"), getattr(env, "design_space", None)
    if saved_space and now_space and saved_space.get("sha256") != now_space.get("sha256"):
        raise ConfigError(f"cannot resume {ckpt.path}: it was trained on design space {saved_space.get('name')} "
                          f"(sha256 {str(saved_space.get('sha256'))[:12]}), the env draws from {now_space['name']} "
                          f"(sha256 {now_space['sha256'][:12]})")


def _start_state(run: _Run, resume: bool) -> tuple[TrainState, list[dict[str, float]]]:
    """A fresh state, or the newest valid checkpoint's when resuming."""
    key = jax.random.key(run.config.seed)
    existing = ckpt_lib.list_checkpoints(run.ckpt_dir) if run.ckpt_dir is not None else []
    if not resume:
        if existing:
            raise FileExistsError(f"{run.ckpt_dir} already holds checkpoints; pass resume=True or use a new out_dir")
        return run.init(key, run.env_data), []
    ckpt = ckpt_lib.latest_checkpoint(run.ckpt_dir) if run.ckpt_dir is not None else None
    if ckpt is None:
        if existing:
            raise ckpt_lib.CheckpointError(f"{run.ckpt_dir}: every checkpoint is damaged; refusing to start over")
        log.warning("resume requested but no checkpoint in %s: starting a fresh run", run.ckpt_dir)
        return run.init(key, run.env_data), []
    _check_resume_config(ckpt, run)
    state = ckpt_lib.restore_train_state(
        ckpt, run.abstract, run.shardings,
        fresh_env_fields=lambda: run.env_fields(jax.random.fold_in(key, ckpt.iteration), run.env_data),
    )
    log.info("resumed from %s (iteration %d, %d env steps)", ckpt.path, ckpt.iteration, ckpt.env_steps)
    return state, list(ckpt.history)


def _save(run: _Run, state: TrainState, iteration: int, history: list[dict[str, float]]) -> Path:
    cfg, env = run.config, run.core.env
    meta = {
        "iteration": iteration, "env_steps": iteration * cfg.steps_per_iteration,
        "observation_size": env.observation_size, "action_size": env.action_size,
        "network_kind": run.core.networks.kind, "has_env_state": cfg.checkpoint_env_state,
    }
    if getattr(env, "design_space", None):  # the quadruped env's design space (name, sha256, file)
        meta["design_space"] = dict(env.design_space)
    return ckpt_lib.save_checkpoint(run.ckpt_dir, state, meta=meta, ppo_config=cfg.to_dict(), history=history,
                                    keep=cfg.keep_checkpoints)


def _iteration_metrics(raw: dict[str, jax.Array], iteration: int) -> dict[str, float]:
    """Host floats; refuse NaN/inf; drop episode means of iterations in which no episode ended."""
    metrics = {k: float(v) for k, v in jax.device_get(raw).items()}
    bad = sorted(k for k, v in metrics.items() if not math.isfinite(v))
    if bad:
        raise TrainingError(f"non-finite {', '.join(bad)} at iteration {iteration}; nothing was checkpointed "
                            "from this iteration on (look for NaN in the env: FINDINGS.md, Traps)")
    if metrics.get("episode/count", 0.0) == 0.0:
        metrics.pop("episode/return", None)
        metrics.pop("episode/length", None)
    return metrics


def _due(iteration: int, every: int, last: int) -> bool:
    return iteration == last or (every > 0 and iteration % every == 0)


def _compile(run: _Run, state: TrainState, eval_key: jax.Array):
    """The compiled training step and evaluation (None without one), compiled side by side.

    Every run evaluates at least once (at its last iteration), and the evaluation's 1000-step scan
    compiles for ~45 s on a GPU; XLA compiles without holding the GIL, so a second thread hides that
    behind the training step's own compilation instead of stalling the first evaluation.
    """
    tic = time.perf_counter()
    if run.evaluate is None:
        step = run.step.lower(state, run.env_data).compile()
        log.info("training step compiled in %.1f s", time.perf_counter() - tic)
        return step, None
    lowered_eval = run.evaluate.lower(state.params, state.normalizer, eval_key, run.eval_data)
    with concurrent.futures.ThreadPoolExecutor(max_workers=1) as pool:
        pending = pool.submit(lowered_eval.compile)
        step = run.step.lower(state, run.env_data).compile()
        step_s = time.perf_counter() - tic
        evaluate = pending.result()
    log.info("training step compiled in %.1f s (the evaluation beside it: %.1f s for both)", step_s,
             time.perf_counter() - tic)
    return step, evaluate


def _loop(run: _Run, state: TrainState, history: list[dict[str, float]], logger: RunLogger,
          progress_fn: ProgressFn | None, stop_after_s: float | None = None,
          ) -> tuple[TrainState, dict[str, float], Path | None]:
    """Iterate to ``num_iterations`` (or until ``stop_after_s`` of wall time has passed, then
    checkpoint); returns final state, last metrics and last checkpoint path."""
    cfg = run.config
    t0 = time.perf_counter()
    start, last = int(jax.device_get(state.iteration)), cfg.num_iterations
    metrics: dict[str, float] = dict(history[-1]) if history else {}
    saved: Path | None = None
    if start >= last:
        return state, metrics, saved
    eval_key = jax.random.fold_in(jax.random.key(cfg.seed), 0x5EED)
    tic = time.perf_counter()
    step, evaluate = _compile(run, state, eval_key)
    logger.write(start * cfg.steps_per_iteration, {"perf/compile_s": time.perf_counter() - tic})
    for it in range(start + 1, last + 1):
        tic = time.perf_counter()
        state, raw = step(state, run.env_data)
        metrics = _iteration_metrics(raw, it)
        elapsed = time.perf_counter() - tic
        metrics.update({"perf/steps_per_s": cfg.steps_per_iteration / elapsed, "perf/iteration_s": elapsed,
                        "perf/wall_s": time.perf_counter() - t0})
        if evaluate is not None and _due(it, cfg.eval_every, last):
            metrics.update({k: float(v) for k, v in evaluate(state.params, state.normalizer, eval_key, run.eval_data).items()})
        env_steps = it * cfg.steps_per_iteration
        if _due(it, cfg.log_every, last):
            history.append({"iteration": float(it), "env_steps": float(env_steps), **metrics})
            logger.write(env_steps, metrics)
            if progress_fn is not None:
                progress_fn(env_steps, metrics)
        if it == last or it % max(1, last // 100) == 0:  # about 100 log lines per run
            log.info("iteration %d/%d, %d steps, return %s, %.0f steps/s, %.0f s", it, last, env_steps,
                     f"{metrics['episode/return']:.4g}" if "episode/return" in metrics else "-",
                     metrics["perf/steps_per_s"], metrics["perf/wall_s"])
        out_of_time = stop_after_s is not None and time.perf_counter() - t0 >= stop_after_s and it < last
        if run.ckpt_dir is not None and (_due(it, cfg.checkpoint_every, last) or out_of_time):
            saved = _save(run, state, it, history)
        if out_of_time:
            log.warning("time limit of %.0f s reached at iteration %d/%d; resume to continue", stop_after_s, it, last)
            break
    return state, metrics, saved


def train(
    env: Env,
    config: PPOConfig,
    *,
    out_dir: str | os.PathLike[str] | None,
    resume: bool = False,
    progress_fn: ProgressFn | None = None,
    network_factory: NetworkFactory | None = None,
    eval_env: Env | None = None,
    stop_after_s: float | None = None,
) -> TrainResult:
    """Train a PPO policy on ``env``.

    Args:
        env: a raw env (``codesign.ppo.env_api``); the trainer adds episode limits and auto-reset.
        config: hyper-parameters (validated again against the device count before compiling).
        out_dir: run folder for ``checkpoints/`` and ``tb/``; None keeps everything in memory.
        resume: continue from the newest valid checkpoint in ``out_dir`` (a fresh run if none).
        progress_fn: called as ``progress_fn(env_steps, metrics)`` after each logged iteration.
        network_factory: ``(obs_size, action_size, network_config) -> PPONetworks``; default MLPs.
        eval_env: env for deterministic evaluation every ``config.eval_every`` iterations
            (defaults to ``env``).
        stop_after_s: wall-time budget from the start of compilation; when an iteration ends past
            it, the run checkpoints and returns early (``TrainResult.complete`` is False), so a job
            with a time limit ends cleanly and ``resume=True`` continues it.

    Returns:
        Final parameters, normaliser, metrics and history.

    Raises:
        ConfigError: the config does not fit the devices, or differs from the checkpoint's.
        FileExistsError: ``out_dir`` already holds checkpoints and ``resume`` is false.
        CheckpointError: resuming and every checkpoint is damaged.
        TrainingError: a metric became NaN or infinite.
    """
    out_path = None if out_dir is None else Path(out_dir)
    run = _setup(env, config, network_factory, eval_env, out_path)
    state, history = _start_state(run, resume)
    state = jax.device_put(state, run.shardings)  # zero-size leaves may come back replicated; pin every leaf
    start_steps = int(jax.device_get(state.iteration)) * config.steps_per_iteration
    logger = RunLogger(out_path, total_steps=config.num_iterations * config.steps_per_iteration,
                       start_steps=start_steps, tensorboard=config.tensorboard, progress_bar=config.progress_bar)
    try:
        state, metrics, saved = _loop(run, state, history, logger, progress_fn, stop_after_s)
    finally:
        logger.close()
    iterations = int(jax.device_get(state.iteration))
    if saved is None and run.ckpt_dir is not None:
        existing = ckpt_lib.list_checkpoints(run.ckpt_dir)
        saved = existing[-1] if existing else _save(run, state, iterations, history)
    return TrainResult(
        params=jax.device_get(state.params), normalizer=jax.device_get(state.normalizer), metrics=metrics,
        history=tuple(history), env_steps=iterations * config.steps_per_iteration, iterations=iterations,
        checkpoint=saved, config=config, networks=run.core.networks,
        complete=iterations >= config.num_iterations,
    )

