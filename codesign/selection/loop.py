"""The design-selection loop: batch ask/tell TPE over a storage, resumable, shareable by workers.

    result = select(evaluator, load_task("task1"), budget=1000, storage="sqlite:///runs/t1.db")

Each round: fail the stale trials of dead workers (re-enqueued once), count what the study holds,
ask a batch (`BatchPlan`), drop trials ranked past the budget, evaluate the batch in one call
under the study's seed, tell the values (failed designs get the task's penalty), report progress.
A rerun with a larger budget continues the study; the budget counts COMPLETE trials.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import re
import time
import warnings
import zlib
from collections.abc import Callable

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

from codesign.selection import asking, space, workers
from codesign.selection.errors import SelectionError, StudyMismatchError
from codesign.selection.evaluator import (INFEASIBLE, BatchEvaluator, EvalResult, check_results, infeasible_result,
                                         objective_value)
from codesign.selection.sampler import SamplerConfig, TrialSeededTPE
from codesign.selection.storage import StorageHandle, open_storage
from codesign.task import Task
from geometry.design import Design
from geometry.space import DesignSpace, load_space

log = logging.getLogger(__name__)


def _positive_int(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise SelectionError(f"{name} = {value!r} is out of range; allowed: an integer >= 1")
    return value


@dataclasses.dataclass(frozen=True)
class BatchPlan:
    """How many designs to ask per round.

    Attributes:
      batch_size: designs per round once the start-up trials are asked (thesis: 20).
      startup_batch: designs per round during start-up; None asks all start-up trials in one
        round (the thesis's warm-up: 100 random designs in parallel).
    """

    batch_size: int = 20
    startup_batch: int | None = None

    def __post_init__(self) -> None:
        _positive_int("batch_size", self.batch_size)
        if self.startup_batch is not None:
            _positive_int("startup_batch", self.startup_batch)

    @classmethod
    def thesis(cls) -> BatchPlan:
        """100 start-up designs at once, then batches of 20 (Sec. III-D2, Tab. IX)."""
        return cls(batch_size=20)

    @classmethod
    def large(cls, batch_size: int = 100) -> BatchPlan:
        """For the GPU: one episode of 1000 designs costs only 1.4x one of 20 (FINDINGS.md)."""
        return cls(batch_size=batch_size)

    def largest_round(self, budget: int, n_startup: int) -> int:
        """The most designs one round of a fresh study with this budget asks."""
        startup = min(n_startup, budget) if self.startup_batch is None else min(self.startup_batch, n_startup, budget)
        return max(startup, min(self.batch_size, max(budget - n_startup, 0)), 1)

    def next_size(self, claimed: int, budget: int, n_startup: int) -> int:
        """Designs to ask now, given the trials `claimed` (complete + running) of the budget."""
        left = budget - claimed
        if left <= 0:
            return 0
        if claimed < n_startup:
            startup_left = n_startup - claimed
            size = startup_left if self.startup_batch is None else min(self.startup_batch, startup_left)
        else:
            size = self.batch_size
        return min(size, left)


@dataclasses.dataclass(frozen=True)
class Progress:
    """Reported after every round."""

    n_complete: int
    budget: int
    best_value: float
    best_trial: int | None
    n_failed_designs: int
    elapsed_s: float
    session_trials: int

    @property
    def trials_per_s(self) -> float:
        return self.session_trials / self.elapsed_s if self.elapsed_s > 0 else 0.0


@dataclasses.dataclass(frozen=True)
class SelectionResult:
    """What `select` found.

    Attributes:
      study_name, storage_url: where the study lives (password hidden).
      n_complete: COMPLETE trials in the study (the budget, unless other workers still run).
      best_trial: number of the best trial; best_value: its CoT (J/m).
      best_design: the evaluated (snapped) design; best_params: the raw sampled point.
      best_is_penalty: every complete trial failed, so the "best" is only a penalty.
      n_failed_designs: complete trials scored with the penalty.
      session_trials: trials this call completed; elapsed_s: its wall time.
    """

    study_name: str
    storage_url: str
    n_complete: int
    best_trial: int
    best_value: float
    best_design: Design
    best_params: dict[str, float]
    best_is_penalty: bool
    n_failed_designs: int
    session_trials: int
    elapsed_s: float


OBJECTIVE_NAME = "CoT [J/m]"  # the objective's name in Optuna's dashboard and plots (set_metric_names)
# Per-trial metrics as separate user attributes (sortable and plottable in the dashboard), besides
# the nested "eval" record: attribute name -> EvalResult.as_attrs() key.
METRIC_ATTRS = {"cot": "cot", "cot_mech": "cot_mech", "distance": "distance", "energy": "energy_wh"}
# A design that failed (fell, NaN) is marked infeasible with Optuna's constraint attribute (old list
# format, which Optuna and optuna-dashboard read): the dashboard greys it and leaves it out of the
# best-value line. Its value stays the task's penalty, so TPE ranks it as before: Optuna 5's TPE puts
# infeasible trials in the "above" group, where the penalty put them too
# (tests/codesign/test_selection.py measures that the designs asked are the same).
CONSTRAINTS_ATTR = "constraints"


def trial_attrs(result: EvalResult, reason: str) -> dict[str, object]:
    """The flat user attributes of a told trial: cot, cot_mech, distance, energy (J/m, J/m, m, Wh;
    None when not finite) and fell (1 when the design fell or went NaN, else 0: a number, so the
    dashboard sorts by it). cot and cot_mech are None for a design that fell (its measured values
    stay in the "eval" record): the dashboard's history with y axis `cot` then shows the designs that
    walked, on their own scale."""
    raw = result.as_attrs()
    attrs: dict[str, object] = {name: raw[key] for name, key in METRIC_ATTRS.items()}
    if reason:
        attrs["cot"] = attrs["cot_mech"] = None
    attrs["fell"] = 1 if reason else 0
    return attrs


def _study_attrs(task: Task, seed: int, policy: str, sampler: SamplerConfig,
                 design_space: DesignSpace) -> dict[str, object]:
    return {
        "task": task.name,
        "task_digest": task.digest(),
        "seed": seed,
        "policy": policy,
        "penalty": task.penalty,
        "sampler": sampler.as_attrs(),
        "design_space": design_space.record(),
    }


def _open_study(
    handle: StorageHandle, name: str, seed: int, sampler: SamplerConfig, attrs: dict[str, object]
) -> optuna.Study:
    study = optuna.create_study(
        storage=handle.storage,
        study_name=name,
        direction="minimize",
        sampler=TrialSeededTPE(sampler, seed),
        load_if_exists=True,
    )
    if study.directions != [optuna.study.StudyDirection.MINIMIZE]:
        raise StudyMismatchError(f"study {name!r} in {handle.url} is not a single-objective minimisation")
    if study.metric_names != [OBJECTIVE_NAME]:
        with warnings.catch_warnings():  # experimental since Optuna 3.2, still in 5.1
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            study.set_metric_names([OBJECTIVE_NAME])
    stored = study.user_attrs
    stored_space = stored.get("design_space")
    if stored_space is not None and stored_space.get("sha256") != attrs["design_space"]["sha256"]:
        raise StudyMismatchError(
            f"study {name!r} in {handle.url} was started over design space {stored_space.get('name')} "
            f"(sha256 {str(stored_space.get('sha256'))[:12]}), not {attrs['design_space']['name']} "
            f"(sha256 {attrs['design_space']['sha256'][:12]}); give another --study-name to start a new study"
        )
    for key in ("task", "task_digest", "seed", "policy"):
        if key in stored and stored[key] != attrs[key]:
            raise StudyMismatchError(
                f"study {name!r} in {handle.url} was started with {key} = {stored[key]!r}, "
                f"not {attrs[key]!r}; give another --study-name to start a new study"
            )
    if "sampler" in stored and stored["sampler"] != attrs["sampler"]:
        log.warning(
            "study %r was started with sampler %s; continuing with %s",
            name,
            stored["sampler"],
            attrs["sampler"],
        )
    for key, value in attrs.items():
        if key not in stored:
            study.set_user_attr(key, value)
    return study


def sampler_seed(seed: int, task_name: str) -> int:
    """The seed of TPE's draws in a study of `task_name`: the study's seed mixed with the task's name.

    With the bare seed, the studies of two tasks draw the same random numbers, and two tasks whose
    costs rank designs alike propose, and select, the very same designs (seen in the quick study).
    Designs are still evaluated under the study's own seed, as the comparisons are.
    """
    return int(np.random.SeedSequence([seed, zlib.crc32(task_name.encode())]).generate_state(1)[0] >> 1)


def default_study_name(task: Task, policy: str, seed: int) -> str:
    """`dogger-<task>-<policy>-seed<seed>`, the policy's path separators made underscores."""
    return f"dogger-{task.name}-{re.sub(r'[^A-Za-z0-9_.:-]+', '_', policy).strip('_')}-seed{seed}"


def _ask_batch(
    study: optuna.Study, n: int, me: workers.WorkerIdentity, budget: int, config: SamplerConfig, seed: int,
    design_space: DesignSpace | None = None,
) -> list[asking.Asked]:
    """Ask n designs (retries first), keeping only the trials within the budget."""
    asked: list[asking.Asked] = []
    try:
        asking.pop_waiting(study, n, me, asked, design_space)
        if len(asked) < n:
            asking.ask_fresh(study, n - len(asked), me, config, seed, asked, design_space)
        return _drop_over_budget(study, asked, budget)
    except BaseException as exc:
        _fail(study, asked, "error", f"while asking: {type(exc).__name__}: {exc}"[:500])
        raise


def _fail(study: optuna.Study, asked: list[asking.Asked], key: str, reason: str) -> None:
    storage = study._storage
    for a in asked:
        try:
            storage.set_trial_user_attr(a.trial_id, key, reason)
            storage.set_trial_state_values(a.trial_id, TrialState.FAIL)
        except optuna.exceptions.UpdateFinishedTrialError:
            pass


def _drop_over_budget(study: optuna.Study, asked: list[asking.Asked], budget: int) -> list[asking.Asked]:
    """Fail the trials ranked past the budget; fills in the trials' numbers."""
    numbers, over = workers.over_budget(study, [a.trial_id for a in asked], budget)
    for a in asked:
        a.number = numbers.get(a.trial_id, a.number)
    if over:
        log.info(
            "trials %s are past the budget of %d (another worker asked first): dropped",
            sorted(numbers.get(i, -1) for i in over),
            budget,
        )
        _fail(study, [a for a in asked if a.trial_id in over], "over_budget", "true")
    return [a for a in asked if a.trial_id not in over]


def _tell_batch(
    study: optuna.Study, asked: list[asking.Asked], results: list[EvalResult], penalty: float, budget: int,
    design_space: DesignSpace | None = None,
) -> int:
    """Tell the batch's values (penalty for failed designs); returns the trials completed."""
    kept = {a.trial_id for a in _drop_over_budget(study, asked, budget)}
    storage = study._storage
    told = 0
    for a, result in zip(asked, results, strict=False):
        if a.trial_id not in kept:
            continue
        value, reason = objective_value(result, penalty)
        attrs = {**result.as_attrs(), "design": space.snapped_vector(a.params, design_space).tolist(),
                 "failed": reason}
        try:
            storage.set_trial_user_attr(a.trial_id, "eval", attrs)
            storage.set_trial_user_attr(a.trial_id, "failed", reason or False)
            for key, val in trial_attrs(result, reason).items():
                storage.set_trial_user_attr(a.trial_id, key, val)
            if CONSTRAINTS_ATTR:
                storage.set_trial_system_attr(a.trial_id, CONSTRAINTS_ATTR, [1.0 if reason else 0.0])
            storage.set_trial_state_values(a.trial_id, TrialState.COMPLETE, [value])
            told += 1
        except optuna.exceptions.UpdateFinishedTrialError:
            log.warning(
                "trial %d was failed by another worker before its tell; its result is dropped", a.number
            )
        if not reason and value > penalty:
            log.warning("trial %d: CoT %.1f J/m is above the task penalty %.1f", a.number, value, penalty)
    return told


def _evaluate(evaluator: BatchEvaluator, asked: list[asking.Asked], seed: int,
              design_space: DesignSpace | None = None) -> list[EvalResult]:
    if design_space is None or design_space.is_default:
        designs = np.array([space.snapped_vector(a.params) for a in asked], dtype=np.float64)
        return check_results(evaluator(designs, seed), len(asked))
    # TPE does not know the space's constraints: a design that breaks one is not evaluated and scores
    # the penalty (reason "infeasible"); the evaluators take the five thesis quantities, or the space's
    # vectors where its parameters drive more (`DesignSpace.evaluated_vectors`)
    points = np.array([space.snapped_vector(a.params, design_space) for a in asked], dtype=np.float64)
    ok = design_space.feasible(points.reshape(len(asked), design_space.dimension))
    results: list[EvalResult] = [infeasible_result()] * len(asked)
    if ok.any():
        got = check_results(evaluator(design_space.evaluated_vectors(points[ok]), seed), int(ok.sum()))
        for i, r in zip(np.flatnonzero(ok), got, strict=True):
            results[i] = r
    return results


def _best(study: optuna.Study) -> tuple[FrozenTrial | None, int]:
    complete = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
    failed = sum(1 for t in complete if t.user_attrs.get("failed"))
    buildable = [t for t in complete if t.user_attrs.get("failed") != INFEASIBLE]  # a design that exists
    best = min(buildable, key=lambda t: (t.value, t.number)) if buildable else None
    return best, failed


def select(
    evaluator: BatchEvaluator,
    task: Task,
    *,
    budget: int,
    storage: str | StorageHandle | optuna.storages.BaseStorage = "sqlite:///runs/select/study.db",
    study_name: str | None = None,
    seed: int = 0,
    plan: BatchPlan | None = None,
    sampler: SamplerConfig | None = None,
    policy: str = "unknown",
    max_retries: int = 1,
    orphan_after_s: float = workers.DEFAULT_ORPHAN_AFTER_S,
    wait_for_others: bool = True,
    poll_s: float = 1.0,
    progress: Callable[[Progress], None] | None = None,
    stop_after_s: float | None = None,
    design_space: DesignSpace | str | None = None,
) -> SelectionResult:
    """Run (or continue) a TPE design-selection study until it holds `budget` COMPLETE trials.

    Args:
      evaluator: evaluates a batch of designs under one seed (see `evaluator.BatchEvaluator`).
      task: the task; its penalty scores failed designs, its digest guards the study on resume.
      budget: COMPLETE trials wanted in the study in all (not in this call).
      storage: a storage URL (see `storage.open_storage`), an opened `StorageHandle` or an Optuna
        storage object.
      study_name: defaults to `default_study_name(task, policy, seed)`.
      seed: the study's seed: every design is evaluated under it, and TPE's draws derive from it and
        the task's name (`sampler_seed`).
      plan: batch sizes; default `BatchPlan.thesis()`.
      sampler: TPE settings; default Tab. IX.
      policy: names the policy/evaluator, stored with the study and checked on resume.
      max_retries: times a stale trial's design is re-enqueued.
      orphan_after_s: age after which an untagged RUNNING trial counts as stale.
      wait_for_others: when the rest of the budget is being evaluated by other workers, wait for
        them (and take over their trials if they die) instead of returning at once.
      poll_s: seconds between looks while waiting.
      progress: called once the study is open, then after every round.
      stop_after_s: return after the first round that ends this many seconds or more after the
        call began (at least one round runs); the next call continues the study.
      design_space: the space TPE searches (a `geometry.space.DesignSpace`, a shipped name or a file;
        default: the thesis's); recorded with the study and checked on resume.

    Returns:
      The study's best design so far (`SelectionResult`).

    Raises:
      SelectionError: bad arguments, or a study started with another task, policy or seed.
      StorageError: a storage that cannot be opened.
      EvaluatorError: an evaluator answer of the wrong shape (the batch's trials are failed).
    """
    _positive_int("budget", budget)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise SelectionError(f"seed = {seed!r} is out of range; allowed: an integer >= 0")
    if isinstance(max_retries, bool) or not isinstance(max_retries, int) or max_retries < 0:
        raise SelectionError(f"max_retries = {max_retries!r} is out of range; allowed: an integer >= 0")
    plan = plan or BatchPlan.thesis()
    sampler = sampler or SamplerConfig()
    design_space = load_space(design_space)
    handle = (
        storage
        if isinstance(storage, StorageHandle)
        else open_storage(
            storage,
            stale_callback=workers.retry_callback(max_retries),  # type: ignore[arg-type]
        )
    )
    name = study_name or default_study_name(task, policy, seed)
    draws = sampler_seed(seed, task.name)
    study = _open_study(handle, name, draws, sampler, _study_attrs(task, seed, policy, sampler, design_space))
    me = workers.WorkerIdentity.current()
    if hasattr(evaluator, "reserve"):  # e.g. the MJX evaluator pads smaller rounds to one compiled size
        evaluator.reserve(plan.largest_round(budget, sampler.n_startup_trials))
    start, session = time.monotonic(), 0
    _emit(progress, study, budget, start, session)
    while True:
        workers.reclaim_stale(
            study,
            me,
            max_retries=max_retries,
            orphan_after_s=orphan_after_s,
            heartbeat=handle.heartbeat_interval is not None,
            one_machine=handle.one_machine,
        )
        c = workers.counts(study)
        if c.complete >= budget:
            break
        n = plan.next_size(c.complete + c.running, budget, sampler.n_startup_trials)
        if n <= 0:  # the rest of the budget is RUNNING in other workers
            if not wait_for_others:
                break
            time.sleep(poll_s)
            continue
        session += _round(study, handle, evaluator, task, n, me, budget, sampler, seed, draws, design_space)
        _emit(progress, study, budget, start, session)
        if stop_after_s is not None and time.monotonic() - start >= stop_after_s:
            break
    return _result(study, handle, name, session, time.monotonic() - start, design_space)


def _round(
    study: optuna.Study,
    handle: StorageHandle,
    evaluator: BatchEvaluator,
    task: Task,
    n: int,
    me: workers.WorkerIdentity,
    budget: int,
    sampler: SamplerConfig,
    seed: int,
    draws: int,
    design_space: DesignSpace | None = None,
) -> int:
    """Ask (TPE seeded by `draws`), evaluate (under `seed`) and tell one batch; returns the trials completed."""
    asked = _ask_batch(study, n, me, budget, sampler, draws, design_space)
    if not asked:
        return 0
    try:
        with handle.heartbeat([a.trial_id for a in asked]):
            results = _evaluate(evaluator, asked, seed, design_space)
    except BaseException as exc:
        _fail(study, asked, "error", f"{type(exc).__name__}: {exc}"[:500])
        raise
    return _tell_batch(study, asked, results, task.penalty, budget, design_space)


def _emit(
    progress: Callable[[Progress], None] | None, study: optuna.Study, budget: int, start: float, session: int
) -> None:
    if progress is None:
        return
    best, failed = _best(study)
    progress(
        Progress(
            n_complete=workers.counts(study).complete,
            budget=budget,
            best_value=best.value if best else math.nan,
            best_trial=best.number if best else None,
            n_failed_designs=failed,
            elapsed_s=time.monotonic() - start,
            session_trials=session,
        )
    )


def _result(
    study: optuna.Study, handle: StorageHandle, name: str, session: int, elapsed: float,
    design_space: DesignSpace | None = None,
) -> SelectionResult:
    best, failed = _best(study)
    if best is None and workers.counts(study).complete:
        raise SelectionError(f"study {name!r} in {handle.url}: every complete trial broke a constraint of design "
                             f"space {design_space.name if design_space else 'thesis'}; no design to select")
    if best is None:
        raise SelectionError(
            f"study {name!r} in {handle.url} has no complete trial (other workers still running?)"
        )
    complete = workers.counts(study).complete
    return SelectionResult(
        study_name=name,
        storage_url=handle.url,
        n_complete=complete,
        best_trial=best.number,
        best_value=float(best.value),
        best_design=space.design_of(best.params, design_space),
        best_params={k: float(v) for k, v in best.params.items()},
        best_is_penalty=bool(best.user_attrs.get("failed")),
        n_failed_designs=failed,
        session_trials=session,
        elapsed_s=elapsed,
    )
