"""Telemetry: samples at 25 Hz, queued, sent in batches every 2.5 s (thesis App. B-A).

The control loop offers a sample every period; `Telemetry` keeps one every 1/rate s of control time
and, every `batch_s`, hands the queued batch to its sinks and clears the queue. A `TcpTelemetrySink`
ships batches to connected TCP clients as JSON lines from its own thread, so a slow client never
stalls the loop; `FileSink` appends JSON lines to a file; `MemorySink` keeps them for tests.
"""

from __future__ import annotations

import json
import logging
import queue
import socket
import threading
from pathlib import Path
from typing import Any, Protocol, Sequence

from robot.tcp import accept_while

log = logging.getLogger(__name__)


class Sink(Protocol):
    def send(self, batch: list[dict[str, Any]]) -> None: ...

    def close(self) -> None: ...


def _json_line(sample: dict[str, Any]) -> bytes:
    return (json.dumps(sample, separators=(",", ":"), allow_nan=True) + "\n").encode()


class MemorySink:
    """Keeps every batch (tests, the sim report)."""

    def __init__(self) -> None:
        self.batches: list[list[dict[str, Any]]] = []

    def send(self, batch: list[dict[str, Any]]) -> None:
        self.batches.append(list(batch))

    def close(self) -> None:
        pass

    @property
    def samples(self) -> list[dict[str, Any]]:
        return [s for b in self.batches for s in b]


class FileSink:
    """Appends batches to a JSON-lines file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fh = self.path.open("ab")

    def send(self, batch: list[dict[str, Any]]) -> None:
        self._fh.write(b"".join(_json_line(s) for s in batch))
        self._fh.flush()

    def close(self) -> None:
        self._fh.close()


class TcpTelemetrySink:
    """A TCP server; every connected client receives each batch as JSON lines."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0) -> None:
        self._server = socket.create_server((host, port))
        self._server.settimeout(0.2)
        self.port = self._server.getsockname()[1]
        self._clients: list[socket.socket] = []
        self._lock = threading.Lock()
        self._queue: queue.Queue[list[dict[str, Any]] | None] = queue.Queue()
        self._running = threading.Event()
        self._running.set()
        self.sent_batches = 0
        self._threads = [threading.Thread(target=self._accept_loop, name="telemetry-accept", daemon=True),
                         threading.Thread(target=self._send_loop, name="telemetry-send", daemon=True)]
        for t in self._threads:
            t.start()

    def _accept_loop(self) -> None:
        accept_while(self._server, self._running, self._add_client)

    def _add_client(self, conn: socket.socket, addr: tuple) -> None:
        conn.settimeout(1.0)
        log.info("telemetry client %s connected", addr)
        with self._lock:
            self._clients.append(conn)

    def _send_loop(self) -> None:
        while True:
            batch = self._queue.get()
            if batch is None:
                return
            data = b"".join(_json_line(s) for s in batch)
            with self._lock:
                clients = list(self._clients)
            for c in clients:
                try:
                    c.sendall(data)
                except OSError as exc:
                    log.info("telemetry client dropped: %s", exc)
                    with self._lock:
                        self._clients.remove(c)
                    c.close()
            self.sent_batches += 1

    @property
    def client_count(self) -> int:
        with self._lock:
            return len(self._clients)

    def send(self, batch: list[dict[str, Any]]) -> None:
        self._queue.put(list(batch))

    def close(self) -> None:
        self._running.clear()
        self._queue.put(None)
        for t in self._threads:
            t.join(timeout=2.0)
        self._server.close()
        with self._lock:
            for c in self._clients:
                c.close()
            self._clients.clear()


class Telemetry:
    """Rate limiter and batcher in control time.

    Args:
      sinks: where batches go.
      rate_hz: samples kept per second (25).
      batch_s: seconds between batches (2.5).
    """

    def __init__(self, sinks: Sequence[Sink], rate_hz: float = 25.0, batch_s: float = 2.5) -> None:
        if rate_hz <= 0 or batch_s <= 0:
            raise ValueError("telemetry rate and batch period must be positive")
        self.sinks = list(sinks)
        self.period = 1.0 / rate_hz
        self.batch_s = batch_s
        self.queue: list[dict[str, Any]] = []
        self._next_sample: float | None = None
        self._next_batch: float | None = None
        self.samples_taken = 0

    def wants_sample(self, now: float) -> bool:
        """True when a sample is due at `now` (so the loop builds it only then)."""
        return self._next_sample is None or now >= self._next_sample - 1e-9

    def offer(self, now: float, sample: dict[str, Any]) -> None:
        """Queue `sample` if one is due; send the batch if `batch_s` has passed."""
        if self._next_batch is None:
            self._next_batch = now + self.batch_s
        if self.wants_sample(now):
            self.queue.append(sample)
            self.samples_taken += 1
            base = now if self._next_sample is None else self._next_sample
            self._next_sample = max(base + self.period, now)
        if now >= self._next_batch - 1e-9:
            self.flush()
            self._next_batch += self.batch_s

    def flush(self) -> None:
        """Hand the queued batch to every sink and clear the queue."""
        if not self.queue:
            return
        batch, self.queue = self.queue, []
        for s in self.sinks:
            try:
                s.send(batch)
            except OSError as exc:
                log.warning("telemetry sink %s failed: %s", type(s).__name__, exc)

    def close(self) -> None:
        self.flush()
        for s in self.sinks:
            s.close()
