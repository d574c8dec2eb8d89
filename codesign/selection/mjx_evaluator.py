"""The MJX evaluator: CoT of a batch of designs under a trained policy, for one task.

All designs of a call see the same noise, pushes and commands (common random numbers, see
codesign/rollout.py); the policy is deterministic; no domain randomisation (thesis Sec. III-C1:
DR is not applied in design selection), but the task's disturbances are (`disturbances=False`: not,
as `dogger evaluate` runs a task whose `[disturbances] in_evaluation` is false). Δs, E and CoT by the
task's `[measure]` definitions (robot.measure, the one place they are computed). A design that falls
or turns NaN is flagged and gets the task's penalty from the selection loop.

Padding (on by default off the CPU): the episode compiles once per batch size, and on a GPU an
episode is latency-bound (FINDINGS.md: 20 designs cost 14.5 s, 100 cost 16.6 s), so a call smaller
than the largest batch compiled or reserved (`reserve`, which `select` calls with its plan's
largest round) is padded with copies of its last design and the copies' results are dropped. The
thesis scheme (100 start-up designs, then rounds of 20) and the large-batch mode then compile once.
On the CPU the cost is per design, so there it pads only if asked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from codesign.selection.evaluator import EvalResult
from codesign.task import Task
from robot.energy import P_SYSTEM_W
from robot.measure import figures


def pad_rows(designs: np.ndarray, size: int) -> np.ndarray:
    """`designs` (n, 5) with copies of its last row appended up to `size` rows (n <= size)."""
    return np.concatenate([designs, np.repeat(designs[-1:], size - len(designs), axis=0)])


class MjxEvaluator:
    """`MjxEvaluator(policy_dir, task)(designs (B, 5), seed) -> [EvalResult]`; the call's episode
    (`codesign.rollout.Episode`, padded rows included) stays in `last_episode` for tracking curves.
    The designs are of the policy's design space, as the selection gives them
    (`DesignSpace.evaluated_vectors`: (B, 5), or (B, dimension) for a space that drives more)."""

    last_episode = None

    def __init__(self, policy: str | Path, task: Task, *, pad: bool | None = None, backend: str = "jax",
                 disturbances: bool = True):
        import jax

        from codesign.bundle import training_env
        from codesign.env.config import EnvConfig
        from codesign.evaluation import checkpoint_file
        from codesign.ppo.export import load_policy

        self.task = task
        ckpt = checkpoint_file(Path(policy))
        self.policy = load_policy(ckpt)
        trained = training_env(ckpt)  # the design space the policy was trained on
        d = task.disturbances
        on = bool(disturbances)
        self.disturbances = on
        self.config = EnvConfig(
            domain_randomisation=False, payload_kg=task.payload_kg, kick_velocity=d.kick_velocity_mps if on else 0.0,
            push_interval_steps=d.push_interval_steps,
            observation_noise=0.065 if d.observation_noise and on else 0.0,
            spring_offset_noise_mm=1.0 if d.spring_offset_noise and on else 0.0, backend=backend,
            design_space=trained.design_space, design_space_sha256=trained.design_space_sha256,
        )
        space = self.config.space
        self.design_width = 5 if space.core_only else space.dimension  # columns of a designs array
        self._env = None
        self._size = None
        self.pad = jax.default_backend() != "cpu" if pad is None else bool(pad)
        self._reserved = 0
        self.compiled_sizes: list[int] = []  # batch sizes compiled so far, in order

    def reserve(self, size: int) -> None:
        """The largest batch coming: with padding on, every smaller call runs at this size."""
        self._reserved = max(self._reserved, int(size))

    def _env_for(self, designs: np.ndarray):
        from codesign.env.bank import build_bank
        from codesign.rollout import episode_env

        bank = build_bank(self.config, designs=designs, randomise_torso=False)
        if self._env is None or self._size != len(designs):  # one compile per batch size
            self._size = len(designs)
            self.compiled_sizes.append(len(designs))
        self._env, rows = episode_env(self.config, bank)  # shared by the evaluators of one env config
        return self._env, rows

    def _padded(self, designs: np.ndarray) -> np.ndarray:
        return pad_rows(designs, max(len(designs), self._reserved, self._size or 0)) if self.pad else designs

    def __call__(self, designs: np.ndarray, seed: int) -> list[EvalResult]:
        from codesign.rollout import run_episode

        designs = np.asarray(designs, dtype=np.float64)
        env, rows = self._env_for(self._padded(designs))
        commands = self.task.commands(seed)
        ep = run_episode(env, self.policy, commands, seed=seed, rows=rows)
        self.last_episode = ep
        return [self._result(ep, i) for i in range(len(designs))]

    def _result(self, ep, i: int) -> EvalResult:
        return episode_result(ep, i, self.task)


def episode_result(ep, i: int, task: Task, *, energy: str | None = None, distance: str | None = None) -> EvalResult:
    """Design `i` of an episode as an `EvalResult`, by the task's `[measure]` (or the given modes)."""
    if ep.nan[i]:
        return EvalResult(cot=float("inf"), cot_mech=float("inf"), distance=0.0, energy_wh=float("nan"),
                          fell=bool(ep.fell[i]), nan=True, flags=("nan",))
    f = figures(power_sampled_w=ep.power_mech[i], power_mean_w=ep.power_mech_mean[i], xy=ep.xy[i], dt=ep.dt,
                system_power_w=P_SYSTEM_W, energy_mode=energy or task.measure.energy,
                distance_mode=distance or task.measure.distance)
    return EvalResult(cot=f.cot, cot_mech=f.cot_mech, distance=f.distance_m, energy_wh=f.energy_wh,
                      fell=bool(ep.fell[i]), nan=False, flags=("fell",) if ep.fell[i] else (),
                      energy_mech_wh=f.energy_mech_wh)


def install(backend: str = "jax") -> None:
    """Register under the directory scheme, so `dogger select --policy RUN_DIR` uses it (physics on
    `backend`: jax or warp)."""
    from codesign.selection.evaluators import DIRECTORY_SCHEME, register_evaluator

    register_evaluator(DIRECTORY_SCHEME, lambda path, task: MjxEvaluator(path, task, backend=backend))


__all__ = ["MjxEvaluator", "episode_result", "install"]
