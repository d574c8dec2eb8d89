"""Co-design studies: one command from the design space to print files and a policy (docs/study.md).

    spec = load_study("codesign/studies/smoke.toml")     # strict; refuses before anything runs
    result = run_study(spec, "runs/smoke")               # or resume_study("runs/smoke")
    result.report                                         # runs/smoke/report/index.html

Stages (each skipped when its outputs are complete and valid, see `runner`): policy, select,
evaluate, export, bundle, report. Heavy libraries (JAX, MJX, Optuna, cadquery) load in the stages.
"""

from __future__ import annotations

import importlib
from typing import Any

# Loaded on first use (PEP 562), so that importing one module of the package (the report, the spec)
# does not load the stage runner.
_FROM = {"STAGE_NAMES": "runner", "StageOutcome": "runner", "StudyResult": "runner", "resume_study": "runner",
         "run_study": "runner", "status": "runner", "StudyError": "spec", "StudySpec": "spec",
         "load_study": "spec", "parse_study": "spec"}


def __getattr__(name: str) -> Any:
    if name not in _FROM:
        raise AttributeError(f"module 'codesign.study' has no attribute {name!r}")
    return getattr(importlib.import_module(f"codesign.study.{_FROM[name]}"), name)

__all__ = [
    "STAGE_NAMES", "StageOutcome", "StudyError", "StudyResult", "StudySpec", "load_study", "parse_study",
    "resume_study", "run_study", "status",
]
