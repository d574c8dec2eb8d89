"""Workers sharing one study: who owns a RUNNING trial, whether it is alive, and the budget.

Every trial a worker asks carries the worker's identity (`worker` user attribute: host, boot id,
pid and the process start time). A RUNNING trial is stale when
  * its worker ran on this machine (same host and boot id) and that process is gone (or is a
    zombie, or its pid now belongs to a younger process): checked at once, on every storage;
  * its RDB heartbeat is older than the grace period: Optuna's `fail_stale_trials`, for workers on
    other machines (PostgreSQL);
  * it has no worker attribute and started more than `orphan_after_s` ago (its worker died between
    creating the trial and tagging it);
  * its worker ran on another machine and the storage is a SQLite file without heartbeats, which
    one machine uses at a time: the file was copied here mid-round (a study moved from a laptop to
    a GPU machine and back), so that worker will never finish the trial.
Stale trials are failed (state FAIL, user attribute `stale`) and their parameters enqueued once
more (`retry_of`), so a killed worker loses no completed trial and its unfinished designs are asked
again. A trial is COMPLETE once, by the tell of its own worker, so none is counted twice.

Budget: the budget counts COMPLETE trials. Before a batch a worker asks only the budget left after
COMPLETE, RUNNING and WAITING trials; two workers may still read the same count at the same time,
so after asking (and again before telling) each trial checks its rank among the COMPLETE, RUNNING
and WAITING trials in trial-number order, and a trial ranked past the budget is failed unevaluated
(`over_budget`). Numbers are assigned in creation order and a finished trial never comes back to
life, so the ranks of the first `budget` trials can only fall: the budget is never overshot.
"""

from __future__ import annotations

import dataclasses
import datetime
import logging
import os
import socket
import warnings
from collections.abc import Iterable
from pathlib import Path

import optuna
from optuna.trial import FrozenTrial, TrialState

log = logging.getLogger(__name__)

COUNTED_STATES = (TrialState.COMPLETE, TrialState.RUNNING, TrialState.WAITING)
DEFAULT_ORPHAN_AFTER_S = 600.0


def _read(path: str) -> str:
    try:
        return Path(path).read_text().strip()
    except OSError:
        return ""


def _proc_stat(pid: int) -> tuple[str, str] | None:
    """(state letter, start time in clock ticks) of a Linux process, or None if it does not exist."""
    text = _read(f"/proc/{pid}/stat")
    if not text:
        return None
    fields = text[text.rfind(")") + 2 :].split()  # skip "pid (comm) "; comm may hold spaces
    return fields[0], fields[19]


@dataclasses.dataclass(frozen=True)
class WorkerIdentity:
    """Who runs a trial: enough to tell, on the same machine, whether that process still lives."""

    host: str
    boot_id: str
    pid: int
    start: str

    @classmethod
    def current(cls) -> WorkerIdentity:
        pid = os.getpid()
        stat = _proc_stat(pid)
        return cls(
            socket.gethostname(), _read("/proc/sys/kernel/random/boot_id"), pid, stat[1] if stat else ""
        )

    @property
    def id(self) -> str:
        return f"{self.host}:{self.pid}:{self.start}"

    def as_attr(self) -> dict[str, object]:
        return dataclasses.asdict(self)

    @classmethod
    def from_attr(cls, value: object) -> WorkerIdentity | None:
        if not isinstance(value, dict):
            return None
        try:
            return cls(str(value["host"]), str(value["boot_id"]), int(value["pid"]), str(value["start"]))
        except (KeyError, TypeError, ValueError):
            return None

    def same_machine(self, other: WorkerIdentity) -> bool:
        return self.host == other.host and self.boot_id == other.boot_id

    def is_alive(self) -> bool:
        """Whether this process still runs (call only for an identity of this machine)."""
        stat = _proc_stat(self.pid)
        if stat is None:
            if Path("/proc").is_dir():
                return False
            try:  # no procfs: signal 0 probes existence
                os.kill(self.pid, 0)
            except ProcessLookupError:
                return False
            except PermissionError:
                return True
            return True
        state, start = stat
        return state not in ("Z", "X") and (not self.start or start == self.start)


def stale_reason(trial: FrozenTrial, me: WorkerIdentity, orphan_after_s: float,
                 one_machine: bool = False) -> str:
    """Why a RUNNING trial is stale, or "" when it may still be running. `one_machine`: the storage
    is used by one machine at a time (`StorageHandle.one_machine`), so another machine's worker is
    not running it here."""
    owner = WorkerIdentity.from_attr(trial.user_attrs.get("worker"))
    if owner is None:
        started = trial.datetime_start
        if started is None:
            return ""
        age = (datetime.datetime.now() - started).total_seconds()
        return "orphan" if age > orphan_after_s else ""
    if owner.same_machine(me) and owner != me and not owner.is_alive():
        return f"dead_worker {owner.id}"
    if one_machine and not owner.same_machine(me):
        return f"copied_from {owner.id}"
    return ""


