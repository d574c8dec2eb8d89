"""Wall time of 1000 design-selection trials under a trained policy: the thesis scheme vs large batches.

Both modes run back to back in this process, on the same device, each in a fresh SQLite study (its
own compile included, as a user would see it). The thesis scheme (Tab. IX) evaluates 100 random
start-up designs in one batch, then TPE batches of 20 (45 rounds for 1000 trials); the large-batch
mode asks `--large-batch` designs per round. With `--thesis-rounds K` the thesis scheme stops after
K TPE rounds and its 1000-trial time is extrapolated from the mean round time (printed as such).

Run: python bench/selection_time.py RUN_DIR [--task task1] [--trials 1000] [--large-batch 100]
                                    [--thesis-rounds K] [--modes large,thesis] [--storage sqlite|journal]
                                    [--step unrolled|loop|flat|flat_ls] [--backend jax|warp]

The sampler and the storage cost real time (Tab. IX's TPE: multivariate, group, 192 EI candidates,
constant liar): with an instant objective (RUN_DIR `analytic:bowl`), 1000 trials at batches of 450 take 35 s
in memory, 37 s on a journal file and 52 s on SQLite on this 2-core CPU; the thesis scheme (rounds of
20) 57 s on SQLite.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import tempfile
import time
from pathlib import Path

with contextlib.redirect_stdout(io.StringIO()):
    import optuna

    from codesign.selection import BatchPlan, SamplerConfig, make_evaluator, select
    from codesign.selection.mjx_evaluator import MjxEvaluator
    from codesign.task import load_task

def run_mode(policy: str, task_name: str, budget: int, plan: BatchPlan, startup: int,
             db: Path, storage: str = "sqlite", backend: str = "jax") -> tuple[float, list[tuple[int, float]]]:
    """(wall seconds, [(complete trials, elapsed s) after each round]) of one study."""
    task = load_task(task_name)
    rounds: list[tuple[int, float]] = []
    tic = time.perf_counter()
    evaluator = (make_evaluator(policy, task) if policy.startswith("analytic:")
                 else MjxEvaluator(policy, task, backend=backend))
    url = f"sqlite:///{db}" if storage == "sqlite" else f"journal:///{db.with_suffix('.log')}"
    result = select(evaluator, task, budget=budget, storage=url, plan=plan,
                    sampler=SamplerConfig(n_startup_trials=startup), policy=str(policy),
                    progress=lambda p: rounds.append((p.n_complete, time.perf_counter() - tic)))
    wall = time.perf_counter() - tic
    print(f"  best CoT {result.best_value:.2f} J/m at trial #{result.best_trial}; "
          f"{result.n_failed_designs} failed designs; {result.n_complete} complete", flush=True)
    return wall, rounds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy")
    parser.add_argument("--task", default="task1")
    parser.add_argument("--trials", type=int, default=1000)
    parser.add_argument("--large-batch", default="100", help="designs per round of the large-batch mode; "
                        "a comma list runs one study per size")
    parser.add_argument("--thesis-rounds", type=int, default=None, help="stop the thesis scheme after K TPE rounds")
    parser.add_argument("--modes", default="large,thesis")
    parser.add_argument("--startup", type=int, default=100, help="random start-up trials (Tab. IX: 100)")
    parser.add_argument("--storage", choices=("sqlite", "journal"), default="sqlite",
                        help="the study's storage: a SQLite file (the default of dogger select) or an Optuna "
                             "journal file (on this 2-core CPU: 17 s less for 1000 trials at batches of 450)")
    parser.add_argument("--step", default="unrolled", help="the env's physics-step variant (bench/step_variants.py)")
    parser.add_argument("--backend", default="jax", help="physics: jax (MJX) or warp (MuJoCo Warp, NVIDIA GPU)")
    args = parser.parse_args()
    from codesign.env.backend import BackendError, require

    try:
        require(args.backend)
    except BackendError as exc:
        raise SystemExit(f"error: {exc}")
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    import jax
    import step_variants

    step_variants.apply(args.step)

    print("device", jax.devices()[0], "backend", args.backend, "task", args.task, "trials", args.trials,
          "step", args.step, flush=True)
    summary = []
    with tempfile.TemporaryDirectory() as tmp:
        modes = [m for mode in args.modes.split(",")
                 for m in ([f"large{b}" for b in args.large_batch.split(",")] if mode == "large" else [mode])]
        for mode in modes:
            if mode.startswith("large"):
                plan, budget = BatchPlan.large(int(mode[5:])), args.trials
            elif mode == "thesis":
                plan = BatchPlan.thesis()
                full_rounds = (args.trials - args.startup) // plan.batch_size
                k = min(args.thesis_rounds or full_rounds, full_rounds)
                budget = args.startup + k * plan.batch_size
            else:
                raise SystemExit(f"unknown mode {mode!r}; allowed: large, thesis")
            print(f"{mode}: {budget} trials, start-up {args.startup} in one batch, then batches of {plan.batch_size}", flush=True)
            wall, rounds = run_mode(args.policy, args.task, budget, plan, args.startup, Path(tmp) / f"{mode}.db",
                                    args.storage, args.backend)
            per_round = [b[1] - a[1] for a, b in zip(rounds[1:], rounds[2:])]  # TPE rounds, after start-up
            first = rounds[1][1] if len(rounds) > 1 else wall  # open + compile + start-up batch
            for (n, t), dt in zip(rounds[2:], per_round):
                print(f"  {n:5d} trials at {t:7.1f} s (round {dt:5.2f} s)", flush=True)
            if mode == "thesis" and budget < args.trials and per_round:
                total = first + sum(per_round) / len(per_round) * full_rounds
                summary.append((mode, budget, wall, f"extrapolated to {args.trials}: {total:.0f} s"))
            else:
                summary.append((mode, budget, wall, f"{budget / wall:.1f} trials/s"))
            print(f"  start-up batch (incl. compile) {first:.1f} s; TPE rounds mean "
                  f"{(sum(per_round) / max(len(per_round), 1)):.2f} s", flush=True)
    print("\nmode       trials   wall_s   note")
    for mode, n, wall, note in summary:
        print(f"{mode:9s}  {n:6d}  {wall:7.1f}   {note}")


if __name__ == "__main__":
    main()
