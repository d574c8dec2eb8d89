"""Clocks for the control loop: real time on the robot, simulated time against the emulator.

A `SimClock` advances only when the loop sleeps; each advance first runs its listeners (the emulator's
physics, the emulated power board) for the elapsed time, then any events scheduled up to the new
time (tests use them to inject faults at a given simulated time).
"""

from __future__ import annotations

import heapq
import itertools
import time
from typing import Callable, Protocol


class Clock(Protocol):
    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...

    @property
    def simulated(self) -> bool: ...


class RealClock:
    """time.monotonic and time.sleep."""

    simulated = False

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        delay = t - time.monotonic()
        if delay > 0:
            time.sleep(delay)


class SimClock:
    """Simulated time.

    Args:
      start: the initial time, s.
    """

    simulated = True

    def __init__(self, start: float = 0.0) -> None:
        self.t = float(start)
        self._listeners: list[Callable[[float], None]] = []
        self._events: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()

    def now(self) -> float:
        return self.t

    def add_listener(self, fn: Callable[[float], None]) -> None:
        """`fn(dt)` runs on every advance, in the order added."""
        self._listeners.append(fn)

    def at(self, t: float, fn: Callable[[], None]) -> None:
        """Run `fn()` once, when the clock reaches `t`."""
        heapq.heappush(self._events, (t, next(self._seq), fn))

    def sleep_until(self, t: float) -> None:
        if t > self.t:
            dt = t - self.t
            for fn in self._listeners:
                fn(dt)
            self.t = t
        while self._events and self._events[0][0] <= self.t + 1e-12:
            heapq.heappop(self._events)[2]()
