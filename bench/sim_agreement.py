"""Sim-to-sim agreement (issue 18, item 2): `dogger robot sim` vs `dogger evaluate` per design, side by side.

For d1n, d2n, d1star, d2star and N seeded random designs, on task 1 and a shortened task 2, both
without the task's random disturbances (they exist only in MJX; `--disturbances` keeps them on the
MJX side): distance, energy and CoT from the MJX evaluation (one batch, the shipped universal policy)
and from the robot runtime on emulated motors and the C MuJoCo plant (a bundle written as
`dogger bundle` writes one, default deploy.toml), the differences in %, and Spearman's rank
correlation of CoT across the designs. The sim's CoT is compared on the evaluation's accounting
(Eq. 8: E_mech sampled at the end of each 20 ms period); the integral of Eq. 4 over the model
timesteps (what the power board measures) is in the last columns. See docs/robot.md.

Run (the lead's re-run after a model change is this one command):
    python bench/sim_agreement.py [--random 6] [--seed 0] [--tasks task1,task2] \
        [--steps task1=6000,task2=3000] [--designs d1n,d2n,...] [--json out.json]
Exit status 0 when every design is within 5 % in CoT and Spearman >= 0.9, 1 when not.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import logging
import sys
import time
from pathlib import Path

with contextlib.redirect_stdout(io.StringIO()):  # mjx prints "Failed to import warp" on stdout
    from codesign import sim_agreement as sa
from geometry import Design

DEFAULT_STEPS = {"task1": 6000, "task2": 3000}


def _steps(text: str) -> dict[str, int]:
    out = dict(DEFAULT_STEPS)
    for item in filter(None, (t.strip() for t in text.split(","))):
        name, _, n = item.partition("=")
        out[name] = int(n)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default=str(sa.PACKAGED_POLICY), help="run folder (default: the shipped π_u)")
    parser.add_argument("--designs", default=",".join(sa.NAMED_DESIGNS),
                        help="names separated by ',' or five-number designs separated by ';'")
    parser.add_argument("--random", type=int, default=6, help="seeded random designs added")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random designs")
    parser.add_argument("--eval-seed", type=int, default=0, help="the task's seed (commands, MJX noise)")
    parser.add_argument("--tasks", default="task1,task2")
    parser.add_argument("--steps", default="", help="episode steps per task, e.g. task1=6000,task2=3000")
    parser.add_argument("--disturbances", action="store_true", help="keep the task's disturbances in MJX")
    parser.add_argument("--json", help="write rows and summaries here")
    args = parser.parse_args()
    logging.basicConfig(level=logging.ERROR)

    sep = ";" if ";" in args.designs else ","
    designs = [Design.parse(t.strip()) for t in args.designs.split(sep) if t.strip()]
    designs += sa.random_designs(args.random, args.seed)
    steps = _steps(args.steps)
    out: dict = {"policy": args.policy, "seed": args.eval_seed, "designs": [d.label() for d in designs],
                 "disturbances": args.disturbances, "tasks": {}}
    ok = True
    for name in filter(None, (t.strip() for t in args.tasks.split(","))):
        task = sa.agreement_task(name, steps.get(name), disturbances=args.disturbances)
        print(f"## {task.name}: {task.episode_steps} steps ({task.duration_s:g} s), payload {task.payload_kg:g} kg, "
              f"seed {args.eval_seed}", flush=True)
        tic = time.perf_counter()
        rows = sa.compare(Path(args.policy), task, designs, args.eval_seed,
                          progress=lambda r: print(f"  {r['design']}: CoT MJX {r['mjx']['cot']:.1f}, sim "
                                                   f"{r['sim']['cot']:.1f} ({r['diff_pct']['cot']:+.1f} %)",
                                                   file=sys.stderr, flush=True))
        summ = sa.summary(rows)
        summ["seconds"] = time.perf_counter() - tic
        print(sa.markdown(rows, summ))
        print(f"({summ['seconds']:.0f} s)\n", flush=True)
        ok &= summ["goal_met"]
        out["tasks"][task.name] = {"rows": rows, "summary": summ}
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=str) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
