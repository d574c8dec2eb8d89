"""End-to-end training: the point mass learns; logging, progress_fn and out_dir rules."""

from __future__ import annotations

import struct

import jax
import numpy as np
import pytest

from codesign.ppo import PPOConfig, train
from codesign.ppo.evaluate import make_evaluator
from codesign.ppo.normalizer import init_normalizer
from conftest import tiny_config
from ppo_toy_envs import Fast, PointMass


def test_point_mass_learns_to_track_velocity():
    cfg = PPOConfig(
        num_timesteps=30_720, num_envs=64, episode_length=32, unroll_length=16, batch_size=16, num_minibatches=4,
        num_updates_per_batch=4, learning_rate=3e-3, discounting=0.9, progress_bar=False, tensorboard=False,
        network={"policy_hidden_sizes": [32, 32], "value_hidden_sizes": [32, 32]},
    )
    result = train(PointMass(), cfg, out_dir=None)
    evaluate = make_evaluator(PointMass(), result.networks, num_envs=64, episode_length=32, min_std=1e-3,
                              normalize_observations=True)
    key = jax.random.key(99)  # same commands and masses for every policy compared
    untrained = [float(evaluate(result.networks.init(jax.random.key(s)), init_normalizer(5), key)
                       ["eval/episode_return"]) for s in range(3)]
    trained = float(evaluate(result.params, result.normalizer, key)["eval/episode_return"])
    # measured (seeds 0-2): untrained 2.4-6.2, trained 29.9-30.1 (32 is the ceiling)
    assert trained > 25.0
    assert trained - max(untrained) > 18.0
    first, last = result.history[0], result.history[-1]
    assert last["reward/tracking"] > first["reward/tracking"] + 0.5
    assert result.env_steps == 30_720 and result.iterations == 30


def _tensorboard_tags(folder):
    event_pb2 = pytest.importorskip("tensorboardX.proto.event_pb2")  # absent on the GPU machine

    tags, steps = set(), set()
    for path in folder.rglob("events.out.tfevents.*"):
        data = path.read_bytes()
        offset = 0
        while offset < len(data):
            (length,) = struct.unpack_from("<Q", data, offset)
            event = event_pb2.Event.FromString(data[offset + 12: offset + 12 + length])
            offset += 12 + length + 4
            for value in event.summary.value:
                tags.add(value.tag)
                steps.add(event.step)
    return tags, steps


def test_logging_progress_fn_and_history(fast_run):
    result, calls = fast_run["result"], fast_run["calls"]
    assert [steps for steps, _ in calls] == [128 * i for i in range(1, 7)]
    assert [h["env_steps"] for h in result.history] == [128.0 * i for i in range(1, 7)]
    for key in ("loss/policy", "loss/value", "loss/entropy", "policy/approx_kl", "reward/match",
                "episode/return", "episode/length", "perf/steps_per_s"):
        assert key in calls[-1][1]
    assert "eval/episode_return" in calls[2][1] and "eval/episode_return" not in calls[1][1]
    assert np.isfinite(result.metrics["loss/total"])


def test_tensorboard_has_every_metric(fast_run):
    tags, steps = _tensorboard_tags(fast_run["out"] / "tb")
    # TensorBoard tags carry their unit (logger.tensorboard_tag); the history keeps the short keys
    assert {"reward/match", "episode/return", "episode/length_steps", "loss/policy", "loss/value",
            "perf/env_steps_per_s", "perf/compile_s", "eval/episode_return", "policy/action_std"} <= tags
    assert {0, 128, 768} <= steps


def test_out_dir_with_checkpoints_needs_resume(fast_run, tmp_path):
    with pytest.raises(FileExistsError, match="already holds checkpoints; pass resume=True"):
        train(Fast(), tiny_config(checkpoint_env_state=False), out_dir=fast_run["out"])
    # resuming a finished run does nothing and returns the stored result
    again = train(Fast(), tiny_config(checkpoint_env_state=False, tensorboard=True), out_dir=fast_run["out"],
                  resume=True)
    assert again.iterations == 6 and len(again.history) == 6
    np.testing.assert_array_equal(np.asarray(again.params.policy["params"]["output"]["kernel"]),
                                  np.asarray(fast_run["result"].params.policy["params"]["output"]["kernel"]))


def test_run_logger_progress_bar_and_events(tmp_path):
    from codesign.ppo.logger import RunLogger

    logger = RunLogger(tmp_path, total_steps=1000, start_steps=0, tensorboard=True, progress_bar=True)
    logger.write(100, {"perf/steps_per_s": 50.0, "episode/return": 1.5})
    logger.write(200, {"perf/steps_per_s": 60.0, "episode/return": 2.5})
    task = logger._progress.tasks[0]
    assert (task.completed, task.total, task.fields["sps"], task.fields["ret"]) == (200, 1000, 60.0, "return 2.5")
    logger.close()
    tags, steps = _tensorboard_tags(tmp_path / "tb")
    assert tags == {"perf/env_steps_per_s", "episode/return"} and steps == {100, 200}


def test_time_limit_checkpoints_and_resume_finishes(tmp_path):
    # stop_after_s=0: the first iteration ends past the budget, so the run checkpoints and returns
    cfg = tiny_config(checkpoint_every=100)
    first = train(Fast(), cfg, out_dir=tmp_path, stop_after_s=0.0)
    assert not first.complete and first.iterations == 1
    assert first.checkpoint is not None and first.checkpoint.name == "checkpoint_00000001.ckpt"
    second = train(Fast(), cfg, out_dir=tmp_path, resume=True)
    assert second.complete and second.iterations == cfg.num_iterations == 6
    assert [h["iteration"] for h in second.history] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert second.history[0]["perf/wall_s"] > 0
