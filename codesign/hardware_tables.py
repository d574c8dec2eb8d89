"""The thesis's real-robot measurements (Tab. XIII, XV) and its simulation (Tab. XIV, XVI), and the
goals the simulation is judged by against them (issue 28; bench/hardware_tables.py prints them).

Every number is the thesis's (appendix E and F; averages of four runs on the robot, one simulated
run). E_mech on the robot is E minus E_system, 0.54 Wh over the two minutes (App. E): P_system
16.2 W. The four designs are Tab. XII's.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Mapping

DESIGNS = ("d1n", "d2n", "d1star", "d2star")
BASELINE = "d1n"


@dataclasses.dataclass(frozen=True)
class Row:
    """One design's figures: Δs [m], E [Wh], E_mech [Wh] (None where the table has none), CoT [J/m]."""

    distance_m: float
    energy_wh: float
    energy_mech_wh: float | None
    cot: float


# Tab. XIII: task 1 on the robot (averages of 4 runs)
HARDWARE_TASK1 = {
    "d1n": Row(30.02, 1.06, 0.52, 126.98),
    "d2n": Row(31.77, 1.02, 0.48, 115.03),
    "d1star": Row(33.45, 0.96, 0.42, 103.40),
    "d2star": Row(30.02, 0.92, 0.38, 109.90),
}
# Tab. XV: task 2 on the robot, 2 kg payload (averages of 4 runs)
HARDWARE_TASK2 = {
    "d1n": Row(24.02, 1.45, 0.91, 217.98),
    "d2n": Row(23.83, 1.29, 0.75, 194.38),
    "d1star": Row(26.47, 1.22, 0.68, 166.29),
    "d2star": Row(30.77, 1.20, 0.66, 140.23),
}
# Tab. XIV and XVI: the thesis's own simulation (one run each; no E_mech given)
THESIS_SIM_TASK1 = {
    "d1n": Row(32.75, 1.06, None, 116.68),
    "d2n": Row(32.28, 0.97, None, 107.76),
    "d1star": Row(33.57, 0.96, None, 102.68),
    "d2star": Row(29.66, 0.89, None, 108.56),
}
THESIS_SIM_TASK2 = {
    "d1n": Row(23.47, 1.27, None, 194.57),
    "d2n": Row(23.92, 1.14, None, 171.24),
    "d1star": Row(23.72, 1.09, None, 166.18),
    "d2star": Row(27.08, 0.97, None, 128.73),
}
HARDWARE = {"task1": HARDWARE_TASK1, "task2": HARDWARE_TASK2}
THESIS_SIM = {"task1": THESIS_SIM_TASK1, "task2": THESIS_SIM_TASK2}
# the task each hardware table's runs correspond to in this project (task 2's robot runs were the
# 2-minute sequence of 16 chosen commands: task2_eval)
EVALUATION_TASK = {"task1": "task1", "task2": "task2_eval"}

# The goals (issue 28 item 4)
DISTANCE_TOL = 0.05  # |Δs / Δs_hw − 1| per design
COT_CHANGE_TOL_POINTS = 3.0  # |change vs d1n − hardware's change|, percentage points
ENERGY_TOL = 0.10  # |E / E_hw − 1| per design


def change_pct(rows: Mapping[str, Row | float], label: str, baseline: str = BASELINE) -> float:
    """CoT change of `label` vs the baseline, %."""
    def cot(r):
        return r.cot if isinstance(r, Row) else float(r)
    b, x = cot(rows[baseline]), cot(rows[label])
    return 100.0 * (x - b) / b if b and math.isfinite(b) and math.isfinite(x) else math.nan


def order(rows: Mapping[str, Row]) -> tuple[str, ...]:
    """The designs from the lowest CoT to the highest."""
    return tuple(sorted(rows, key=lambda k: rows[k].cot))


def judge(task: str, sim: Mapping[str, Row]) -> dict:
    """The goals for one task: per design Δs within 5 %, CoT change within 3 points, E within 10 %,
    and the hardware's order; each with the numbers behind it."""
    hw = HARDWARE[task]
    per = {}
    for d in DESIGNS:
        s, h = sim[d], hw[d]
        ds = s.distance_m / h.distance_m - 1.0
        de = s.energy_wh / h.energy_wh - 1.0
        dc = change_pct(sim, d) - change_pct(hw, d)
        per[d] = {"distance_pct": 100 * ds, "energy_pct": 100 * de,
                  "change_pct": change_pct(sim, d), "change_hw_pct": change_pct(hw, d), "change_error_points": dc,
                  "distance_ok": abs(ds) <= DISTANCE_TOL, "energy_ok": abs(de) <= ENERGY_TOL,
                  "change_ok": d == BASELINE or abs(dc) <= COT_CHANGE_TOL_POINTS}
    return {"task": task, "designs": per, "order": order(sim), "order_hw": order(hw),
            "order_ok": order(sim) == order(hw),
            "met": {"distance": all(p["distance_ok"] for p in per.values()),
                    "energy": all(p["energy_ok"] for p in per.values()),
                    "change": all(p["change_ok"] for p in per.values()), "order": order(sim) == order(hw)}}
