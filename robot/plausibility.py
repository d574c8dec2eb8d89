"""Is a walking result believable? Checks shared by `robot sim`, `robot report`, `dogger evaluate` and
`dogger policy eval`.

A run is judged against what it was told to do: the commanded distance (the integral of the
commanded planar speed over the run) and, where known, a reference cost of transport (the MJX
evaluation of the same design, task and seed). A result is implausible when the robot

* fell;
* did not move: it covered less than `MIN_DISTANCE_RATIO` of the commanded distance;
* moved far more than commanded (more than `MAX_DISTANCE_RATIO` times: sliding, a launch);
* spent negative mechanical energy over the run (a plant that feeds energy in);
* reports a CoT outside `COT_BAND` J/m (the robot's own range: a 7-9 kg quadruped at 0.5 m/s with
  16 W of electronics costs tens to a few hundred J/m), or more than `REFERENCE_FACTOR` times away
  from the reference CoT either way.

Runs commanded less than `MIN_JUDGED_DISTANCE_M` are not judged on distance or CoT (a short test
run's CoT is dominated by standing still). Pure Python: the robot runs it too.
"""

from __future__ import annotations

import math
from typing import Iterable, Sequence

MIN_JUDGED_DISTANCE_M = 1.0
MIN_DISTANCE_RATIO = 0.5
MAX_DISTANCE_RATIO = 2.0
COT_BAND = (10.0, 1000.0)
REFERENCE_FACTOR = 1.5


def commanded_distance(commands: Iterable[Sequence[float]], dt: float) -> float:
    """∫|(vx, vy)| dt of per-step commands (vx, vy, yaw), m."""
    return float(sum(math.hypot(c[0], c[1]) for c in commands) * dt)


def implausible(*, distance_m: float, commanded_m: float | None, cot: float | None = None,
                mech_energy_j: float | None = None, fell: bool = False,
                reference_cot: float | None = None, compared_cot: float | None = None) -> list[str]:
    """Reasons a walking result is not believable (empty: plausible).

    Args:
      distance_m: Δs walked, m.
      commanded_m: the commanded distance (None: unknown, distance not judged).
      cot: CoT, J/m (None or inf: not judged).
      mech_energy_j: E_mech of the run, J.
      fell: the run ended fallen.
      reference_cot: the MJX evaluation's CoT of the same design and task.
      compared_cot: the CoT held against `reference_cot` (default `cot`): one on the evaluation's own
        accounting (Eq. 8 at the control rate), where `cot` may come from a power board.
    """
    out: list[str] = []
    if fell:
        out.append("the robot fell")
    if mech_energy_j is not None and mech_energy_j < 0:
        out.append(f"negative mechanical energy ({mech_energy_j:.1f} J): the motors cannot gain energy "
                   "over a run")
    judged = commanded_m is not None and commanded_m >= MIN_JUDGED_DISTANCE_M
    if judged:
        ratio = distance_m / commanded_m
        if ratio < MIN_DISTANCE_RATIO:
            out.append(f"did not move: {distance_m:.2f} m walked of {commanded_m:.2f} m commanded "
                       f"({100 * ratio:.0f} %, at least {100 * MIN_DISTANCE_RATIO:.0f} % expected)")
        elif ratio > MAX_DISTANCE_RATIO:
            out.append(f"moved {distance_m:.2f} m for {commanded_m:.2f} m commanded ({ratio:.1f}x): "
                       "sliding or launched")
    if judged and cot is not None and math.isfinite(cot):
        lo, hi = COT_BAND
        if not lo <= cot <= hi:
            out.append(f"CoT {cot:.1f} J/m is outside the plausible {lo:g}-{hi:g} J/m")
        held = cot if compared_cot is None else compared_cot
        if reference_cot is not None and math.isfinite(reference_cot) and reference_cot > 0 and math.isfinite(held):
            f = held / reference_cot
            if not 1 / REFERENCE_FACTOR <= f <= REFERENCE_FACTOR:
                out.append(f"CoT {held:.1f} J/m is {f:.2f}x the evaluation's {reference_cot:.1f} J/m "
                           f"(within {REFERENCE_FACTOR:g}x expected)")
    return out
