"""The one definition of distance, energy and cost of transport, used by every command.

Selection, `dogger evaluate`, `dogger policy eval`, the study's report, `dogger robot sim` and
`dogger robot report` all turn an episode into Δs, E, E_mech and CoT here (docs/selection.md,
"Distance and energy"). numpy only: the robot runtime imports it without JAX.

**Distance (Δs).** ``floor``: what a person measures on the floor, the route walked. The torso's
ground track sways at the gait's frequency and is knocked about by pushes; a centred moving average
over ``FLOOR_WINDOW_S`` (0.5 s, about one gait cycle of the shipped policy at 0.5 m/s) removes that
sway, and Δs is the path length of the smoothed track. A turn of 0.5 rad/s loses 0.26 % of its arc
to the smoothing (a circle's averaged points lie on a circle shrunk by sinc(ωT/2)); a straight walk
loses nothing. ``path``: the raw path length at every control step, sway included (what this project
reported before; kept to compare).

**Energy (E).** P_mech is Eq. 4 summed over the motors, P_total = P_mech + P_system (Eq. 3).
``sampled``: Eq. 8 as the thesis writes it, the power once per 20 ms control step (the last physics
step's force and the velocity at the end of the period) times the period. ``integral``: Eq. 4 over
every physics step (what a power board integrates). Which one a task uses is the task's
``[measure] energy`` key; the default was chosen against the thesis's hardware tables
(bench/hardware_tables.py, docs/model.md "The cost of transport against the hardware").
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

DISTANCE_MODES = ("floor", "path")
ENERGY_MODES = ("sampled", "integral")
# The accounting of every built-in task and of `robot sim` without a task (bench/hardware_tables.py
# decides it against the thesis's hardware tables; docs/model.md).
DEFAULT_ENERGY = "sampled"
FLOOR_WINDOW_S = 0.5
JOULES_PER_WH = 3600.0


class MeasureError(ValueError):
    """Bad input to a distance or energy computation (names the argument and the allowed values)."""


def check_mode(name: str, value: Any, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise MeasureError(f"{name} = {value!r} is not known; allowed: {', '.join(allowed)}")
    return str(value)


def _track(xy: Any) -> np.ndarray:
    arr = np.asarray(xy, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise MeasureError(f"xy must have shape (steps, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise MeasureError("xy contains NaN or infinite positions")
    return arr


def path_length(xy: Any) -> float:
    """Sum of the segment lengths of a ground track (steps, 2), m."""
    arr = _track(xy)
    if len(arr) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(arr, axis=0), axis=1).sum())


def smoothed_track(xy: Any, dt: float, window_s: float = FLOOR_WINDOW_S) -> np.ndarray:
    """The ground track after a centred moving average of `window_s`; at the ends the track is
    continued by point reflection, so the smoothed track starts and ends where the robot did."""
    arr = _track(xy)
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise MeasureError(f"dt = {dt!r} is out of range; allowed: a finite value > 0 s")
    n = max(int(round(window_s / dt)), 1)
    if n % 2 == 0:
        n += 1  # centred: an odd number of samples
    if n == 1 or len(arr) < 2:
        return arr
    half = min(n // 2, len(arr) - 1)
    n = 2 * half + 1
    # point reflection about the first and last samples: a track moving steadily at its ends is
    # continued as a straight line, so the smoothing neither shortens nor lengthens it there
    head = 2.0 * arr[0] - arr[half:0:-1]
    tail = 2.0 * arr[-1] - arr[-2:-half - 2:-1]
    padded = np.concatenate([head, arr, tail])
    kernel = np.ones(n) / n
    return np.stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(2)], axis=1)


def distance(xy: Any, dt: float, mode: str = "floor", window_s: float = FLOOR_WINDOW_S) -> float:
    """Δs of a ground track sampled every `dt` (one sample per control step), m."""
    check_mode("distance", mode, DISTANCE_MODES)
    if mode == "path":
        return path_length(xy)
    return path_length(smoothed_track(xy, dt, window_s))


@dataclasses.dataclass(frozen=True)
class Figures:
    """One episode's Tab. XIII–XVI row.

    Attributes:
      distance_m: Δs, m (by `distance_mode`).
      energy_wh: E_total = E_mech + P_system·T, Wh.
      energy_mech_wh: E_mech, Wh (by `energy_mode`).
      cot: E_total / Δs, J/m (inf when Δs is 0).
      cot_mech: E_mech / Δs, J/m.
      seconds: T, s.
      distance_mode, energy_mode: the definitions used.
    """

    distance_m: float
    energy_wh: float
    energy_mech_wh: float
    cot: float
    cot_mech: float
    seconds: float
    distance_mode: str
    energy_mode: str


def per_metre(energy_j: float, distance_m: float) -> float:
    if distance_m <= 0.0:
        return math.inf
    return float(energy_j) / float(distance_m)


def mech_energy_j(power_sampled_w: Any, power_mean_w: Any, dt: float, mode: str) -> float:
    """E_mech over an episode, J: `power_sampled_w` is P_mech at the end of each control step (Eq. 8),
    `power_mean_w` its mean over the step's physics steps (the integral divided by the period)."""
    check_mode("energy", mode, ENERGY_MODES)
    power = np.asarray(power_sampled_w if mode == "sampled" else power_mean_w, dtype=np.float64)
    return float(power.sum() * dt)


def figures(*, power_sampled_w: Any, power_mean_w: Any, xy: Any, dt: float, system_power_w: float,
            energy_mode: str, distance_mode: str = "floor") -> Figures:
    """Δs, E, E_mech and CoT of one episode of `len(power)` control steps of `dt` seconds.

    Args:
      power_sampled_w: P_mech at each control step's end, (T,), W.
      power_mean_w: P_mech averaged over each control step's physics steps, (T,), W.
      xy: the torso's ground track, one row per control step, (T, 2) or (T + 1, 2) with the start, m.
      dt: the control step, s.
      system_power_w: P_system, W.
      energy_mode: "sampled" or "integral".
      distance_mode: "floor" or "path".
    """
    steps = len(np.asarray(power_sampled_w))
    e_mech = mech_energy_j(power_sampled_w, power_mean_w, dt, energy_mode)
    ds = distance(xy, dt, distance_mode)
    seconds = steps * float(dt)
    e_total = e_mech + float(system_power_w) * seconds
    return Figures(distance_m=ds, energy_wh=e_total / JOULES_PER_WH, energy_mech_wh=e_mech / JOULES_PER_WH,
                   cot=per_metre(e_total, ds), cot_mech=per_metre(e_mech, ds), seconds=seconds,
                   distance_mode=distance_mode, energy_mode=energy_mode)
