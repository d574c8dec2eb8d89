"""Loaded by every Python process started with this folder on PYTHONPATH (bench/compile_profile.py):
one line per JAX trace, lowering, XLA compile and persistent-cache hit, into $DOGGER_COMPILE_LOG, with
the pytest test that was running (PYTEST_CURRENT_TEST, inherited by the processes a test starts)."""

import os
import time

_LOG = os.environ.get("DOGGER_COMPILE_LOG")
if _LOG:
    try:
        from jax import monitoring
    except ImportError:  # a process of the suite without jax (a tool's own Python): nothing to log
        monitoring = None

    def _write(event: str, name: str, seconds: float) -> None:
        test = os.environ.get("PYTEST_CURRENT_TEST", "-")
        with open(_LOG, "a") as f:
            f.write(f"{os.getpid()}\t{time.time():.1f}\t{test}\t{event}\t{name}\t{seconds:.3f}\n")

    if monitoring is not None:
        monitoring.register_event_duration_secs_listener(
            lambda event, duration, **kw: _write(event, str(kw.get("fun_name", "")), duration))
        monitoring.register_event_listener(
            lambda event, **kw: _write(event, "", 0.0) if event.endswith(("cache_hits", "cache_misses")) else None)
