"""PPOConfig presets and refusals (all before anything is compiled)."""

from __future__ import annotations

import time

import pytest

from codesign.ppo import ConfigError, PPOConfig, load_preset, preset_names, train
from codesign.ppo.config import NetworkConfig
from codesign.ppo.parallel import resolve_num_devices
from ppo_toy_envs import Fast


def test_paper_preset_is_table_vi():
    cfg = load_preset("paper").ppo
    assert (cfg.num_timesteps, cfg.num_envs, cfg.episode_length) == (150_000_000, 8192, 1000)
    assert (cfg.unroll_length, cfg.num_minibatches, cfg.num_updates_per_batch, cfg.batch_size) == (20, 32, 4, 256)
    assert (cfg.discounting, cfg.learning_rate, cfg.entropy_cost) == (0.97, 3e-4, 1e-2)
    assert cfg.normalize_observations is True
    assert cfg.network.policy_hidden_sizes == (128, 128, 128, 128)
    assert cfg.network.activation == "silu"
    # batch 256 x 32 minibatches = 8192 segments = one unroll of every env
    assert cfg.unrolls_per_iteration == 1
    assert cfg.steps_per_iteration == 163_840
    assert cfg.num_iterations == 916
    # the dataclass defaults are the same numbers (the preset adds evaluation)
    assert cfg.replace(eval_every=0, eval_episode_length=0) == PPOConfig()


def test_shipped_presets_load_and_round_trip():
    assert preset_names() == ["paper", "quick", "smoke"]
    for name in preset_names():
        cfg = load_preset(name).ppo
        assert PPOConfig(**{**cfg.to_dict()}) == cfg
    smoke = load_preset("smoke").ppo
    assert smoke.num_envs == 16 and smoke.num_iterations * smoke.steps_per_iteration == 2048


def test_env_table_is_ignored_and_raw_kept(tmp_path):
    path = tmp_path / "run.toml"
    path.write_text('[ppo]\nnum_envs = 32\nbatch_size = 8\nnum_minibatches = 4\n\n'
                    '[env]\nkick_velocity = 0.12\n[env.rewards]\ntracking = 1.5\n')
    preset = load_preset(path, learning_rate=1e-3)
    assert preset.ppo.num_envs == 32 and preset.ppo.learning_rate == 1e-3
    assert preset.raw["env"] == {"kick_velocity": 0.12, "rewards": {"tracking": 1.5}}


@pytest.mark.parametrize(
    ("changes", "words"),
    [
        ({"num_timesteps": -5}, ["num_timesteps", "-5", ">= 1"]),
        ({"num_envs": 0}, ["num_envs", "0", ">= 1"]),
        ({"num_envs": 3.5}, ["num_envs", "3.5", "integer"]),
        ({"unroll_length": True}, ["unroll_length", "True", "integer"]),
        ({"num_envs": 100, "batch_size": 10, "num_minibatches": 5}, ["batch_size * num_minibatches", "50",
                                                                     "multiple of num_envs = 100"]),
        ({"discounting": 1.5}, ["discounting", "1.5", "[0.0, 1.0]"]),
        ({"learning_rate": 0.0}, ["learning_rate", "0.0", "(0.0, 1.0]"]),
        ({"clipping_epsilon": float("nan")}, ["clipping_epsilon", "nan", "finite"]),
        ({"normalize_observations": 1}, ["normalize_observations", "true or false"]),
        ({"network": {"policy_hidden_sizes": []}}, ["network.policy_hidden_sizes", "non-empty"]),
        ({"network": {"activation": "gelu"}}, ["network.activation", "gelu", "silu"]),
        ({"network": {"min_std": 0.0}}, ["network.min_std", "(0.0, 10.0]"]),
        ({"network": {"hidden": [4]}}, ["unknown key", "hidden", "policy_hidden_sizes"]),
    ],
)
def test_bad_values_are_refused_with_key_value_and_range(changes, words):
    with pytest.raises(ConfigError) as info:
        PPOConfig(**changes)
    for word in words:
        assert word in str(info.value)
    assert isinstance(info.value, ValueError)


def test_unknown_key_and_unknown_preset(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text("[ppo]\nnum_env = 16\n")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) num_env in \[ppo\]; valid keys: .*num_envs"):
        load_preset(path)
    with pytest.raises(ConfigError, match="unknown preset 'papr'; shipped presets: paper, quick, smoke"):
        load_preset("papr")
    (tmp_path / "noppo.toml").write_text("[env]\nx = 1\n")
    with pytest.raises(ConfigError, match=r"no \[ppo\] table"):
        load_preset(tmp_path / "noppo.toml")


def test_device_layout_refusals():
    cfg = PPOConfig(num_envs=12, batch_size=3, num_minibatches=4, unroll_length=5)
    with pytest.raises(ConfigError, match="num_envs = 12 is not allowed: must be divisible by the 5 devices"):
        cfg.check_devices(5)
    with pytest.raises(ConfigError, match="batch_size \\* unroll_length = 15 .* divisible by the 2 devices"):
        cfg.check_devices(2)
    cfg.check_devices(3)  # 12 envs and 15-sample minibatches split over 3
    with pytest.raises(ConfigError, match="num_devices = 64 is not allowed: this host has 1 device"):
        resolve_num_devices(64)


def test_train_refuses_before_compiling(tmp_path):
    cfg = PPOConfig(num_envs=16, batch_size=8, num_minibatches=2, num_devices=7, progress_bar=False)
    tic = time.perf_counter()
    with pytest.raises(ConfigError, match="num_devices = 7"):
        train(Fast(), cfg, out_dir=tmp_path)
    assert time.perf_counter() - tic < 2.0
    class NoStep:
        observation_size, action_size = 3, 1
        def reset(self, rng):  # noqa: D102
            return None
    with pytest.raises(TypeError, match="lacks step"):
        train(NoStep(), cfg.replace(num_devices=0), out_dir=tmp_path)
    assert not any(tmp_path.iterdir())


def test_network_config_accepts_lists():
    net = NetworkConfig(policy_hidden_sizes=[8, 4], value_hidden_sizes=[3])
    assert net.policy_hidden_sizes == (8, 4) and net.value_hidden_sizes == (3,)
