"""Run output: TensorBoard scalars (tensorboardX), a rich progress bar, and ``logging`` lines.

TensorBoard gets every metric the training step returns, under a tag that says its unit
(`tensorboard_tag`): ``reward/<name>`` (each weighted reward term, per-step mean, dimensionless),
``env/<quantity>_<unit>`` (env metrics that are physical quantities, e.g. ``env/power_motor_W``),
``episode/return`` and ``episode/length_steps`` (episodes that ended in the iteration), ``loss/*``,
``policy/*``, ``train/*``, ``eval/*`` and ``perf/*`` (``env_steps_per_s``, ``iteration_s``,
``compile_s``, ``wall_s``). The x axis is env steps. Metric keys elsewhere (the history, progress
callbacks) keep their short names. On resume the writer purges events past the checkpoint, so a
resumed curve has no duplicate tail. docs/training.md lists every tag with its unit.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

# Metric key -> TensorBoard tag, for keys whose tag names a unit. Env metrics that are physical
# quantities are logged by the step as ``reward/<name>`` (every env metric is); their tags move to
# ``env/`` with the unit, so they do not read as reward terms. Keys not listed keep their name:
# reward terms, returns, losses and policy statistics are dimensionless (docs/training.md).
_TAGS = {
    "reward/power_motor": "env/power_motor_W",  # Eq. 4: copper loss + back-EMF term of the 12 motors
    "reward/forward_velocity": "env/forward_velocity_m_per_s",
    "reward/power_motor_mean": "env/power_motor_mean_W",  # Eq. 4 averaged over the control step's physics steps
    "reward/power_copper_mean": "env/power_copper_mean_W",  # its winding-loss term
    "reward/power_emf_mean": "env/power_emf_mean_W",  # its back-EMF term
    "episode/length": "episode/length_steps",
    "perf/steps_per_s": "perf/env_steps_per_s",
}


def tensorboard_tag(key: str) -> str:
    """The TensorBoard tag of a metric key (`_TAGS`; ``eval/`` keys map like their training ones)."""
    if key in _TAGS:
        return _TAGS[key]
    if key.startswith("eval/"):
        rest = key[len("eval/"):]
        if rest == "episode_length":
            return "eval/episode_length_steps"
        if rest in _TAGS:
            return "eval/" + _TAGS[rest]
    return key


class RunLogger:
    """Writes metrics to TensorBoard and drives a progress bar; both optional.

    Args:
        out_dir: run folder (TensorBoard events go to ``out_dir/tb``); None disables TensorBoard.
        total_steps: env steps of the whole run (progress bar total).
        start_steps: env steps already done (resume).
        tensorboard: write TensorBoard events.
        progress_bar: show a rich progress bar (env steps/s, ETA).
    """

    def __init__(self, out_dir: str | os.PathLike[str] | None, *, total_steps: int, start_steps: int,
                 tensorboard: bool, progress_bar: bool) -> None:
        self._writer = self._open_writer(out_dir, start_steps) if tensorboard and out_dir is not None else None
        self._progress = None
        self._task = None
        if progress_bar:
            self._start_progress(total_steps, start_steps)

    @staticmethod
    def _open_writer(out_dir: str | os.PathLike[str], start_steps: int) -> Any:
        try:
            from tensorboardX import SummaryWriter
        except ImportError:
            log.warning("tensorboardX is not installed: no TensorBoard events (metrics stay in checkpoints)")
            return None
        purge = start_steps if start_steps > 0 else None
        return SummaryWriter(logdir=str(Path(out_dir) / "tb"), purge_step=purge)

    def _start_progress(self, total_steps: int, start_steps: int) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self._progress = Progress(
            TextColumn("[bold]PPO[/]"), BarColumn(),
            TextColumn("{task.completed:,.0f}/{task.total:,.0f} steps"),
            TextColumn("{task.fields[sps]:,.0f} steps/s"), TextColumn("ETA"), TimeRemainingColumn(),
            TextColumn("{task.fields[ret]}"),
        )
        self._progress.start()
        self._task = self._progress.add_task("train", total=total_steps, completed=start_steps, sps=0.0, ret="")

    def write(self, env_steps: int, metrics: dict[str, float]) -> None:
        """Record one iteration's metrics at ``env_steps``."""
        if self._writer is not None:
            for key, value in metrics.items():
                self._writer.add_scalar(tensorboard_tag(key), value, env_steps)
        if self._progress is not None:
            ret = metrics.get("episode/return")
            self._progress.update(self._task, completed=env_steps, sps=metrics.get("perf/steps_per_s", 0.0),
                                  ret="" if ret is None else f"return {ret:.3g}")

    def close(self) -> None:
        """Flush and close everything."""
        if self._writer is not None:
            self._writer.close()
        if self._progress is not None:
            self._progress.stop()
