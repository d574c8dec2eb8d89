"""The thesis's comparisons on MJX: designs side by side (Tab. XIV, Fig. 9) and consistency over seeds
(Tab. XVII, Fig. 10). Every design of one comparison runs in one batch, with common random numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from codesign.selection.reports import comparison_table
from codesign.task import Task
from geometry.design import Design


def best_design(storage: str) -> tuple[str, Design]:
    """The best COMPLETE trial of the (single) study in `storage`, as a Design."""
    import optuna

    from codesign.selection.space import design_of

    names = optuna.get_all_study_names(storage)
    if len(names) != 1:
        raise ValueError(f"{storage} holds {len(names)} studies; give one with exactly one study")
    study = optuna.load_study(study_name=names[0], storage=storage)
    return f"best (trial {study.best_trial.number})", design_of(study.best_trial.params)


def evaluate_designs(policy: Path, task: Task, designs: dict[str, Design], *, seed: int = 0):
    """Results per design label (an `EvalResult` each)."""
    from codesign.selection.mjx_evaluator import MjxEvaluator

    evaluator = MjxEvaluator(policy, task)
    vectors = np.array([d.as_vector() for d in designs.values()])
    results = evaluator(vectors, seed)
    return dict(zip(designs, results))


def compare(policy: Path, task: Task, designs: dict[str, Design], *, seed: int = 0, baseline: str = "d1n"):
    results = evaluate_designs(policy, task, designs, seed=seed)
    return comparison_table(results, baseline, title=f"{task.name}: seed {seed}"), results
