"""Is MuJoCo Warp the same physics as MJX-JAX? Issue 23's equivalence check, both backends in one process.

For the walk check's designs (d1n, d2n, d1star, d2star and N seeded random ones, bench/walk_check.py):
1. the walk check on each backend (20 s at 0.5 m/s): tracking error, fall, the widest loop gap;
2. the task's selection episode (default task 1, the evaluator `dogger select` uses, seed `--seed`)
   on each backend: CoT per design.
Passes when, on the second backend, every design walks (|vx - 0.5| <= 0.1 m/s, no fall), no loop
opens past 1 mm, and every design's task CoT is within 2 % of the first backend's. Prints a table
per design and the worst figures; `--json` keeps every row. Exit 0 when it passes, 1 when not,
2 when a backend cannot run here.

Run: python bench/backend_agreement.py RUN_DIR [--backends jax,warp] [--task task1] [--random 16]
                                        [--seed 0] [--steps N] [--walk-seconds S] [--json agreement.json]
`--steps` and `--walk-seconds` shorten the episodes (a quick look on the CPU, with DOGGER_WARP_CPU=1).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import sys
import time

import numpy as np

with contextlib.redirect_stdout(io.StringIO()):
    from codesign.evaluation import evaluate_policy
sys.path.insert(0, __file__.rsplit("/", 1)[0])
from walk_check import MAX_ERROR, SECONDS, SPEED, designs  # noqa: E402

MAX_LOOP_MM, MAX_COT_REL = 1.0, 0.02


def run_backend(policy: str, backend: str, ds: list, task_name: str, seed: int, steps: int | None,
                seconds: float) -> dict:
    from codesign.selection.mjx_evaluator import MjxEvaluator
    from codesign.task import load_task

    tic = time.perf_counter()
    walk = evaluate_policy(policy, ds, speed=SPEED, seconds=seconds, seed=seed, backend=backend)
    t_walk = time.perf_counter() - tic
    task = load_task(task_name)
    if steps:
        task = dataclasses.replace(task, episode_steps=min(steps, task.episode_steps))
    tic = time.perf_counter()
    evaluator = MjxEvaluator(policy, task, backend=backend, pad=False)
    results = evaluator(np.array([d.as_vector() for d in ds]), seed)
    t_task = time.perf_counter() - tic
    loops = evaluator.last_episode.loop_gap * 1e3
    return {"backend": backend, "walk": walk, "walk_s": t_walk, "task_s": t_task,
            "task": [{"cot": r.cot, "distance": r.distance, "fell": r.fell, "loop_gap_mm": float(g)}
                     for r, g in zip(results, loops)]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy", help="run folder or checkpoint file")
    parser.add_argument("--backends", default="jax,warp", help="reference,candidate")
    parser.add_argument("--task", default="task1")
    parser.add_argument("--random", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None, help="cut the task episode to this many steps")
    parser.add_argument("--walk-seconds", type=float, default=SECONDS, help="length of the walk check")
    parser.add_argument("--json", help="write every row here")
    args = parser.parse_args()
    from codesign.env.backend import BackendError, require

    backends = args.backends.split(",")
    if len(backends) != 2:
        print(f"error: --backends takes two names, reference,candidate; got {args.backends!r}", file=sys.stderr)
        return 2
    try:
        for b in backends:
            require(b)
    except BackendError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.random < 0 or args.seed < 0:
        print("error: --random and --seed must be >= 0", file=sys.stderr)
        return 2
    ds = designs(args.random, args.seed)
    ref, cand = (run_backend(args.policy, b, ds, args.task, args.seed, args.steps, args.walk_seconds) for b in backends)
    print(f"walk check {args.walk_seconds:.0f} s at {SPEED} m/s ({ref['walk_s']:.0f} s / {cand['walk_s']:.0f} s) and "
          f"{args.task} seed {args.seed} ({ref['task_s']:.0f} s / {cand['task_s']:.0f} s): "
          f"{backends[0]} -> {backends[1]}")
    print(f"{'design':42s} {'|vx-0.5|':>17s} {'fell':>11s} {'loop mm':>11s} {'task CoT J/m':>17s} {'dCoT':>7s}")
    rows, ok_all = [], True
    for i, d in enumerate(ds):
        wr, wc, tr, tc = ref["walk"][i], cand["walk"][i], ref["task"][i], cand["task"][i]
        rel = (tc["cot"] - tr["cot"]) / tr["cot"]
        loop = max(wc["loop_gap_mm"], tc["loop_gap_mm"])
        ok = (wc["tracking_error"] <= MAX_ERROR and not wc["fell"] and not tc["fell"] and loop <= MAX_LOOP_MM
              and abs(rel) <= MAX_COT_REL)
        ok_all &= ok
        rows.append({"label": d.label(), "design": list(d.as_vector()), "ok": ok, "cot_rel": rel,
                     backends[0]: {"walk": wr, "task": tr}, backends[1]: {"walk": wc, "task": tc}})
        print(f"{d.label():42s} {wr['tracking_error']:8.3f} {wc['tracking_error']:8.3f} "
              f"{str(wr['fell'] or tr['fell']):>5s} {str(wc['fell'] or tc['fell']):>5s} "
              f"{max(wr['loop_gap_mm'], tr['loop_gap_mm']):5.2f} {loop:5.2f} "
              f"{tr['cot']:8.1f} {tc['cot']:8.1f} {rel * 100:+6.2f}%  {'ok' if ok else 'FAIL'}")
    worst_rel = max(abs(r["cot_rel"]) for r in rows)
    worst_loop = max(max(r[backends[1]]["walk"]["loop_gap_mm"], r[backends[1]]["task"]["loop_gap_mm"]) for r in rows)
    cots = np.array([[r[b]["task"]["cot"] for b in backends] for r in rows])
    rank = np.corrcoef(np.argsort(np.argsort(cots[:, 0])), np.argsort(np.argsort(cots[:, 1])))[0, 1]
    print(f"{sum(r['ok'] for r in rows)}/{len(rows)} agree; worst |dCoT| {worst_rel * 100:.2f} % "
          f"(allowed {MAX_COT_REL * 100:.0f} %), widest loop on {backends[1]} {worst_loop:.2f} mm "
          f"(allowed {MAX_LOOP_MM:.0f}), Spearman of task CoT {rank:.3f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"backends": backends, "task": args.task, "seed": args.seed, "steps": args.steps,
                       "worst_cot_rel": worst_rel, "worst_loop_mm": worst_loop, "spearman": rank,
                       "passed": bool(ok_all), "rows": rows,
                       "seconds": {b: {"walk": r["walk_s"], "task": r["task_s"]} for b, r in zip(backends, (ref, cand))}},
                      f, indent=1)
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
