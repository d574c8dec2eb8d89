"""Wall time of one design-selection episode (the MJX evaluator's, policy in the loop) per batch size.

A selection round on a GPU is one episode of B designs, and at B = 20 to 1000 it is latency-bound:
this prints ms per control step for each B, so the cost of a 6000-step task-1 round follows.
With `--anchor PATH` the anchor's `mjx_latency.py` (its bench robot, a policy-sized MLP) runs after
ours in a subprocess at the same B and steps: the same card, one command. Each variant runs in its
own subprocess, back to back: `--flags A;B;...` XLA_FLAGS variants (`default` = none; XLA reads
them when jax loads) and `--step unrolled,loop,flat,flat_ls` the env's physics step (see
bench/step_variants.py: as shipped, mjx.step's solver loop, substeps unrolled, line search unrolled
too). The variants should agree in CoT to float noise.

Run: python bench/episode_latency.py RUN_DIR [--task task1] [--batches 20,450] [--steps 1500]
                                     [--anchor .anchors/mjx_latency.py] [--flags 'default;--xla_...']
                                     [--step unrolled,loop] [--backend jax,warp]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import subprocess
import sys
import time
from pathlib import Path


def time_ours(policy: str, task_name: str, batches: list[int], steps: int, step_fn: str,
              backend: str = "jax") -> None:
    import jax
    import numpy as np
    import step_variants
    from codesign.selection.mjx_evaluator import MjxEvaluator

    step_variants.apply(step_fn)
    from codesign.task import load_task
    from codesign.selection.space import WHEEL_INDEX
    from geometry.design import BOX_HIGH, BOX_LOW, snap_wheel_diameter

    task = load_task(task_name)
    task_steps = task.episode_steps
    evaluator = MjxEvaluator(policy, dataclasses.replace(task, episode_steps=min(steps, task_steps)), pad=False,
                             backend=backend)
    rng = np.random.default_rng(0)
    print("jax", jax.__version__, jax.devices()[0], "backend", backend, "step", step_fn, "XLA_FLAGS", repr(os.environ.get("XLA_FLAGS", "")),
          flush=True)
    for b in batches:
        designs = rng.uniform(BOX_LOW, BOX_HIGH, size=(b, len(BOX_LOW)))
        designs[:, WHEEL_INDEX] = [snap_wheel_diameter(w) for w in designs[:, WHEEL_INDEX]]
        tic = time.perf_counter()
        evaluator(designs, seed=0)
        first = time.perf_counter() - tic
        tic = time.perf_counter()
        results = evaluator(designs, seed=0)
        wall = time.perf_counter() - tic
        cot = np.array([r.cot for r in results])
        print(f"ours B={b:5d} steps={steps} episode_s={wall:7.2f} first_call_s={first:7.2f} "
              f"ms_per_ctrl_step={1000 * wall / steps:6.3f} task_round_s={wall * task_steps / steps:7.1f} "
              f"mean_cot={np.nanmean(cot):.4f} fell={sum(r.fell for r in results)}", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("policy")
    parser.add_argument("--task", default="task1")
    parser.add_argument("--batches", default="20,450")
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--anchor", default=None)
    parser.add_argument("--flags", default="default", help="';'-separated XLA_FLAGS variants, 'default' for none")
    parser.add_argument("--step", default="unrolled", help="the env's physics step: a comma list of "
                        "unrolled (as shipped), loop, flat, flat_ls (bench/step_variants.py)")
    parser.add_argument("--backend", default="jax", help="physics: a comma list of jax (MJX) and warp (MuJoCo "
                        "Warp, NVIDIA GPU); each runs in its own subprocess, in that order")
    parser.add_argument("--in-process", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.in_process:
        time_ours(args.policy, args.task, [int(b) for b in args.batches.split(",")], args.steps, args.step,
                  args.backend)
        return
    from codesign.env.backend import BackendError, require

    backends = args.backend.split(",")
    try:
        for b in backends:
            require(b)
    except BackendError as exc:
        raise SystemExit(f"error: {exc}")
    for variant, step_fn, backend in ((v, s, b) for v in args.flags.split(";") for s in args.step.split(",")
                                      for b in backends):
        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        if variant.strip() != "default":
            env["XLA_FLAGS"] = variant.strip()
        cmd = [sys.executable, __file__, args.policy, "--task", args.task, "--batches", args.batches,
               "--steps", str(args.steps), "--step", step_fn, "--backend", backend, "--in-process"]
        subprocess.run(cmd, env=env, check=False)
    if args.anchor:
        env = {**os.environ, "BATCHES": args.batches, "STEPS": str(args.steps)}
        subprocess.run([sys.executable, str(Path(args.anchor))], env=env, check=False)


if __name__ == "__main__":
    main()