def enqueue_retry(study: optuna.Study, trial: FrozenTrial, max_retries: int) -> bool:
    """Enqueue the parameters of a failed trial again, unless it already was retried max times."""
    attempt = int(trial.user_attrs.get("attempt", 0)) + 1
    if attempt > max_retries or not trial.params:
        return False
    study.enqueue_trial(
        dict(trial.params),
        user_attrs={"retry_of": trial.number, "attempt": attempt},
        skip_if_exists=False,
    )
    return True


def fail_trial(study: optuna.Study, trial: FrozenTrial, key: str, reason: str) -> bool:
    """Mark a RUNNING trial FAIL with `key` = reason; False if another worker finished it first."""
    try:
        study._storage.set_trial_user_attr(trial._trial_id, key, reason)
        return study._storage.set_trial_state_values(trial._trial_id, TrialState.FAIL)
    except optuna.exceptions.UpdateFinishedTrialError:
        return False


def reclaim_stale(
    study: optuna.Study,
    me: WorkerIdentity,
    *,
    max_retries: int = 1,
    orphan_after_s: float = DEFAULT_ORPHAN_AFTER_S,
    heartbeat: bool = False,
    one_machine: bool = False,
) -> list[int]:
    """Fail the stale RUNNING trials of a study and re-enqueue them; returns their numbers.
    `one_machine`: see `stale_reason` (a study file copied from another machine mid-round)."""
    if heartbeat:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            optuna.storages.fail_stale_trials(study)  # its callback enqueues the retries
    failed = []
    by_reason: dict[str, list[tuple[int, bool]]] = {}
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        reason = stale_reason(trial, me, orphan_after_s, one_machine)
        if reason and fail_trial(study, trial, "stale", reason):
            failed.append(trial.number)
            by_reason.setdefault(reason, []).append((trial.number, enqueue_retry(study, trial, max_retries)))
    for reason, trials in by_reason.items():  # one line per dead worker, not per trial
        numbers = ", ".join(str(n) for n, _ in trials)
        retried = sum(r for _, r in trials)
        log.warning("%d stale trial%s (%s) failed, %d re-enqueued: %s", len(trials),
                    "s" if len(trials) > 1 else "", reason, retried, numbers)
    return failed


def fail_worker_trials(study: optuna.Study, worker_id: str, *, max_retries: int = 1) -> list[int]:
    """Fail (and re-enqueue) every RUNNING trial of one worker, by its `WorkerIdentity.id`.

    For a worker known to be dead on another machine of a storage without heartbeats.
    """
    failed = []
    for trial in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        owner = WorkerIdentity.from_attr(trial.user_attrs.get("worker"))
        if (
            owner is not None
            and owner.id == worker_id
            and fail_trial(study, trial, "stale", f"reclaimed {worker_id}")
        ):
            failed.append(trial.number)
            enqueue_retry(study, trial, max_retries)
    return failed


def retry_callback(max_retries: int):
    """A heartbeat-stale callback for RDBStorage that re-enqueues the stale trial."""

    def callback(study: optuna.Study, trial: FrozenTrial) -> None:
        retried = enqueue_retry(study, trial, max_retries)
        log.warning(
            "trial %d had a stale heartbeat: failed%s", trial.number, ", re-enqueued" if retried else ""
        )

    return callback


@dataclasses.dataclass(frozen=True)
class Counts:
    complete: int
    running: int
    waiting: int

    @property
    def claimed(self) -> int:
        return self.complete + self.running + self.waiting


def counts(study: optuna.Study) -> Counts:
    trials = study.get_trials(deepcopy=False, states=COUNTED_STATES)
    by = {s: 0 for s in COUNTED_STATES}
    for t in trials:
        by[t.state] += 1
    return Counts(by[TrialState.COMPLETE], by[TrialState.RUNNING], by[TrialState.WAITING])


def over_budget(
    study: optuna.Study, trial_ids: Iterable[int], budget: int
) -> tuple[dict[int, int], set[int]]:
    """For some trials of the study: their numbers, and the ids ranked past `budget`.

    Ranks are positions among the COMPLETE, RUNNING and WAITING trials in trial-number order (see
    the module docstring). A trial no longer in those states (failed by another worker) counts as
    past the budget.

    Returns:
      (trial id -> number for the given ids found, ids past the budget).
    """
    wanted = set(trial_ids)
    trials = study.get_trials(deepcopy=False)
    numbers = {t._trial_id: t.number for t in trials if t._trial_id in wanted}
    ranked = sorted(t.number for t in trials if t.state in COUNTED_STATES)
    allowed = set(ranked[:budget])
    states = {t._trial_id: t.state for t in trials if t._trial_id in wanted}
    over = {i for i in wanted if numbers.get(i) not in allowed or states.get(i) not in COUNTED_STATES}
    return numbers, over
