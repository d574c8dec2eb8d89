"""The select stage's work: one task's selection, in this process or each task in its own process.

`select_task` runs one task's TPE selection into WORK/<task>.db (resumable: finished trials are
kept) and, once the budget is met, writes WORK/<task>.json.

`select_in_processes` runs `select_task` for every task at once, one Python process per task
(`python -m codesign.study.select_worker ROOT WORK TASK --time-limit S --parent-pid P`). On a GPU a
round of the thesis scheme (20 designs) is latency-bound, not throughput-bound (docs/benchmarks.md:
on a GPU 20 designs step in 3.7 ms, 450 in 4.8 ms), so the tasks' rounds overlap instead of
queueing (on 2 CPU cores two tasks went at 0.83 and 0.82 of their solo speed, docs/study.md). Each task keeps its own storage, seed and compiled episode, so the outputs are those of
the sequential stage (tests/study/test_study_pipeline.py). The processes allocate GPU memory as they
need it (XLA_PYTHON_CLIENT_PREALLOCATE=false unless the user set how JAX allocates), send their
progress lines to the study process, die with it, and stop at the study's time limit.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from codesign.study import state

EXIT_DONE, EXIT_FAILED, EXIT_USAGE, EXIT_STOPPED = 0, 1, 2, 3
STOPPED_PREFIX = "stopped: "  # a worker's last line when it stopped at the time limit


class TimeLimitReached(Exception):
    """Raised inside a stage that stopped at the study's time limit with its work kept for resume."""


def finite_or_none(x: Any) -> Any:
    """A finite number as float, else None (JSON has no inf or NaN)."""
    return float(x) if isinstance(x, (int, float)) and math.isfinite(x) else None


def trial_design(trial, design_space) -> list[float] | None:
    """The design vector (over `design_space`) a trial evaluated: the one its "eval" record holds (a told
    trial), else its params snapped onto the space (a trial that failed before it was told); None for a
    trial without a full set of params."""
    from codesign.selection.space import snapped_vector

    told = (trial.user_attrs.get("eval") or {}).get("design")
    if told is not None:
        return [float(v) for v in told]
    if set(design_space.names) <= set(trial.params):
        return [float(v) for v in snapped_vector(trial.params, design_space)]
    return None


def trial_records(trials, design_space) -> list[dict[str, Any]]:
    """TASK.json's per-trial rows: number, state, value, params, design (`trial_design`), failed, cot."""
    return [{"number": t.number, "state": t.state.name, "value": finite_or_none(t.value),
             "params": {k: float(v) for k, v in t.params.items()},
             "design": trial_design(t, design_space), "failed": t.user_attrs.get("failed") or False,
             "cot": (t.user_attrs.get("eval") or {}).get("cot")}
            for t in trials]


def select_task(ctx, task, work: Path, *, seed: int | None = None, name: str | None = None) -> dict[str, Any]:
    """One task's selection into `work`; its summary (also written to WORK/<name>.json).

    `seed` (default: the study's) moves the sampler, the start-up designs, the noise, the pushes and
    a random-command task's commands; `name` (default: the task's) names the storage, the Optuna
    study and the summary (the consistency runs: `task1_seed1`, ...).
    Raises TimeLimitReached when the study's time limit stopped it short of the budget."""
    import optuna

    from codesign.selection import BatchPlan, SamplerConfig, open_storage, select, workers

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    spec = ctx.spec
    seed = spec.seed if seed is None else int(seed)
    name = task.name if name is None else name
    db = (work / f"{name}.db").resolve()
    handle = open_storage(f"sqlite:///{db}", stale_callback=workers.retry_callback(1))

    def progress(p) -> None:
        best = f"{p.best_value:.2f} J/m (#{p.best_trial})" if p.best_trial is not None else "—"
        ctx.say(f"  select {name}: {p.n_complete}/{p.budget} trials, best CoT {best}")
        ctx.hook("select", task=task.name, n_complete=p.n_complete)

    try:
        result = select(ctx.evaluator(task), task, budget=spec.trials, storage=handle,
                        study_name=name, seed=seed,
                        plan=BatchPlan(batch_size=spec.batch, startup_batch=spec.batch),
                        sampler=SamplerConfig(n_startup_trials=spec.startup_trials),
                        policy=ctx.policy_tag(), progress=progress, stop_after_s=ctx.time_left(),
                        design_space=ctx.design_space())
        study = optuna.load_study(study_name=name, storage=handle.storage)
        trials = trial_records(study.trials, ctx.design_space())
    finally:
        _close_sqlite(handle, db)
    if result.n_complete < spec.trials:
        raise TimeLimitReached(f"{name}: {result.n_complete}/{spec.trials} trials kept")
    summary = {
        "task": task.name, "task_digest": task.digest(), "seed": seed, "storage": f"{name}.db",
        "study_name": name, "n_complete": result.n_complete, "best_trial": result.best_trial,
        "best_value": result.best_value, "best_design": result.best_design.space_vector().tolist(),
        "design_space": result.best_design.space.record(),
        "best_params": result.best_params, "best_is_penalty": result.best_is_penalty,
        "n_failed_designs": result.n_failed_designs, "penalty": task.penalty, "trials": trials,
    }
    state.write_json(work / f"{name}.json", summary)
    return summary


