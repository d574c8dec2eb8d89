"""The search space of the selection study: the sampling box of a design space (`geometry.space`).

For the thesis's space (the default): λ1..λ3 are uniform in [0.70, 1.30] and o in [0, 10] mm. ø is
sampled uniformly in [0, 50] mm, the range the policy was trained on (Tab. V), and snapped with
`snap_wheel_diameter` onto the printable set {0} ∪ [5, 50] before evaluation: below 2.5 mm it means
"no spring", from 2.5 to 5 mm the smallest wheel. The Optuna parameter `wheel_diameter_mm` holds the
raw draw (what TPE models); the trial's `design` user attribute holds the snapped vector that was
evaluated. Another space: one parameter per space parameter over its sampling box (off value to
high), with the space's resolution as Optuna's step, snapped the same way (`DesignSpace.snap`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from optuna.distributions import FloatDistribution

from geometry.design import FIELDS, Design
from geometry.space import DesignSpace, load_space

WHEEL_INDEX = FIELDS.index("wheel_diameter_mm")  # in the thesis's vector


def distributions(design_space: DesignSpace | str | None = None) -> dict[str, FloatDistribution]:
    """One uniform distribution per parameter of the space, over its sampling box."""
    s = load_space(design_space)
    return {p.name: FloatDistribution(float(p.box_low), float(p.box_high), step=p.resolution)
            for p in s.parameters}


def raw_vector(params: Mapping[str, float], design_space: DesignSpace | str | None = None) -> np.ndarray:
    """The sampled point (the space's order; thesis: [λ1, λ2, λ3, ø_raw, o]) of a trial's params."""
    return np.array([float(params[f]) for f in load_space(design_space).names], dtype=np.float64)


def snapped_vector(params: Mapping[str, float], design_space: DesignSpace | str | None = None) -> np.ndarray:
    """The evaluated design vector: the raw point snapped onto the space's allowed set (thesis: ø)."""
    s = load_space(design_space)
    return s.snap(raw_vector(params, s))


def evaluated_vectors(params: list[Mapping[str, float]], design_space: DesignSpace | str | None = None) -> np.ndarray:
    """What the evaluators take of a batch of trials: (B, 5) thesis vectors [λ1, λ2, λ3, ø, o], or the
    space's (B, dimension) vectors where its parameters drive more (`DesignSpace.evaluated_vectors`)."""
    s = load_space(design_space)
    return s.evaluated_vectors(np.array([snapped_vector(p, s) for p in params], dtype=np.float64).reshape(-1, s.dimension))


def design_of(params: Mapping[str, float], design_space: DesignSpace | str | None = None) -> Design:
    """The validated `Design` a trial evaluated."""
    s = load_space(design_space)
    return Design.from_box(raw_vector(params, s).tolist(), s)


def params_of(design: Design) -> dict[str, float]:
    """Trial params that evaluate `design` (for enqueueing a known design), in its space."""
    return dict(zip(design.space.names, design.space_vector().tolist(), strict=True))
