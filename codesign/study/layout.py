"""Names in a study folder that several modules share, and nothing else: the stage modules (runner,
consistency, specialised) write these files and the report reads them, so neither imports the other.

    DIR/study.toml, DIR/stages.json           the spec and the stages' record (`codesign.study.state`)
    DIR/policy/policy.json                    the policy stage
    DIR/select/<task>.json, <task>.db         a task's selection summary and its Optuna storage
    DIR/evaluate/<task>.json, _tracking.npz   the compared designs on the evaluation episode
    DIR/export/<task>/, DIR/bundle/<task>/    print files and model, the deployable bundle
    DIR/consistency/<task>.json, _*.png       `dogger consistency --study DIR`
    DIR/specialised/specialised.json          `dogger specialise --study DIR`
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

STAGES_FILE = "stages.json"
CONSISTENCY_FOLDER = "consistency"
SPECIALISED_FOLDER = "specialised"
SPECIALISED_RESULT = "specialised.json"


def selected_label(task_name: str) -> str:
    """The label of the design selected for a task, in tables and figures."""
    return f"{task_name}*"


def read_json(path: Path) -> Any | None:
    """The JSON file's content, or None where the file is not there."""
    path = Path(path)
    return json.loads(path.read_text()) if path.is_file() else None
