"""Optuna storages from URLs, opened (and checked) before any work is done.

Accepted URLs:
  * `sqlite:///relative/study.db`, `sqlite:////absolute/study.db` — the default; one process, or a
    few on one machine (SQLite has no row locks: busy waits up to 60 s, then retries).
  * `postgresql://user:pass@host:5432/db` (the pinned psycopg2 driver; any SQLAlchemy RDB URL:
    postgresql+DRIVER, mysql) —
    workers on several machines. Heartbeats are on: a trial whose worker stops beating for
    `grace_period` seconds is failed by the next worker that looks.
  * `journal:///absolute/study.log`, `journal://relative/study.log` — Optuna's JournalStorage on a
    file (`JournalFileBackend`), the recommended storage for several processes on one machine.
  * `memory://` — in-process only, lost at exit (demos).
The parent directory of a SQLite or journal file is created when missing.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import threading
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import optuna
from optuna.storages import BaseStorage, InMemoryStorage, JournalStorage, RDBStorage
from optuna.storages.journal import JournalFileBackend

from codesign.selection.errors import StorageError

log = logging.getLogger(__name__)

RDB_SCHEMES = ("sqlite", "postgresql", "mysql")
SCHEMES = RDB_SCHEMES + ("journal", "memory")
DEFAULT_HEARTBEAT_S = 10
DEFAULT_GRACE_S = 60
SQLITE_BUSY_TIMEOUT_S = 60
CONNECT_TIMEOUT_S = 10
OPEN_ATTEMPTS = 5

StaleCallback = Callable[["optuna.Study", "optuna.trial.FrozenTrial"], None]


@dataclasses.dataclass
class StorageHandle:
    """An opened storage and what the selection loop needs to know about it.

    Attributes:
      storage: the Optuna storage.
      url: the URL with any password hidden, for messages.
      kind: "sqlite", "rdb", "journal", "memory" or "object" (a storage passed in directly).
      heartbeat_interval: seconds between heartbeats, or None when the storage has none.
    """

    storage: BaseStorage
    url: str
    kind: str
    heartbeat_interval: int | None = None

    @property
    def one_machine(self) -> bool:
        """True for a SQLite file without heartbeats: one machine uses it at a time (SQLite's locks
        do not hold across a network filesystem), so a trial RUNNING for a worker of another
        machine was running when the file was copied here, and no one will finish it."""
        return self.kind == "sqlite" and self.heartbeat_interval is None

    @contextlib.contextmanager
    def heartbeat(self, trial_ids: Sequence[int]) -> Iterator[None]:
        """Beat for `trial_ids` while the block runs (a no-op without heartbeats)."""
        if self.heartbeat_interval is None or not trial_ids:
            yield
            return
        stop = threading.Event()
        storage = self.storage

        def beat() -> None:
            while True:
                for trial_id in trial_ids:
                    try:
                        storage.record_heartbeat(trial_id)  # type: ignore[attr-defined]
                    except Exception as exc:  # a lost beat is retried at the next interval
                        log.warning("heartbeat for trial id %s failed: %s", trial_id, exc)
                if stop.wait(self.heartbeat_interval):
                    return

        thread = threading.Thread(target=beat, name="dogger-heartbeat", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()


def redact(url: str) -> str:
    """The URL with its password replaced by ***."""
    try:
        from sqlalchemy.engine import make_url

        return make_url(url).render_as_string(hide_password=True)
    except Exception:
        return url


def _scheme(url: str) -> str:
    head = url.split("://", 1)[0] if "://" in url else ""
    return head.split("+", 1)[0].lower()


def _make_parent(path: Path, url: str) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StorageError(
            f"cannot open storage {url}: cannot create {path.parent}: {exc.strerror}"
        ) from None


def _tune_sqlite(storage: RDBStorage) -> None:
    """WAL journal and synchronous=NORMAL on every connection of this storage's engine.

    Commits then cost no fsync each (5x faster asks and tells here); a killed process still loses
    no committed transaction, only a power cut can lose the last ones. WAL also lets readers run
    beside a writer, which several local workers need.
    """
    from sqlalchemy import event

    def on_connect(dbapi_connection, _record) -> None:
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.close()

    event.listen(storage.engine, "connect", on_connect)
    storage.engine.dispose()  # connections opened before the listener reconnect with it


def _open_rdb(
    url: str,
    scheme: str,
    heartbeat_interval: int | None,
    grace_period: int | None,
    callback: StaleCallback | None,
) -> StorageHandle:
    shown = redact(url)
    if scheme == "sqlite":
        db = url.split(":///", 1)[1] if ":///" in url else ""
        if db and db != ":memory:":
            _make_parent(Path(db), shown)
        engine_kwargs = {"connect_args": {"timeout": SQLITE_BUSY_TIMEOUT_S}}
        kind = "sqlite"
    else:
        engine_kwargs = (
            {"connect_args": {"connect_timeout": CONNECT_TIMEOUT_S}} if scheme == "postgresql" else {}
        )
        kind = "rdb"
        heartbeat_interval = DEFAULT_HEARTBEAT_S if heartbeat_interval is None else heartbeat_interval
        grace_period = DEFAULT_GRACE_S if grace_period is None else grace_period
    for attempt in range(OPEN_ATTEMPTS):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
                storage = RDBStorage(
                    url,
                    engine_kwargs=engine_kwargs,
                    heartbeat_interval=heartbeat_interval,
                    grace_period=grace_period if heartbeat_interval else None,
                    heartbeat_stale_trial_callback=callback if heartbeat_interval else None,
                )
            if kind == "sqlite":
                _tune_sqlite(storage)
            storage.get_all_studies()
            return StorageHandle(storage, shown, kind, heartbeat_interval)
        except Exception as exc:  # SQLAlchemy/driver errors of every kind: one clear refusal
            if attempt + 1 < OPEN_ATTEMPTS and _is_creation_race(exc):
                log.info("storage %s was being created by another worker; retrying", shown)
                time.sleep(0.2 * (attempt + 1))
                continue
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise StorageError(f"cannot open storage {shown}: {type(exc).__name__}: {reason}") from None
    raise AssertionError("unreachable")  # pragma: no cover


def _is_creation_race(exc: Exception) -> bool:
    """Two workers creating Optuna's tables in a fresh database at once collide; the loser retries."""
    text = str(exc).lower()
    races = ("already exists", "database is locked", "duplicate key", "unique constraint failed")
    return any(word in text for word in races)


