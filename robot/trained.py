"""Settings judged against what the bundle's policy was trained with (deploy.toml [trained]).

deploy.toml's schema only keeps values the motors and the runtime can carry (Kp 0..500, Kd 0..5, ...).
A policy, though, has only seen what training showed it: per joint Kp and Kd within the Tab. V
randomisation around the nominal gains, the actuators' full torque, 50 Hz, its action scale, q_des
clipped to the joint ranges, the spring cancelled (gain 1). `untrained_settings` lists every entry
outside that; `robot check` and `robot run` refuse such a bundle unless --accept-untrained-gains, and
`robot sim` says so before it runs.

| entry | trained when |
|---|---|
| control.kp[i], control.kd[i] | within [trained.kp_low[i], kp_high[i]] (kd likewise) |
| control.torque_limit, control.rate_hz, spring.gain | equal to the trained value |
| action.scale[i] | equal to trained.action_scale[i] |
| action.lower[i], action.upper[i] | within [trained.action_lower[i], action_upper[i]] (a narrower bound is a legitimate tighter limit) |
"""

from __future__ import annotations

import dataclasses

from robot.deploy_config import DeployConfig
from robot.observation import ACTUATOR_NAMES, JOINTS as JOINT_NAMES, LEGS

_TOL = 1e-6


@dataclasses.dataclass(frozen=True)
class Untrained:
    """One setting outside its trained range (index None for a scalar)."""

    entry: str
    index: int | None
    value: float
    low: float
    high: float

    @property
    def where(self) -> str:
        return self.entry if self.index is None else f"{self.entry}[{self.index}] ({ACTUATOR_NAMES[self.index]})"

    def __str__(self) -> str:
        trained = f"{self.low:g}" if self.low == self.high else f"[{self.low:g}, {self.high:g}]"
        return f"{self.where} = {self.value:g}, trained {trained}"


NO_RECORD = ("deploy.toml has no [trained] table, so nothing says what the policy was trained with "
             "(bundles written before it existed): re-run `dogger bundle`")


def untrained_settings(config: DeployConfig) -> list[Untrained] | None:
    """Every setting outside what the policy was trained with; None when the bundle records nothing."""
    t = config.trained
    if t is None:
        return None
    out: list[Untrained] = []

    def within(entry: str, index: int | None, value: float, low: float, high: float) -> None:
        if not low - _TOL <= value <= high + _TOL:
            out.append(Untrained(entry, index, value, low, high))

    k, a = config.control, config.action
    for i in range(len(ACTUATOR_NAMES)):
        within("control.kp", i, k.kp[i], t.kp_low[i], t.kp_high[i])
    for i in range(len(ACTUATOR_NAMES)):
        within("control.kd", i, k.kd[i], t.kd_low[i], t.kd_high[i])
    within("control.torque_limit", None, k.torque_limit, t.torque_limit, t.torque_limit)
    within("control.rate_hz", None, k.rate_hz, t.rate_hz, t.rate_hz)
    within("spring.gain", None, config.spring.gain, t.spring_gain, t.spring_gain)
    for name, values in (("action.scale", a.scale), ("action.lower", a.lower), ("action.upper", a.upper)):
        for i in range(len(ACTUATOR_NAMES)):
            lo, hi = ((t.action_scale[i], t.action_scale[i]) if name == "action.scale"
                      else (t.action_lower[i], t.action_upper[i]))
            within(name, i, values[i], lo, hi)
    return out


def describe(found: list[Untrained] | None) -> str:
    """One line: every entry, its value and trained range; entries that differ only in the leg are
    named once with the legs (e.g. control.kp = 500 at hip_pitch of FL, FR, RL, RR, trained [37.5, 42.5])."""
    if found is None:
        return NO_RECORD
    groups: dict[tuple, list[int | None]] = {}
    for u in found:
        joint = None if u.index is None else JOINT_NAMES[u.index % len(JOINT_NAMES)]
        groups.setdefault((u.entry, joint, u.value, u.low, u.high), []).append(u.index)
    parts = []
    for (entry, joint, value, low, high), indices in groups.items():
        trained = f"{low:g}" if low == high else f"[{low:g}, {high:g}]"
        if joint is None:
            parts.append(f"{entry} = {value:g}, trained {trained}")
            continue
        legs = ", ".join(LEGS[i // len(JOINT_NAMES)] for i in indices if i is not None)
        at = ",".join(str(i) for i in indices)
        parts.append(f"{entry}[{at}] = {value:g} ({joint} of {legs}), trained {trained}")
    return f"{len(found)} setting(s) outside what the policy was trained with: " + "; ".join(parts)
