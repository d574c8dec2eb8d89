"""Analytic stand-ins for the MJX evaluator: test and demo objectives, not robot physics.

`--policy analytic:NAME[:DELAY_S]` selects one. Each maps a design to a made-up CoT with a known
optimum, in J/m of a plausible size, so the selection loop, the storages and the reports can be
exercised in seconds. DELAY_S sleeps that long per batch, to stand in for a GPU episode.

  bowl     separable quadratic bowl, optimum at d1* = (0.86, 1.02, 1.28, 33, 6), CoT 100 J/m
  coupled  a quadratic with coupled parameters (λ1 with λ2, ø with o), optimum (1.10, 0.85, 1.15,
           38, 3), CoT 120 J/m
  hazard   the bowl, but long thighs on short shanks (λ1 > 1.2 and λ2 < 0.8) fall, and a large
           preloaded spring (ø > 45 and o > 9) goes NaN: exercises the penalty path

The seed adds one offset (within ±2 J/m) to every design alike, as a common random number would.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from codesign.metrics import DEFAULT_POWER_MODEL, JOULES_PER_WH
from codesign.selection.errors import EvaluatorError
from codesign.selection.evaluator import BatchEvaluator, EvalResult
from codesign.task import Task
from geometry.design import NAMED, THESIS

OPTIMA: dict[str, np.ndarray] = {
    "bowl": np.array(NAMED["d1star"], dtype=np.float64),
    "coupled": np.array([1.10, 0.85, 1.15, 38.0, 3.0]),
    "hazard": np.array(NAMED["d1star"], dtype=np.float64),
}
_FLOOR = {"bowl": 100.0, "coupled": 120.0, "hazard": 100.0}
_WEIGHTS = np.array([60.0, 80.0, 50.0, 40.0, 30.0])
_COUPLING = np.array(
    [
        [1.0, 0.6, 0.0, 0.0, 0.0],
        [0.6, 1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.5, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1.0, -0.5],
        [0.0, 0.0, 0.0, -0.5, 0.8],
    ]
)
NAMES = tuple(OPTIMA)


def _unit(x: np.ndarray) -> np.ndarray:
    """Thesis vectors (what every evaluator takes) over the thesis space's sampling box."""
    return THESIS.normalise(x)


def analytic_cot(name: str, designs: np.ndarray, seed: int) -> np.ndarray:
    """The made-up CoT (J/m) of each design (B, 5) under one seed."""
    if name not in OPTIMA:
        raise EvaluatorError(f"unknown analytic objective {name!r}; known: {', '.join(NAMES)}")
    d = _unit(designs) - _unit(OPTIMA[name])
    if name == "coupled":
        cost = 80.0 * np.einsum("bi,ij,bj->b", d, _COUPLING, d)
    else:
        cost = (d**2) @ _WEIGHTS
    offset = np.random.default_rng(seed).uniform(-2.0, 2.0)
    return _FLOOR[name] + cost + offset


@dataclasses.dataclass(frozen=True)
class AnalyticEvaluator:
    """A `BatchEvaluator` over one analytic objective for one task (see the module docstring).

    Attributes:
      name: the objective.
      task: supplies the episode duration, for plausible energies.
      delay_s: seconds slept per batch.
      distance_m: the pretended distance of every episode.
    """

    name: str
    task: Task
    delay_s: float = 0.0
    distance_m: float = 30.0

    def __call__(self, designs: np.ndarray, seed: int) -> list[EvalResult]:
        x = np.asarray(designs, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 5:
            raise EvaluatorError(f"designs must have shape (B, 5), got {x.shape}")
        if self.delay_s:
            time.sleep(self.delay_s)
        cot = analytic_cot(self.name, x, seed)
        system_j = DEFAULT_POWER_MODEL.system_power_w * self.task.duration_s
        results = []
        for row, c in zip(x, cot, strict=False):
            fell = self.name == "hazard" and row[0] > 1.2 and row[1] < 0.8
            nan = self.name == "hazard" and row[3] > 45.0 and row[4] > 9.0
            value = float("nan") if nan else float(c)
            energy_j = value * self.distance_m
            results.append(
                EvalResult(
                    cot=value,
                    cot_mech=value - system_j / self.distance_m,
                    distance=self.distance_m,
                    energy_wh=energy_j / JOULES_PER_WH,
                    energy_mech_wh=(energy_j - system_j) / JOULES_PER_WH,
                    fell=fell,
                    nan=nan,
                    flags=("analytic",),
                )
            )
        return results


def make_analytic_evaluator(rest: str, task: Task) -> BatchEvaluator:
    """The evaluator of spec `analytic:<rest>`, rest = NAME or NAME:DELAY_S."""
    name, _, delay_text = rest.partition(":")
    if name not in OPTIMA:
        raise EvaluatorError(f"unknown analytic objective {name!r} in --policy; known: {', '.join(NAMES)}")
    delay = 0.0
    if delay_text:
        try:
            delay = float(delay_text)
        except ValueError:
            raise EvaluatorError(
                f"delay {delay_text!r} in --policy analytic:{rest} is not a number"
            ) from None
        if not 0.0 <= delay <= 3600.0:
            raise EvaluatorError(f"delay = {delay:g} s in --policy is out of range; allowed: 0 to 3600 s")
    return AnalyticEvaluator(name=name, task=task, delay_s=delay)
