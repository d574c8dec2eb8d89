"""The report's optimisation-history figure stays readable when a design fell: the penalty is drawn
at the edge, not given the scale."""

from __future__ import annotations

import numpy as np
import pytest

from codesign.study.report import history_png, value_range

pytest.importorskip("matplotlib")


def summary(values, failed=()):
    trials = [{"number": i, "state": "COMPLETE", "value": v, "failed": i in failed} for i, v in enumerate(values)]
    return {"task": "task2", "n_complete": len(values), "penalty": 1000.0, "trials": trials}


def test_a_fallen_design_does_not_set_the_scale(tmp_path):
    rng = np.random.default_rng(0)
    values = list(70 + 60 * rng.random(100)) + list(69 + 2 * rng.random(100))
    values[40] = 1000.0  # the penalty of a design that fell
    top, zoom = history_png(summary(values, failed={40}), tmp_path / "h.png")
    assert (tmp_path / "h.png").stat().st_size > 10_000
    walked = [v for i, v in enumerate(values) if i != 40]
    assert top[0] < min(walked) and max(walked) < top[1] < 1.1 * max(walked)  # 1000 is off the scale
    best_at_a_tenth = min(values[:20])
    assert zoom[0] < min(walked) and best_at_a_tenth < zoom[1] < best_at_a_tenth + 2  # the late gains


def test_a_fall_first_keeps_the_best_so_far_panel_on_the_walking_designs(tmp_path):
    _, zoom = history_png(summary([1000.0] * 3 + [90.0, 85.0, 84.0] * 9, failed={0, 1, 2}), tmp_path / "h.png")
    assert 83 < zoom[0] < 84 and 90 < zoom[1] < 91


def test_value_range_pads_either_side_and_survives_a_single_value():
    assert value_range([80.0, 90.0]) == pytest.approx((79.5, 90.5))
    lo, hi = value_range([70.0])
    assert lo < 70.0 < hi
