"""Loaded by every Python process started with this folder on PYTHONPATH (bench/compile_profile.py):
one line per JAX trace, lowering, XLA compile and persistent-cache hit, into $DOGGER_COMPILE_LOG, with
the pytest test that was running (PYTEST_CURRENT_TEST, inherited by the processes a test starts).

Also one line per persistent-cache lookup of a program with its key (`key miss`, `key hit`), read from
JAX's own debug messages (jax._src.compiler): the same key missed in two processes is a program
compiled twice. A logger filter records them and drops them again, so no handler prints them."""

import logging
import os
import re
import time

_LOG = os.environ.get("DOGGER_COMPILE_LOG")
_KEYED = re.compile(r"(PERSISTENT COMPILATION CACHE MISS|Persistent compilation cache hit) for '(.+?)' with key '(.+?)'")


def _write(event: str, name: str, seconds: float) -> None:
    test = os.environ.get("PYTEST_CURRENT_TEST", "-")
    with open(_LOG, "a") as f:
        f.write(f"{os.getpid()}\t{time.time():.1f}\t{test}\t{event}\t{name}\t{seconds:.3f}\n")


class _KeyFilter(logging.Filter):
    """Records the cache-key messages; passes on only what the logger passed before (WARNING and up,
    unless someone lowers its level again)."""

    def __init__(self, level: int) -> None:
        super().__init__()
        self.level = level

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno == logging.DEBUG:
            m = _KEYED.match(record.getMessage())
            if m:
                _write("key miss" if m.group(1).startswith("PERSISTENT") else "key hit", f"{m.group(2)}|{m.group(3)}", 0.0)
        return record.levelno >= self.level


if _LOG:
    try:
        from jax import monitoring
    except ImportError:  # a process of the suite without jax (a tool's own Python): nothing to log
        monitoring = None

    if monitoring is not None:
        monitoring.register_event_duration_secs_listener(
            lambda event, duration, **kw: _write(event, str(kw.get("fun_name", "")), duration))
        monitoring.register_event_listener(
            lambda event, **kw: _write(event, "", 0.0) if event.endswith(("cache_hits", "cache_misses")) else None)
        compiler_log = logging.getLogger("jax._src.compiler")
        compiler_log.addFilter(_KeyFilter(compiler_log.getEffectiveLevel()))
        compiler_log.setLevel(logging.DEBUG)