def _open_journal(url: str) -> StorageHandle:
    rest = url[len("journal://") :]
    if not rest or rest == "/":
        raise StorageError(
            f"journal URL {url!r} names no file; write journal:///abs/path.log or journal://rel.log"
        )
    path = Path(rest)
    _make_parent(path, url)
    try:
        storage = JournalStorage(JournalFileBackend(str(path)))
        storage.get_all_studies()
    except Exception as exc:
        raise StorageError(f"cannot open storage {url}: {type(exc).__name__}: {exc}") from None
    return StorageHandle(storage, url, "journal", None)


def open_storage(
    url: str | BaseStorage,
    *,
    heartbeat_interval: int | None = None,
    grace_period: int | None = None,
    stale_callback: StaleCallback | None = None,
) -> StorageHandle:
    """Open an Optuna storage from a URL (see the module docstring) and check that it answers.

    Args:
      url: a storage URL, or an Optuna storage object (used as is).
      heartbeat_interval: seconds between heartbeats; for non-SQLite RDB URLs the default is 10 s.
        SQLite has none unless given (its workers are on one machine and are checked by pid).
      grace_period: seconds without a heartbeat after which a RUNNING trial is stale (default 60).
      stale_callback: called for each trial failed for a stale heartbeat (e.g. to retry it).

    Raises:
      StorageError: unknown scheme, or a storage that cannot be opened; the message hides passwords.
    """
    if isinstance(url, BaseStorage):
        return StorageHandle(url, type(url).__name__, "object", None)
    if not isinstance(url, str) or not url.strip():
        raise StorageError(f"storage URL must be a non-empty string, got {url!r}")
    url = url.strip()
    scheme = _scheme(url)
    if scheme not in SCHEMES:
        hint = (
            f"; did you mean sqlite:///{url}?"
            if "://" not in url and url.endswith((".db", ".sqlite"))
            else ""
        )
        raise StorageError(
            f"storage URL {redact(url)!r} has an unknown scheme {scheme or '(none)'!r}; allowed: "
            f"sqlite:///path.db, postgresql+psycopg2://user@host/db, mysql://..., journal:///path.log, "
            f"memory://{hint}"
        )
    if scheme == "journal":
        return _open_journal(url)
    if scheme == "memory":
        return StorageHandle(InMemoryStorage(), "memory://", "memory", None)
    return _open_rdb(_with_shipped_driver(url), scheme, heartbeat_interval, grace_period, stale_callback)


def _with_shipped_driver(url: str) -> str:
    """`postgresql://...` (no driver named) with the driver this package pins, psycopg2.

    SQLAlchemy 2.1 made psycopg 3 the default PostgreSQL driver, which is not installed here, so
    the bare URL would fail with "Failed to import DB access module" before connecting.
    """
    head, sep, rest = url.partition("://")
    return f"postgresql+psycopg2://{rest}" if sep and head.lower() == "postgresql" else url
