"""One task's selection of a study, in its own process: what `selecting.select_in_processes` starts.

    python -m codesign.study.select_worker ROOT WORK TASK [--time-limit S] [--parent-pid P]
                                          [--cpu-devices N]

ROOT is the study folder (its `dogger study` process holds the folder's lock), WORK the select
stage's partial folder. Exit 0: the task's budget is met and WORK/<task>.json written; 3: stopped
at the time limit (the last line says how far), its rounds kept; 2: TASK is not one of the study's.
A separate module from `selecting`, which the study package imports, so `python -m` runs one copy.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from codesign.cli.cpu_devices import cores, split_cpu
from codesign.study import state
from codesign.study.selecting import EXIT_DONE, EXIT_STOPPED, EXIT_USAGE, STOPPED_PREFIX, TimeLimitReached
from codesign.study.selecting import select_task


def _die_with(parent_pid: int) -> bool:
    """Linux: this worker gets SIGTERM when the study process dies, even by SIGKILL. False when the
    study process is already gone. (Set in the worker, not between fork and exec: JAX's threads
    make anything but exec unsafe there.)"""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the worker outlives a killed study
        pass
    return os.getppid() == parent_pid


def main(argv: list[str] | None = None) -> int:
    """`python -m codesign.study.select_worker ROOT WORK TASK [--time-limit S] [--parent-pid P]`: one
    task's selection for the study in ROOT (whose process holds the folder's lock), in the partial
    folder WORK."""
    parser = argparse.ArgumentParser(prog="python -m codesign.study.select_worker",
                                     description=main.__doc__)
    parser.add_argument("root", type=Path)
    parser.add_argument("work", type=Path)
    parser.add_argument("task")
    parser.add_argument("--time-limit", type=float, default=None)
    parser.add_argument("--parent-pid", type=int, default=None, help="exit when this process dies")
    parser.add_argument("--cpu-devices", type=int, default=None,
                        help="CPU devices the episodes are split over on a machine without a GPU "
                             "(default: one per core; codesign.cli.cpu_devices)")
    args = parser.parse_args(argv)
    split_cpu(cores() if args.cpu_devices is None else args.cpu_devices)  # before jax starts
    if args.parent_pid is not None and not _die_with(args.parent_pid):
        return EXIT_STOPPED

    from codesign.cli._common import quiet_mjx_import
    from codesign.cli.compile_cache import configure
    from codesign.study.runner import Context
    from codesign.study.spec import load_study

    configure()
    quiet_mjx_import()
    spec = load_study(args.root / state.SPEC_FILE)
    deadline = None if args.time_limit is None else time.monotonic() + args.time_limit
    folder = state.StudyFolder(args.root.resolve(), spec)  # its lock is the study process's
    ctx = Context(spec, folder, lambda line: print(line, flush=True), None, deadline)
    task = next((t for t in ctx.tasks if t.name == args.task), None)
    if task is None:
        print(f"{args.task!r} is not a task of the study in {args.root}", flush=True)
        return EXIT_USAGE
    try:
        select_task(ctx, task, args.work)
    except TimeLimitReached as stop:
        print(f"{STOPPED_PREFIX}{stop}", flush=True)
        return EXIT_STOPPED
    except KeyboardInterrupt:
        return 130
    return EXIT_DONE


if __name__ == "__main__":
    sys.exit(main())
