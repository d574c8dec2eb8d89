"""PPO in JAX + flax + optax for any env that follows ``codesign.ppo.env_api``.

Public API::

    from codesign.ppo import train, load_preset, PPOConfig
    result = train(env, load_preset("paper").ppo, out_dir="runs/pi_u")
    act = load_policy("runs/pi_u/checkpoints/checkpoint_00000916.ckpt")
    arrays = policy_arrays(result)        # for the ONNX bundle writer

Modules: ``env_api`` (protocol, ``State``), ``wrappers`` (``EpisodeWrapper``, ``AutoReset``),
``config`` (``PPOConfig``, presets), ``networks``, ``distribution``, ``normalizer``, ``losses``,
``ppo`` (jitted core), ``parallel`` (devices), ``trainer`` (``train``, the entry point), ``evaluate``, ``checkpoint``,
``export``, ``logger``. See docs/training.md.
"""

from codesign.ppo.checkpoint import CheckpointError, latest_checkpoint, list_checkpoints, load_checkpoint
from codesign.ppo.config import ConfigError, NetworkConfig, PPOConfig, Preset, load_preset, preset_names
from codesign.ppo.env_api import Env, State
from codesign.ppo.export import ExportError, load_policy, policy_arrays
from codesign.ppo.networks import PPONetworks, PPOParams, make_ppo_networks
from codesign.ppo.trainer import TrainingError, TrainResult, train
from codesign.ppo.wrappers import AutoReset, EpisodeInfo, EpisodeWrapper

__all__ = [
    "AutoReset", "CheckpointError", "ConfigError", "Env", "EpisodeInfo", "EpisodeWrapper", "ExportError",
    "NetworkConfig", "PPOConfig", "PPONetworks", "PPOParams", "Preset", "State", "TrainResult",
    "TrainingError", "latest_checkpoint", "list_checkpoints", "load_checkpoint", "load_policy",
    "load_preset", "make_ppo_networks", "policy_arrays", "preset_names", "train",
]
