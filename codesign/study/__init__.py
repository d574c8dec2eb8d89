"""Co-design studies: one command from the design space to print files and a policy (docs/study.md).

    spec = load_study("codesign/studies/smoke.toml")     # strict; refuses before anything runs
    result = run_study(spec, "runs/smoke")               # or resume_study("runs/smoke")
    result.report                                         # runs/smoke/report/index.html

Stages (each skipped when its outputs are complete and valid, see `runner`): policy, select,
evaluate, export, bundle, report. Heavy libraries (JAX, MJX, Optuna, cadquery) load in the stages.
"""

from codesign.study.runner import STAGE_NAMES, StageOutcome, StudyResult, resume_study, run_study, status
from codesign.study.spec import StudyError, StudySpec, load_study, parse_study

__all__ = [
    "STAGE_NAMES", "StageOutcome", "StudyError", "StudyResult", "StudySpec", "load_study", "parse_study",
    "resume_study", "run_study", "status",
]
