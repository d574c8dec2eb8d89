"""Consistency of a study's design selection over seeds (thesis Sec. IV-D1, Tab. XVII, Fig. 10).

`run_consistency(DIR, seeds=5)` repeats each task's selection of the finished study in DIR with
`seeds` other seeds (the study's seed + 1, + 2, ...), with the study's policy, budget, batch and
start-up trials; the seed moves the sampler, the start-up designs, the noise and pushes, and task 2's
random commands (`selecting.select_task`). Then every run's pick and the study's own pick (the
reference, `task1*`) are evaluated in one batch on the selection task under the study's seed (common
random numbers: the picks are compared on the same episode), and the change of each against the
reference is the table's last column.

Everything lives in DIR/consistency/: `<task>_seed<k>.db` (each run's Optuna storage, resumable:
a killed run keeps its finished rounds) and `.json`, then `<task>.json`, `.md`, `.csv` and
`<task>_cot.png`, `<task>_designs.png`. `inputs.json` records what the runs depend on (the study's
select-stage digest and policy); when that changes the folder is started over. The study's report
shows the tables once they exist (`dogger study run DIR --redo report`, which `dogger consistency
--study DIR` runs at the end).
"""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from codesign.study import state
from codesign.study.selecting import TimeLimitReached, finite_or_none, select_task
from codesign.study.layout import CONSISTENCY_FOLDER
from codesign.study.spec import StudyError

FOLDER = CONSISTENCY_FOLDER
# The thesis's spread of the five runs against the seed-0 pick (Sec. IV-D1) and the goal.
THESIS_RANGE_PCT = {"task1": (-0.03, 1.97), "task2": (1.13, 5.73)}
GOAL_PCT = {"task1": 1.0, "task2": 2.0}


def seed_list(study_seed: int, seeds: int) -> list[int]:
    """The seeds of the repeated runs: the study's seed + 1 ... + `seeds`."""
    return [study_seed + k for k in range(1, seeds + 1)]


def run_label(task: str, seed: int) -> str:
    return f"{task}_seed{seed}"


def run_consistency(root: str | Path, *, seeds: int = 5, say=print, time_limit_s: float | None = None
                    ) -> dict[str, dict[str, Any]]:
    """The consistency tables of the study in `root`, {task: table data}; see the module docstring.

    Raises StudyError (not a finished selection, bad `seeds`) and TimeLimitReached (stopped at the
    time limit; rerunning continues)."""
    from codesign.study.runner import Context, open_study

    if isinstance(seeds, bool) or not isinstance(seeds, int) or not 1 <= seeds <= 20:
        raise StudyError(f"--seeds = {seeds!r} is out of range; allowed: an integer from 1 to 20 (thesis: 5)")
    root, spec, folder = open_study(root, needs=("policy", "select"))
    with folder.lock():
        deadline = None if time_limit_s is None else time.monotonic() + time_limit_s
        ctx = Context(spec, folder, say, None, deadline)
        work = root / FOLDER
        inputs = {"select": folder.entry("select")["digest"], "policy": folder.entry("policy")["digest"],
                  "study": spec.digest(), "seeds": seed_list(spec.seed, seeds)}
        _start_over_if_stale(work, inputs, say)
        work.mkdir(parents=True, exist_ok=True)
        state.write_json(work / "inputs.json", inputs)
        out, started = {}, False
        for task in ctx.tasks:
            picks = {}
            for s in inputs["seeds"]:
                name = run_label(task.name, s)
                done = work / f"{name}.json"
                if done.exists():
                    picks[s] = json.loads(done.read_text())
                    continue
                left = ctx.time_left()
                if started and left is not None and left <= 0:  # the first run of a call always makes progress
                    raise TimeLimitReached(f"{name}: not started")
                say(f"consistency {task.name}: seed {s} ({len(picks) + 1} of {seeds})")
                started = True
                picks[s] = select_task(ctx, task, work, seed=s, name=name)
            out[task.name] = _table(ctx, task, picks, work)
    return out


def _start_over_if_stale(work: Path, inputs: dict, say) -> None:
    old = work / "inputs.json"
    if not old.exists():
        return
    recorded = json.loads(old.read_text())
    if {k: v for k, v in recorded.items() if k != "seeds"} != {k: v for k, v in inputs.items() if k != "seeds"}:
        say(f"consistency: the study's selection or policy changed since {work} was made; starting over")
        shutil.rmtree(work)


def _table(ctx, task, picks: dict[int, dict], work: Path) -> dict[str, Any]:
    """Evaluate the reference pick and every run's pick together; write the task's table files."""
    from codesign.selection.charts import bar_chart_png, radar_chart_png
    from codesign.selection.reports import ConsistencyEntry, comparison_table, consistency_table
    from codesign.study.layout import selected_label
    from geometry.design import Design

    spec = ctx.spec
    reference = selected_label(task.name)
    vectors = {reference: ctx.selected()[task.name]["best_design"]}
    vectors |= {f"{reference} seed {s}": p["best_design"] for s, p in picks.items()}
    results, _ = ctx.evaluator(task).run(np.array(list(vectors.values())), spec.seed)
    by_label = dict(zip(vectors, results, strict=True))
    seeds = {reference: spec.seed} | {f"{reference} seed {s}": s for s in picks}
    entries = [ConsistencyEntry(label, Design.from_vector(v), by_label[label].cot, seeds[label])
               for label, v in vectors.items()]
    title = (f"{task.name}: the study's pick and {len(picks)} selections with other seeds, evaluated together "
             f"(seed {spec.seed}, {task.episode_steps} steps)")
    table = consistency_table(entries, reference, title=title)
    changes = [r["change_pct"] for r in table.rows if r["label"] != reference]
    finite = [c for c in changes if np.isfinite(c)]
    data = {
        "task": task.name, "seed": spec.seed, "episode_steps": task.episode_steps, "reference": reference,
        "title": title, "trials": spec.trials, "batch": spec.batch, "startup_trials": spec.startup_trials,
        "rows": [{k: (finite_or_none(v) if isinstance(v, float) else v) for k, v in r.items()}
                 | {"fell": bool(by_label[r["label"]].fell),
                    "cot_in_select": finite_or_none((picks.get(r["seed"]) or {}).get("best_value"))}
                 for r in table.rows],
        "change_pct_range": [min(finite), max(finite)] if finite else None,
        "thesis_change_pct_range": THESIS_RANGE_PCT.get(task.name),
        "goal_pct": GOAL_PCT.get(task.name),
    }
    state.write_json(work / f"{task.name}.json", data)
    (work / f"{task.name}.md").write_text(f"# {title}\n\n" + table.to_markdown())
    (work / f"{task.name}.csv").write_text(table.to_csv())
    by = comparison_table(by_label, baseline=reference, title=title)
    bar_chart_png({task.name: by}, work / f"{task.name}_cot.png",
                  title=f"{task.name}: CoT change vs the study's pick {reference} [%]", dpi=360, omit_baseline=True)
    radar_chart_png({label: Design.from_vector(v) for label, v in vectors.items()}, work / f"{task.name}_designs.png",
                    title=f"{task.name}: the picks of {len(picks) + 1} seeds (parameters, box-normalised)", dpi=360)
    ctx.say(f"consistency {task.name}: " + ", ".join(
        f"seed {r['seed']} {r['change_pct']:+.2f} %" for r in table.rows if r["label"] != reference))
    return data
