"""Design selection (thesis Sec. III-B2): Optuna TPE over the design box, against a task's CoT.

Entry points:
  * `select(evaluator, task, budget=..., storage=...)` runs or continues a study (`loop`).
  * `BatchEvaluator` / `EvalResult`: the contract an evaluator meets (`evaluator`).
  * `make_evaluator(spec, task)`: `--policy` specs to evaluators (`evaluators`, `analytic`).
  * `open_storage(url)`: SQLite, PostgreSQL, journal-file storages (`storage`).
  * `comparison_table`, `consistency_table`, `bar_chart_png`, `radar_chart_png` (`reports`, `charts`).
"""

from codesign.selection.errors import (
    EvaluatorError,
    ReportError,
    SelectionError,
    StorageError,
    StudyMismatchError,
)
from codesign.selection.evaluator import BatchEvaluator, EvalResult, objective_value
from codesign.selection.evaluators import make_evaluator, register_evaluator
from codesign.selection.loop import BatchPlan, Progress, SelectionResult, default_study_name, select
from codesign.selection.sampler import SamplerConfig
from codesign.selection.storage import StorageHandle, open_storage
from codesign.selection.workers import WorkerIdentity, fail_worker_trials

__all__ = [
    "BatchEvaluator",
    "BatchPlan",
    "EvalResult",
    "EvaluatorError",
    "Progress",
    "ReportError",
    "SamplerConfig",
    "SelectionError",
    "SelectionResult",
    "StorageError",
    "StorageHandle",
    "StudyMismatchError",
    "WorkerIdentity",
    "default_study_name",
    "fail_worker_trials",
    "make_evaluator",
    "objective_value",
    "open_storage",
    "register_evaluator",
    "select",
]
