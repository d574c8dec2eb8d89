"""Velocity commands: from a TCP client (JSON lines) or from a schedule file (TOML).

A command is ``{"vx": .., "vy": .., "yaw": ..}`` (m/s, m/s, rad/s). Every command is checked against
the bundle's bounds; a malformed or out-of-bound message is refused (counted and logged) and the last
good command stays in force. A TCP stream that sends no valid message for `timeout_s` is lost:
`CommandSource.current` raises `CommandLost` and the runtime damps the motors.

Schedule file::

    [[schedule]]          # also accepted: [[command]]
    t = 0.0               # seconds from the start; entries in increasing t
    vx = 0.5
    vy = 0.0
    yaw = 0.0

The command at time t is the last entry with ``entry.t <= t``; the schedule ends `hold_s` after the
last entry (default 0: the last entry's t is the end time, its command a final "stop" marker).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import socket
import threading
import tomllib
from pathlib import Path
from typing import Any, Mapping, Protocol, Sequence

from robot.errors import CommandError, CommandLost
from robot.tcp import accept_while

log = logging.getLogger(__name__)

FIELDS = ("vx", "vy", "yaw")
MAX_LINE_BYTES = 1024


@dataclasses.dataclass(frozen=True)
class VelocityCommand:
    vx: float = 0.0
    vy: float = 0.0
    yaw: float = 0.0

    def as_tuple(self) -> tuple[float, float, float]:
        return (self.vx, self.vy, self.yaw)


@dataclasses.dataclass(frozen=True)
class CommandBounds:
    """Inclusive bounds per field (Tab. VII defaults)."""

    vx: tuple[float, float] = (-0.6, 0.6)
    vy: tuple[float, float] = (-0.8, 0.6)
    yaw: tuple[float, float] = (-1.0, 1.0)

    def __post_init__(self) -> None:
        for name in FIELDS:
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and lo <= 0.0 <= hi):
                raise ValueError(f"command bounds {name} = [{lo}, {hi}] must be finite and contain 0")


def validate_command(data: Any, bounds: CommandBounds, where: str = "command") -> VelocityCommand:
    """A `VelocityCommand` from a mapping, or CommandError naming the field and the bound."""
    if not isinstance(data, Mapping):
        raise CommandError(f"{where}: expected an object with keys vx, vy, yaw, got {type(data).__name__}")
    unknown = sorted(set(data) - set(FIELDS))
    if unknown:
        raise CommandError(f"{where}: unknown key(s) {', '.join(map(str, unknown))}; keys: vx, vy, yaw")
    values = {}
    for name in FIELDS:
        if name not in data:
            raise CommandError(f"{where}: missing {name}")
        v = data[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise CommandError(f"{where}: {name} must be a finite number, got {v!r}")
        lo, hi = getattr(bounds, name)
        if not lo <= v <= hi:
            raise CommandError(f"{where}: {name} = {v} outside [{lo}, {hi}]")
        values[name] = float(v)
    return VelocityCommand(**values)


def parse_line(line: bytes | str, bounds: CommandBounds) -> VelocityCommand:
    """One JSON line of the TCP protocol."""
    if isinstance(line, bytes):
        if len(line) > MAX_LINE_BYTES:
            raise CommandError(f"message longer than {MAX_LINE_BYTES} bytes")
        try:
            line = line.decode("utf-8")
        except UnicodeDecodeError:
            raise CommandError("message is not UTF-8") from None
    try:
        data = json.loads(line)
    except json.JSONDecodeError as exc:
        raise CommandError(f"message is not JSON: {exc.msg}") from None
    return validate_command(data, bounds, "message")


class CommandSource(Protocol):
    """What the runtime asks each control period."""

    def current(self, now: float) -> VelocityCommand:
        """The command in force at `now`; CommandLost when the stream is lost."""

    def finished(self, now: float) -> bool:
        """True when a schedule has run out (a stream never finishes)."""


# ----- schedule ----------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class ScheduleEntry:
    t: float
    command: VelocityCommand


class ScheduleSource:
    """Piecewise-constant commands from a list of entries; time counts from `start(now)`."""

    def __init__(self, entries: Sequence[ScheduleEntry], hold_s: float = 0.0) -> None:
        if not entries:
            raise CommandError("schedule has no entries")
        self.entries = tuple(entries)
        self.end_s = self.entries[-1].t + hold_s
        self._t0: float | None = None

    @classmethod
    def from_toml(cls, text: str, bounds: CommandBounds, source: str = "schedule") -> "ScheduleSource":
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise CommandError(f"{source}: malformed TOML: {exc}") from None
        key = "schedule" if "schedule" in data else "command"
        rows = data.get(key)
        if not isinstance(rows, list) or not rows:
            raise CommandError(f"{source}: needs a [[schedule]] (or [[command]]) array of {{t, vx, vy, yaw}}")
        hold = data.get("hold_s", 0.0)
        if isinstance(hold, bool) or not isinstance(hold, (int, float)) or not hold >= 0:
            raise CommandError(f"{source}: hold_s must be a number >= 0")
        entries, last_t = [], -math.inf
        for i, row in enumerate(rows):
            where = f"{source}: {key}[{i}]"
            if not isinstance(row, dict):
                raise CommandError(f"{where}: must be a table")
            t = row.get("t")
            if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t < 0:
                raise CommandError(f"{where}: t must be a number >= 0, got {t!r}")
            if t <= last_t:
                raise CommandError(f"{where}: t = {t} does not increase")
            last_t = t
            cmd = validate_command({k: v for k, v in row.items() if k != "t"}, bounds, where)
            entries.append(ScheduleEntry(float(t), cmd))
        return cls(entries, float(hold))

    @classmethod
    def from_steps(cls, commands: Any, dt: float, bounds: CommandBounds,
                   source: str = "schedule") -> "ScheduleSource":
        """From one command per control step (an (N, 3) array of vx, vy, yaw, e.g. a codesign task's
        `Task.commands(seed)`); runs of equal commands become one entry, the end is N·dt."""
        rows = [tuple(float(v) for v in row) for row in commands]
        if not rows or any(len(r) != 3 for r in rows):
            raise CommandError(f"{source}: needs a non-empty list of (vx, vy, yaw) steps")
        if not dt > 0:
            raise CommandError(f"{source}: step dt must be positive, got {dt}")
        entries: list[ScheduleEntry] = []
        for i, row in enumerate(rows):
            if entries and row == entries[-1].command.as_tuple():
                continue
            cmd = validate_command(dict(zip(FIELDS, row)), bounds, f"{source}: step {i}")
            entries.append(ScheduleEntry(i * dt, cmd))
        return cls(entries, hold_s=len(rows) * dt - entries[-1].t)

    @classmethod
    def from_file(cls, path: str | Path, bounds: CommandBounds) -> "ScheduleSource":
        p = Path(path)
        try:
            text = p.read_text()
        except OSError as exc:
            raise CommandError(f"schedule {p}: {exc.strerror}") from None
        return cls.from_toml(text, bounds, str(p))

    def start(self, now: float) -> None:
        self._t0 = now

    def _elapsed(self, now: float) -> float:
        if self._t0 is None:
            self._t0 = now
        return now - self._t0

    def current(self, now: float) -> VelocityCommand:
        t = self._elapsed(now)
        cmd = VelocityCommand()
        for e in self.entries:
            if e.t > t:
                break
            cmd = e.command
        return cmd

    def finished(self, now: float) -> bool:
        return self._elapsed(now) >= self.end_s - 1e-9  # the loop's time is a sum of periods


# ----- TCP -----------------------------------------------------------------------------
class TcpCommandSource:
    """A TCP server taking JSON-line commands from one client at a time.

    Args:
      bounds: command bounds from the bundle.
      timeout_s: the stream is lost when no valid message came for this long.
      clock: the runtime's clock (``now()``), so timeouts follow simulated time in tests.
      host: bind address (the robot: "0.0.0.0"; tests: "127.0.0.1").
      port: 0 picks a free port (see `port`).
      first_message_s: how long to wait for the first message before the stream counts as lost.
    """

    def __init__(self, bounds: CommandBounds, timeout_s: float, clock: Any, *, host: str = "127.0.0.1",
                 port: int = 0, first_message_s: float = 30.0) -> None:
        self.bounds, self.timeout_s, self.clock = bounds, timeout_s, clock
        self.first_message_s = first_message_s
        self.accepted = 0
        self.refused = 0
        self.last_error = ""
        self._command = VelocityCommand()
        self._last_valid: float | None = None
        self._t0 = clock.now()
        self._lock = threading.Lock()
        self._server = socket.create_server((host, port))
        self._server.settimeout(0.2)
        self.port = self._server.getsockname()[1]
        self._running = threading.Event()
        self._running.set()
        self._thread = threading.Thread(target=self._accept_loop, name="tcp-commands", daemon=True)
        self._thread.start()

    def _accept_loop(self) -> None:
        accept_while(self._server, self._running, self._serve_client)

    def _serve_client(self, conn: socket.socket, addr: tuple) -> None:
        log.info("command client %s connected", addr)
        with conn:
            self._serve(conn)
        log.info("command client %s gone", addr)

    def _serve(self, conn: socket.socket) -> None:
        conn.settimeout(0.2)
        buf = b""
        while self._running.is_set():
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            *lines, buf = buf.split(b"\n")
            for line in lines:
                self.submit(line)
            if len(buf) > MAX_LINE_BYTES:
                self.submit(buf)
                buf = b""

    def submit(self, line: bytes) -> bool:
        """Handle one raw line (also used directly by tests); True when accepted."""
        if not line.strip():
            return False
        try:
            cmd = parse_line(line.strip(), self.bounds)
        except CommandError as exc:
            with self._lock:
                self.refused += 1
                self.last_error = str(exc)
            log.warning("refused command (%d so far): %s", self.refused, exc)
            return False
        with self._lock:
            self._command = cmd
            self._last_valid = self.clock.now()
            self.accepted += 1
        return True

    def current(self, now: float) -> VelocityCommand:
        with self._lock:
            last, cmd = self._last_valid, self._command
        if last is None:
            if now - self._t0 > self.first_message_s:
                raise CommandLost(f"no command within {self.first_message_s:.1f} s of start")
            return VelocityCommand()
        if now - last > self.timeout_s:
            raise CommandLost(f"no valid command for {now - last:.2f} s (timeout {self.timeout_s:.2f} s)")
        return cmd

    def finished(self, now: float) -> bool:
        return False

    def close(self) -> None:
        self._running.clear()
        self._server.close()
        self._thread.join(timeout=1.0)