def _close_sqlite(handle, db: Path) -> None:
    """Close the storage's connections and fold SQLite's write-ahead log into the database file, so
    DIR/select/<task>.db is one self-contained file (copyable, openable read-only)."""
    import logging
    import sqlite3

    engine = getattr(handle.storage, "engine", None)
    if engine is not None:
        engine.dispose()
    try:
        con = sqlite3.connect(db)
        try:
            con.execute("PRAGMA wal_checkpoint(TRUNCATE)")
            con.execute("PRAGMA journal_mode=DELETE")
        finally:
            con.close()
    except sqlite3.Error as exc:  # another process still has it open: it stays in WAL mode
        logging.getLogger(__name__).warning("%s: could not leave WAL mode (%s)", db, exc)


# ----- one process per task ------------------------------------------------------------------


def worker_env(n_workers: int, environ: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a task's process: JAX allocates GPU memory on demand (n processes share
    one card) unless the user chose how it allocates."""
    env = dict(os.environ if environ is None else environ)
    if n_workers > 1 and not any(k in env for k in ("XLA_PYTHON_CLIENT_PREALLOCATE",
                                                    "XLA_PYTHON_CLIENT_MEM_FRACTION",
                                                    "XLA_PYTHON_CLIENT_ALLOCATOR")):
        env["XLA_PYTHON_CLIENT_PREALLOCATE"] = "false"
    return env


def _forward(proc: subprocess.Popen, say, lock: threading.Lock, tail: list[str]) -> None:
    for line in proc.stdout:
        line = line.rstrip("\n")
        tail.append(line)
        del tail[:-20]
        with lock:
            say(line)


def select_in_processes(ctx, work: Path) -> dict[str, dict[str, Any]]:
    """Every task's `select_task` in its own process at once; {task: summary}.

    Raises TimeLimitReached when any stopped at the time limit (the others' work is kept too) and
    RuntimeError naming the task and its last lines as soon as one fails (the others are stopped,
    their finished rounds kept)."""
    left = ctx.time_left()
    n = len(ctx.tasks)
    lock = threading.Lock()
    procs: dict[str, tuple[subprocess.Popen, threading.Thread, list[str]]] = {}
    ctx.say(f"  select: {n} tasks in {n} processes side by side")
    try:
        for task in ctx.tasks:
            cmd = [sys.executable, "-m", "codesign.study.select_worker", str(ctx.root), str(work), task.name,
                   "--parent-pid", str(os.getpid())]
            if left is not None:
                cmd += ["--time-limit", repr(max(left, 1e-3))]
            proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                    env=worker_env(n))
            tail: list[str] = []
            thread = threading.Thread(target=_forward, args=(proc, ctx.say, lock, tail), daemon=True)
            thread.start()
            procs[task.name] = (proc, thread, tail)
        codes: dict[str, int] = {}
        while len(codes) < n and not any(c not in (EXIT_DONE, EXIT_STOPPED) for c in codes.values()):
            for name, (proc, thread, _) in procs.items():  # poll: a failing task stops the rest at once
                if name not in codes and proc.poll() is not None:
                    thread.join()
                    codes[name] = proc.returncode
            time.sleep(0.2)
    finally:
        for proc, _, _ in procs.values():
            if proc.poll() is None:  # interrupted or failed to start the rest: stop the others
                proc.send_signal(signal.SIGINT)
        for proc, _, _ in procs.values():
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    failed = {k: c for k, c in codes.items() if c not in (EXIT_DONE, EXIT_STOPPED)}
    if failed:
        name, code = next(iter(failed.items()))
        last = "\n".join(procs[name][2][-8:])
        raise RuntimeError(f"the selection of {name} failed (exit {code}); its last lines:\n{last}")
    stopped = [(procs[k][2] or [f"{k}: stopped"])[-1].removeprefix(STOPPED_PREFIX)
               for k, c in codes.items() if c == EXIT_STOPPED]
    if stopped:
        raise TimeLimitReached("; ".join(stopped))
    return {t.name: json.loads((work / f"{t.name}.json").read_text()) for t in ctx.tasks}
