"""The search space of the selection study: the design box of `geometry.design`.

λ1..λ3 are uniform in [0.70, 1.30] and o in [0, 10] mm. ø is sampled uniformly in [0, 50] mm, the
range the policy was trained on (Tab. V), and snapped with `snap_wheel_diameter` onto the printable
set {0} ∪ [5, 50] before evaluation: below 2.5 mm it means "no spring", from 2.5 to 5 mm the
smallest wheel. The Optuna parameter `wheel_diameter_mm` holds the raw draw (what TPE models); the
trial's `design` user attribute holds the snapped vector that was evaluated.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from optuna.distributions import FloatDistribution

from geometry.design import BOX_HIGH, BOX_LOW, FIELDS, Design, snap_wheel_diameter

WHEEL_INDEX = FIELDS.index("wheel_diameter_mm")


def distributions() -> dict[str, FloatDistribution]:
    """One uniform distribution per design field, over the sampling box."""
    return {
        f: FloatDistribution(float(lo), float(hi))
        for f, lo, hi in zip(FIELDS, BOX_LOW, BOX_HIGH, strict=False)
    }


def raw_vector(params: Mapping[str, float]) -> np.ndarray:
    """The sampled point [λ1, λ2, λ3, ø_raw, o] of a trial's params."""
    return np.array([float(params[f]) for f in FIELDS], dtype=np.float64)


def snapped_vector(params: Mapping[str, float]) -> np.ndarray:
    """The evaluated design vector: the raw point with ø snapped."""
    v = raw_vector(params)
    v[WHEEL_INDEX] = snap_wheel_diameter(v[WHEEL_INDEX])
    return v


def design_of(params: Mapping[str, float]) -> Design:
    """The validated `Design` a trial evaluated."""
    return Design.from_box(raw_vector(params).tolist())


def params_of(design: Design) -> dict[str, float]:
    """Trial params that evaluate `design` (for enqueueing a known design)."""
    return dict(zip(FIELDS, design.as_vector().tolist(), strict=False))
