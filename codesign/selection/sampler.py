"""The TPE sampler of thesis Tab. IX, with every setting explicit.

Optuna 5.0 changed TPE's defaults (constant_liar and multivariate became True; 4.x had False, with
10 start-up trials and 24 EI candidates), so relying on defaults would silently change the method
between versions: every Tab. IX value is passed here. Batch ask/tell with multivariate + constant
liar was broken in Optuna 4.6–4.7 and fixed in 4.8, so older versions are refused.

Why constant_liar: a batch of B designs is asked before any of them is told. Without a liar every
ask of the batch sees the same history and TPE proposes B near-identical designs. With it, trials
still RUNNING count as having the worst value, which pushes later asks of the batch elsewhere; it
also keeps TPE away from the designs of a crashed worker's trials until they are failed.

Seeding: the sampler's random stream is re-derived for every trial from (seed, trial number)
(`TrialSeededTPE`). A plain `TPESampler(seed=s)` restarts its stream when a study is resumed, so
the start-up trials after a resume would repeat the first ones; two workers with one seed would
propose identical designs. Seeding by trial number makes each trial's draw a function of the seed,
its number and the study's history, whichever worker asks it (and whichever storage holds it).
"""

from __future__ import annotations

import dataclasses
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import optuna
from optuna.distributions import BaseDistribution
from optuna.samplers import BaseSampler, TPESampler
from optuna.study import Study
from optuna.trial import FrozenTrial, TrialState

from codesign.selection.errors import SelectionError

MIN_OPTUNA = (4, 8)


def _version_tuple(text: str) -> tuple[int, int]:
    parts = text.split(".")
    return int(parts[0]), int("".join(ch for ch in parts[1] if ch.isdigit()) or 0)


if _version_tuple(optuna.__version__) < MIN_OPTUNA:  # pragma: no cover - environment guard
    raise ImportError(
        f"optuna {optuna.__version__} is too old: batch ask/tell with multivariate TPE and "
        "constant_liar needs optuna >= 4.8"
    )


@dataclasses.dataclass(frozen=True)
class SamplerConfig:
    """TPE settings (thesis Tab. IX, plus constant_liar; see the module docstring).

    Attributes:
      n_startup_trials: random designs before TPE starts modelling.
      n_ei_candidates: candidates scored by expected improvement per ask.
      multivariate: model the parameters jointly (they are coupled).
      group: decompose the search space into groups of co-occurring parameters.
      constant_liar: treat RUNNING trials as bad, for diverse batches.
    """

    n_startup_trials: int = 100
    n_ei_candidates: int = 192
    multivariate: bool = True
    group: bool = True
    constant_liar: bool = True

    def __post_init__(self) -> None:
        for name in ("n_startup_trials", "n_ei_candidates"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise SelectionError(f"{name} = {value!r} is out of range; allowed: an integer >= 1")
        for name in ("multivariate", "group", "constant_liar"):
            if not isinstance(getattr(self, name), bool):
                raise SelectionError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if self.group and not self.multivariate:
            raise SelectionError("group = True needs multivariate = True (Optuna's TPE requires it)")

    def as_attrs(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def tpe(self, seed: int) -> TPESampler:
        """A TPESampler with every setting explicit and the given seed."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return TPESampler(
                n_startup_trials=self.n_startup_trials,
                n_ei_candidates=self.n_ei_candidates,
                multivariate=self.multivariate,
                group=self.group,
                constant_liar=self.constant_liar,
                seed=seed,
            )


def trial_seed(seed: int, *key: int) -> int:
    """The sampler seed of the trial identified by `key` (its number) in a study seeded `seed`."""
    return int(np.random.SeedSequence([seed, *key]).generate_state(1)[0])


class TrialSeededTPE(BaseSampler):
    """TPE whose random state is a function of (seed, trial number); see the module docstring.

    TPE keeps no state between trials beyond its random generator (the history is in the study),
    so a fresh TPESampler per trial is the same algorithm with a reproducible stream.
    """

    def __init__(self, config: SamplerConfig, seed: int) -> None:
        self._config = config
        self._seed = seed
        self._number: int | None = None
        self._current = config.tpe(trial_seed(seed, 0))
        self.aliases: dict[int, tuple[int, ...]] = {}  # trial number here -> seed key to use instead

    def _for(self, trial: FrozenTrial) -> TPESampler:
        if trial.number != self._number:
            key = self.aliases.get(trial.number, (trial.number,))
            self._current = self._config.tpe(trial_seed(self._seed, *key))
            self._number = trial.number
        return self._current

    def before_trial(self, study: Study, trial: FrozenTrial) -> None:
        self._for(trial).before_trial(study, trial)

    def infer_relative_search_space(self, study: Study, trial: FrozenTrial) -> dict[str, BaseDistribution]:
        return self._for(trial).infer_relative_search_space(study, trial)

    def sample_relative(
        self, study: Study, trial: FrozenTrial, search_space: dict[str, BaseDistribution]
    ) -> dict[str, Any]:
        return self._for(trial).sample_relative(study, trial, search_space)

    def sample_independent(
        self, study: Study, trial: FrozenTrial, param_name: str, param_distribution: BaseDistribution
    ) -> Any:
        return self._for(trial).sample_independent(study, trial, param_name, param_distribution)

    def after_trial(
        self, study: Study, trial: FrozenTrial, state: TrialState, values: Sequence[float] | None
    ) -> None:
        key = self.aliases.get(trial.number, (trial.number,))
        self._config.tpe(trial_seed(self._seed, *key)).after_trial(study, trial, state, values)

    def reseed_rng(self) -> None:
        self._current.reseed_rng()
