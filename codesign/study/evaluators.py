"""The study's MJX evaluators: one compile per task, padded batches, recorded episodes.

`MjxEvaluator` compiles its episode once per batch size. A study asks every round in batches of
`study.batch` (start-up rounds too) and `PaddedEvaluator` pads a short last round, or the
comparison of the evaluate stage, to that size with copies of its last design, so each task costs
one compile. Every design of one call starts from the same key (common random numbers), so a
design's result does not depend on the other designs of its batch.

`evaluator_for` keeps the evaluators of this process by (checkpoint sha256, task digest, batch):
a resumed or second study in the same process (the tests, a notebook) reuses the compile.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from codesign.selection.evaluator import EvalResult
from codesign.selection.mjx_evaluator import MjxEvaluator, pad_rows
from codesign.task import Task


class PaddedEvaluator:
    """Evaluate any number of designs in chunks of exactly `batch` rows (padding with the last)."""

    def __init__(self, inner: MjxEvaluator, batch: int) -> None:
        self.inner, self.batch = inner, int(batch)

    def run(self, designs: np.ndarray, seed: int) -> tuple[list[EvalResult], np.ndarray]:
        """(results, velocities (n, T, 3)) of n designs: body-frame vx, vy [m/s] and yaw rate [rad/s]
        per control step, the three axes a task commands."""
        designs = np.asarray(designs, dtype=np.float64).reshape(-1, getattr(self.inner, "design_width", 5))
        n = len(designs)
        results: list[EvalResult] = []
        vx: list[np.ndarray] = []
        for start in range(0, n, self.batch):
            chunk = designs[start:start + self.batch]
            k = len(chunk)
            chunk = pad_rows(chunk, self.batch)
            results += list(self.inner(chunk, seed))[:k]
            ep = self.inner.last_episode
            vx.append(np.stack([np.asarray(ep.forward_velocity), np.asarray(ep.lateral_velocity),
                                np.asarray(ep.yaw_rate)], axis=-1)[:k])
        return results, np.concatenate(vx, axis=0)

    def __call__(self, designs: np.ndarray, seed: int) -> list[EvalResult]:
        return self.run(designs, seed)[0]


_CACHE: dict[tuple[str, str, int, bool], PaddedEvaluator] = {}


def evaluator_for(checkpoint: Path, checkpoint_sha: str, task: Task, batch: int, *,
                  disturbances: bool = True) -> PaddedEvaluator:
    """The evaluator of (policy, task, batch): with the task's disturbances (selection) or without
    (`disturbances=False`: an evaluation of a task whose `in_evaluation` is false)."""
    key = (checkpoint_sha, task.digest(), int(batch), bool(disturbances))
    if key not in _CACHE:
        _CACHE[key] = PaddedEvaluator(MjxEvaluator(Path(checkpoint), task, pad=False, disturbances=disturbances),
                                      batch)
    return _CACHE[key]


def clear_cache() -> None:
    _CACHE.clear()
