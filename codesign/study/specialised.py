"""Universal against specialised policies for a study (thesis Sec. IV-D2, Tab. XVIII, Fig. 11).

`run_specialised(DIR)` trains, for each of the study's compared designs (the thesis: d1n, d2n,
d1star, d2star), a policy π_s on that design alone with the study's preset and its [ppo]/[env] tables
(the universal policy's hyper-parameters; `[env] fixed_design`), then scores π_s and the study's universal policy π_u on
each design in the study's first task's evaluation episode (the same episode for both): the episode
reward (the weighted reward terms summed, Tab. XVIII's score) and the CoT. Training runs in DIR/specialised/<design>/, resumable in `--time-limit` pieces (carry
the folder between machines); the table is DIR/specialised/specialised.json and .md, and the study's
report shows it.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from codesign.study import state
from codesign.study.selecting import TimeLimitReached, finite_or_none
from codesign.study.layout import SPECIALISED_FOLDER, SPECIALISED_RESULT
from codesign.study.spec import StudyError

FOLDER = SPECIALISED_FOLDER
RESULT = SPECIALISED_RESULT
# Tab. XVIII: (π_u reward, π_s reward) per design; π_u vs π_s, (π_u − π_s)/π_s, is −0.8 … +13.8 % there.
THESIS_REWARDS = {"d1n": (251.08, 253.00), "d2n": (252.73, 252.31), "d1star": (251.52, 253.04),
                  "d2star": (248.36, 218.19)}
GOAL_PCT = 5.0  # the issue's: |π_u vs π_s| <= 5 % on all four


def run_specialised(root: str | Path, *, designs: list[str] | None = None, steps: int | None = None, say=print,
                    time_limit_s: float | None = None) -> dict[str, Any]:
    """The Tab. XVIII data of the study in `root` (also written to DIR/specialised/specialised.json).

    Raises StudyError (not a study with a policy, unknown design) and TimeLimitReached (stopped; the
    same call continues)."""
    from codesign.comparisons import specialise
    from codesign.study.runner import Context, open_study
    from geometry.design import Design

    root, spec, folder = open_study(root, needs=("policy",))
    compared = dict(spec.designs_to_compare)
    chosen = list(compared) if designs is None else designs
    unknown = [d for d in chosen if d not in compared]
    if unknown or not chosen:
        raise StudyError(f"--designs {','.join(unknown) or '(none)'}: not among the study's designs_to_compare; "
                         f"allowed: {', '.join(compared)}")
    with folder.lock():
        deadline = None if time_limit_s is None else time.monotonic() + time_limit_s
        ctx = Context(spec, folder, say, None, deadline)
        task = ctx.evaluation_tasks[ctx.tasks[0].name]
        steps = steps if steps is not None else spec.train_steps
        work = root / FOLDER
        space = ctx.design_space()  # the policy's: designs_to_compare are of it
        rows, complete = specialise(ctx.checkpoint(), {d: Design.from_vector(compared[d], space) for d in chosen},
                                    preset=spec.preset, out=work, task=task, seed=spec.seed, steps=steps,
                                    stop_after_s=time_limit_s, say=say, tables=spec.training_tables())
        if not complete:
            raise TimeLimitReached("training stopped at the time limit, its checkpoint kept")
        data = {"preset": spec.preset, "train_steps": steps, "seed": spec.seed, "task": task.name,
                "universal": str(ctx.checkpoint().relative_to(root)) if ctx.checkpoint().is_relative_to(root)
                else str(ctx.checkpoint()),
                "rows": [{k: (finite_or_none(v) if isinstance(v, float) else v) for k, v in r.items()}
                         | {"thesis": THESIS_REWARDS.get(r["design"])} for r in rows],
                "goal_pct": GOAL_PCT}
        state.write_json(work / RESULT, data)
        (work / "specialised.md").write_text(markdown(data))
    return data


def markdown(data: dict) -> str:
    head = ("| design | π_u reward | π_s reward | π_u vs π_s [%] | thesis π_u / π_s | "
            "CoT π_u [J/m] | CoT π_s [J/m] | CoT π_u vs π_s [%] |\n|---|---|---|---|---|---|---|---|\n")
    lines = []
    for r in data["rows"]:
        thesis = r.get("thesis")
        t = f"{thesis[0]:.2f} / {thesis[1]:.2f} ({100 * (thesis[0] - thesis[1]) / thesis[1]:+.1f} %)" if thesis else "—"
        f = lambda v, fmt="{:.2f}": "—" if v is None else fmt.format(v)  # noqa: E731
        lines.append(f"| {r['design']} | {f(r['universal_reward'])} | {f(r['specialised_reward'])} | "
                     f"{f(r['change_pct'], '{:+.1f}')} | {t} | {f(r.get('universal_cot'))} | "
                     f"{f(r.get('specialised_cot'))} | {f(r.get('cot_change_pct'), '{:+.1f}')} |")
    return (f"# π_u vs π_s ({data['preset']} preset; reward and CoT on {data['task']}, seed {data['seed']})\n\n"
            + head + "\n".join(lines) + "\n")


def load(root: Path) -> dict | None:
    path = Path(root) / FOLDER / RESULT
    return json.loads(path.read_text()) if path.is_file() else None
