"""The contract between the selection loop and whatever evaluates designs.

A `BatchEvaluator` takes B designs as a (B, 5) array of snapped design vectors [λ1, λ2, λ3, ø, o]
(`geometry.design.FIELDS` order and units) — for a design space whose parameters drive more than those
five, its own (B, dimension) vectors (`DesignSpace.evaluated_vectors`) — and one evaluation seed, runs one episode of the task per
design, every design under the same seed (common random numbers: the same commands, noise and
pushes), and returns one `EvalResult` per design, in order. The MJX evaluator runs them in
parallel under the universal policy; `codesign.selection.analytic` has cheap stand-ins for tests.

A design that falls, or whose simulation turns NaN, is not an error: its result says so, the loop
gives it the task's penalty CoT and the study goes on (`objective_value`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

import numpy as np

from codesign.selection.errors import EvaluatorError


# The flag and failure reason of a design that breaks a constraint of its design space: not evaluated,
# it scores the penalty (the loop, `codesign.selection.loop._evaluate`).
INFEASIBLE = "infeasible"


def infeasible_result() -> EvalResult:
    return EvalResult(cot=math.nan, cot_mech=math.nan, distance=0.0, energy_wh=math.nan, flags=(INFEASIBLE,))


@dataclasses.dataclass(frozen=True)
class EvalResult:
    """One design's episode.

    Attributes:
      cot: CoT = E_total / Δs, J/m.
      cot_mech: E_mech / Δs, J/m.
      distance: Δs, m.
      energy_wh: E_total, Wh.
      fell: the episode terminated early (flipped, joint limit, torso too low).
      nan: the simulation produced NaN or inf.
      flags: free-form extra markers (e.g. "joint_limit"), stored with the trial.
      energy_mech_wh: E_mech, Wh (NaN when the evaluator does not report it).
    """

    cot: float
    cot_mech: float
    distance: float
    energy_wh: float
    fell: bool = False
    nan: bool = False
    flags: tuple[str, ...] = ()
    energy_mech_wh: float = math.nan

    @property
    def failed(self) -> bool:
        """True when the design gets the penalty instead of its CoT."""
        return self.fell or self.nan or not math.isfinite(self.cot)

    def failure_reason(self) -> str:
        if INFEASIBLE in self.flags:
            return INFEASIBLE
        if self.nan:
            return "nan"
        if self.fell:
            return "fell"
        if not math.isfinite(self.cot):
            return "nonfinite_cot"
        return ""

    def as_attrs(self) -> dict[str, object]:
        """JSON-safe summary stored as the trial's `eval` user attribute."""

        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        return {
            "cot": num(self.cot),
            "cot_mech": num(self.cot_mech),
            "distance": num(self.distance),
            "energy_wh": num(self.energy_wh),
            "energy_mech_wh": num(self.energy_mech_wh),
            "fell": bool(self.fell),
            "nan": bool(self.nan),
            "flags": list(self.flags),
        }


BatchEvaluator = Callable[[np.ndarray, int], Sequence[EvalResult]]
"""(designs (B, 5) float64, seed) -> B results, in the order of the designs.

An evaluator may also have `reserve(n)`: `select` calls it once with the most designs a round of
its plan will ask (the MJX evaluator then pads smaller rounds to that size, one compile)."""


def objective_value(result: EvalResult, penalty: float) -> tuple[float, str]:
    """The value the study minimises for one result, and why it was penalised ("" if not).

    A failed design (fell, NaN, non-finite CoT) scores `penalty` (the task's, in J/m). TPE splits
    trials into good and bad by rank, so the penalty only has to be worse than every real CoT.
    """
    reason = result.failure_reason()
    return (float(penalty), reason) if reason else (float(result.cot), "")


def check_results(results: object, n_designs: int) -> list[EvalResult]:
    """Refuse an evaluator answer that breaks the contract (wrong count or type)."""
    if not isinstance(results, (list, tuple)):
        raise EvaluatorError(f"the evaluator must return a list of EvalResult, got {type(results).__name__}")
    if len(results) != n_designs:
        raise EvaluatorError(f"the evaluator returned {len(results)} results for {n_designs} designs")
    for i, r in enumerate(results):
        if not isinstance(r, EvalResult):
            raise EvaluatorError(f"result {i} of the evaluator is a {type(r).__name__}, not an EvalResult")
    return list(results)
