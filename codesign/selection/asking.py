"""Asking a batch of designs cheaply on any storage.

`study.ask()` re-reads every unfinished trial from the storage two or three times per ask, then
writes each parameter separately: in SQLite ~100 ms per design once a batch is RUNNING (measured
here: 300 trials took 30 s in SQLite against 4.6 s in memory). A batch here costs one read of the
study and about one write per design:
  1. reserve one trial (RUNNING, tagged with the worker): its number, unique in the study, keys
     the batch's random streams;
  2. copy the study's COMPLETE and RUNNING trials into an in-memory shadow study and ask TPE
     there for the whole batch (constant liar sees the batch's earlier proposals); proposal i is
     seeded by (seed, anchor number) for i = 0 — what `study.ask` would use — and by
     (seed, anchor number, i) after, so two workers never share a stream and a single worker is
     reproducible;
  3. write the first proposal into the reserved trial and create the others, parameters and
     worker tag included, in one storage call each.
Enqueued (WAITING) trials, i.e. retries of a dead worker's designs, are popped first with the
ordinary `study.ask`, which keeps their parameters. Every function takes the study's design space
(`design_space`, default: the thesis's), whose parameters are the trials' distributions.
"""

from __future__ import annotations

import dataclasses
import datetime
import warnings

import optuna
from optuna.storages import InMemoryStorage
from optuna.trial import FrozenTrial, TrialState

from codesign.selection import space
from codesign.selection.sampler import SamplerConfig, TrialSeededTPE
from codesign.selection.workers import WorkerIdentity
from geometry.space import DesignSpace


@dataclasses.dataclass
class Asked:
    """A trial of this worker's batch: storage id, raw params, and its number (once known)."""

    trial_id: int
    params: dict[str, float] = dataclasses.field(default_factory=dict)
    number: int = -1


def pop_waiting(study: optuna.Study, n: int, me: WorkerIdentity, out: list[Asked],
                design_space: DesignSpace | None = None) -> None:
    """Ask up to n enqueued trials the ordinary way (their params are fixed by the enqueue).

    The trials are appended to `out` as they are created, so a caller can fail them on an error.
    """
    waiting = len(study.get_trials(deepcopy=False, states=(TrialState.WAITING,)))
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed")
        for _ in range(min(n, waiting)):
            trial = study.ask(fixed_distributions=space.distributions(design_space))
            trial.set_user_attr("worker", me.as_attr())
            out.append(Asked(trial._trial_id, dict(trial.params), trial.number))


def _running(me: WorkerIdentity, params: dict[str, float], design_space: DesignSpace | None = None) -> FrozenTrial:
    dists = space.distributions(design_space) if params else {}
    return FrozenTrial(
        number=-1,
        state=TrialState.RUNNING,
        value=None,
        datetime_start=datetime.datetime.now(),
        datetime_complete=None,
        params=params,
        distributions=dists,
        user_attrs={"worker": me.as_attr()},
        system_attrs={},
        intermediate_values={},
        trial_id=-1,
    )


def _copy(trial: FrozenTrial) -> FrozenTrial:
    return FrozenTrial(
        number=trial.number,
        state=trial.state,
        value=None,
        values=trial.values,
        datetime_start=trial.datetime_start,
        datetime_complete=trial.datetime_complete,
        params=trial.params,
        distributions=trial.distributions,
        user_attrs={},
        system_attrs={},
        intermediate_values={},
        trial_id=trial._trial_id,
    )


def propose(
    study: optuna.Study, n: int, config: SamplerConfig, seed: int, anchor: int,
    design_space: DesignSpace | None = None,
) -> list[dict[str, float]]:
    """n TPE proposals given the study's history, keyed by the batch's anchor trial number."""
    history = [
        _copy(t)
        for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.RUNNING))
        if t.params
    ]
    sampler = TrialSeededTPE(config, seed)
    shadow = optuna.create_study(storage=InMemoryStorage(), sampler=sampler, direction="minimize")
    shadow.add_trials(history)
    dists = space.distributions(design_space)
    proposals = []
    for i in range(n):
        sampler.aliases[len(history) + i] = (anchor,) if i == 0 else (anchor, i)
        proposals.append(dict(shadow.ask(fixed_distributions=dists).params))
    return proposals


def ask_fresh(
    study: optuna.Study, n: int, me: WorkerIdentity, config: SamplerConfig, seed: int, out: list[Asked],
    design_space: DesignSpace | None = None,
) -> None:
    """n new RUNNING trials of this worker with TPE's parameters (see the module docstring).

    The trials are appended to `out` as they are created, so a caller can fail them on an error.
    """
    storage = study._storage
    anchor_id = storage.create_new_trial(study._study_id, template_trial=_running(me, {}))
    anchor = Asked(anchor_id, number=storage.get_trial_number_from_id(anchor_id))
    out.append(anchor)
    proposals = propose(study, n, config, seed, anchor.number, design_space)
    dists = space.distributions(design_space)
    for name, dist in dists.items():
        storage.set_trial_param(anchor_id, name, dist.to_internal_repr(proposals[0][name]), dist)
    anchor.params = proposals[0]
    for params in proposals[1:]:
        trial_id = storage.create_new_trial(study._study_id, template_trial=_running(me, params, design_space))
        out.append(Asked(trial_id, params))
