"""How training and design selection scale over the GPUs of one host (issue: scaling run).

Training: the `paper` preset on N devices with the same envs per device (8192 × N envs, batch size
256 × N, so each device runs the one-GPU layout), data-parallel through JAX (`num_devices = N`,
`shard_map` + `pmean`); `--iterations` training iterations per N; steady env steps/s is the median
iteration after the first two; efficiency = sps(N) / (N × sps(1)); the 150M-step wall time is
compile + 150M / steady.

Selection: N `dogger select` worker processes, one per device (CUDA_VISIBLE_DEVICES=i; on the CPU
they simply share the cores), on one Optuna journal storage, `--trials` trials for the task; wall
time, trials/s and speed-up against one worker, and a check that the study holds exactly `--trials`
COMPLETE trials, each trial number once.

Run on a multi-GPU host:   python bench/scaling.py --policy RUN_DIR [--gpus 1,2,4,8]
CPU check (2 host devices): XLA_FLAGS=--xla_force_host_platform_device_count=2 \\
    python bench/scaling.py --gpus 1,2 --preset smoke --envs-per-device 16 --iterations 4 \\
    --policy analytic:bowl --task task1 --trials 40 --batch 10 --startup 10
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TOTAL_STEPS = 150_000_000


def train_rate(preset: str, n: int, envs_per_device: int, iterations: int) -> dict[str, float]:
    """Steady env steps/s and compile time of `iterations` training iterations on `n` devices."""
    with contextlib.redirect_stdout(io.StringIO()):
        from codesign.env.quadruped import QuadrupedEnv
        from codesign.ppo.trainer import train
        from codesign.training import resolve
    base, env_cfg, _ = resolve(preset)
    envs = envs_per_device * n
    if (base.batch_size * envs) % base.num_envs:
        raise SystemExit(f"--envs-per-device {envs_per_device} does not scale the {preset} preset's batch evenly")
    cfg = base.replace(num_envs=envs, batch_size=base.batch_size * envs // base.num_envs, num_devices=n, eval_every=0,
                       progress_bar=False, tensorboard=False, checkpoint_every=0)
    cfg = cfg.replace(num_timesteps=iterations * cfg.steps_per_iteration)
    tic = time.perf_counter()
    result = train(QuadrupedEnv(env_cfg, seed=cfg.seed), cfg, out_dir=None)
    total = time.perf_counter() - tic
    rates = [h["perf/steps_per_s"] for h in result.history[2:]] or [h["perf/steps_per_s"] for h in result.history]
    steady = statistics.median(rates)
    run_s = sum(h["perf/iteration_s"] for h in result.history)
    return {"envs": cfg.num_envs, "sps": steady, "compile_s": total - run_s, "wall_150m_s": total - run_s + TOTAL_STEPS / steady}


def select_run(n: int, policy: str, task: str, trials: int, batch: int, startup: int, folder: Path) -> dict[str, float]:
    """`n` selection workers on one journal storage; wall time and the study's trial accounting."""
    import optuna

    log = folder / f"workers{n}.log"
    storage, name = f"journal:///{log}", f"scaling-{n}"
    cmd = [sys.executable, "-m", "codesign", "select", "--policy", policy, "--task", task, "--trials", str(trials),
           "--batch", str(batch), "--startup-trials", str(startup), "--storage", storage, "--study-name", name, "-q"]
    env = dict(os.environ, PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    tic = time.perf_counter()
    procs = [subprocess.Popen(cmd, env=dict(env, CUDA_VISIBLE_DEVICES=str(i)), stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True) for i in range(n)]
    errors = [p.communicate()[1] for p in procs]
    wall = time.perf_counter() - tic
    bad = [e[-500:] for p, e in zip(procs, errors) if p.returncode]
    if bad:
        raise RuntimeError(f"{len(bad)} worker(s) failed: {bad[0]}")
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    study = optuna.load_study(study_name=name, storage=JournalStorage(JournalFileBackend(str(log))))
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    numbers = [t.number for t in study.trials]
    failed = [t for t in study.trials if t.state == optuna.trial.TrialState.FAIL]
    dropped = sum(t.user_attrs.get("over_budget") == "true" for t in failed)  # asked past the budget, never run
    return {"wall_s": wall, "trials_per_s": len(complete) / wall, "complete": len(complete),
            "duplicates": len(numbers) - len(set(numbers)), "dropped": dropped, "failed": len(failed) - dropped}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gpus", default="1,2,4,8", help="device counts to measure (those the host has)")
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--envs-per-device", type=int, default=8192)
    parser.add_argument("--iterations", type=int, default=12)
    parser.add_argument("--policy", required=True, help="a trained run folder (or analytic:NAME for a dry run)")
    parser.add_argument("--task", default="task2")
    parser.add_argument("--trials", type=int, default=1000)
    parser.add_argument("--batch", type=int, default=100)
    parser.add_argument("--startup", type=int, default=100)
    parser.add_argument("--parts", default="train,select")
    args = parser.parse_args()
    import jax

    have = len(jax.local_devices())
    counts = [n for n in map(int, args.gpus.split(",")) if n <= have]
    print(f"{have} {jax.local_devices()[0].platform} device(s); measuring N = {counts}", flush=True)
    train_rows, select_rows = {}, {}
    if "train" in args.parts:
        for n in counts:
            train_rows[n] = r = train_rate(args.preset, n, args.envs_per_device, args.iterations)
            print(f"train N={n}: {r['envs']} envs, {r['sps']:,.0f} env steps/s, compile {r['compile_s']:.0f} s", flush=True)
    if "select" in args.parts:
        with tempfile.TemporaryDirectory() as tmp:
            for n in counts:
                select_rows[n] = r = select_run(n, args.policy, args.task, args.trials, args.batch, args.startup, Path(tmp))
                print(f"select N={n}: {r['wall_s']:.1f} s, {r['complete']} complete, {r['duplicates']} duplicate "
                      f"numbers, {r['dropped']} asked past the budget and dropped unevaluated, {r['failed']} "
                      "other failures", flush=True)
    print("\n  N | train env steps/s | efficiency | 150M wall s | select wall s | trials/s | speed-up | complete")
    for n in counts:
        t, s = train_rows.get(n), select_rows.get(n)
        eff = t["sps"] / (n * train_rows[counts[0]]["sps"] / counts[0]) if t and counts[0] in train_rows else float("nan")
        speed = select_rows[counts[0]]["wall_s"] / s["wall_s"] if s and counts[0] in select_rows else float("nan")
        tc = f"{t['sps']:17,.0f} | {eff:10.0%} | {t['wall_150m_s']:11.0f}" if t else f"{'-':>17} | {'-':>10} | {'-':>11}"
        sc = f"{s['wall_s']:13.1f} | {s['trials_per_s']:8.1f} | {speed:8.2f} | {s['complete']}" if s else "-"
        print(f"{n:3d} | {tc} | {sc}")


if __name__ == "__main__":
    main()
