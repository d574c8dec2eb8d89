"""Loaded by every Python process started with this folder on PYTHONPATH (bench/compile_profile.py):
one line per JAX trace, lowering, XLA compile and persistent-cache hit, into $DOGGER_COMPILE_LOG, with
the pytest test that was running (PYTEST_CURRENT_TEST, inherited by the processes a test starts).

Also one line per persistent-cache lookup of a program with its key and the hashes of the key's parts
(`key miss`, `key hit`), read from JAX's own debug messages (jax._src.compiler, jax._src.cache_key):
the same key missed in two processes is a program compiled twice, and two keys of one program show
which part differs. A logger filter records them and drops them again, so no handler prints them."""

import importlib.abc
import importlib.machinery
import logging
import os
import re
import sys
import time

_LOG = os.environ.get("DOGGER_COMPILE_LOG")
_KEYED = re.compile(r"(PERSISTENT COMPILATION CACHE MISS|Persistent compilation cache hit) for '(.+?)' with key '(.+?)'")
_PART = re.compile(r"get_cache_key hash of serialized (.+): ([0-9a-f]+)$")
_parts: dict[str, str] = {}  # the key's parts (computation, XLA flags, compile options, ...) as JAX logs them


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
            text = record.getMessage()
            part = _PART.match(text)
            if part:
                _parts[part.group(1)] = part.group(2)[:8]
            m = _KEYED.match(text)
            if m:
                parts = ",".join(f"{k}={v}" for k, v in _parts.items())
                _write("key miss" if m.group(1).startswith("PERSISTENT") else "key hit",
                       f"{m.group(2)}|{m.group(3)}|{parts}", 0.0)
                _parts.clear()
        return record.levelno >= self.level


def _install() -> None:
    from jax import monitoring

    monitoring.register_event_duration_secs_listener(
        lambda event, duration, **kw: _write(event, str(kw.get("fun_name", "")), duration))
    monitoring.register_event_listener(
        lambda event, **kw: _write(event, "", 0.0) if event.endswith(("cache_hits", "cache_misses")) else None)
    for name in ("jax._src.compiler", "jax._src.cache_key"):
        logger = logging.getLogger(name)
        logger.addFilter(_KeyFilter(logger.getEffectiveLevel()))
        logger.setLevel(logging.DEBUG)


class _AfterJax(importlib.abc.MetaPathFinder):
    """Installs the listeners right after the process imports jax, not before: importing jax here
    would fix its config from the environment as it is at start-up, before pytest's conftest sets
    JAX_COMPILATION_CACHE_DIR, and the processes measured would then compile other programs (without
    the cache's XLA options) than the ones they run unmeasured."""

    def find_spec(self, name, path, target=None):
        if name != "jax":
            return None
        sys.meta_path.remove(self)
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return spec
        run = spec.loader.exec_module

        def exec_module(module):
            run(module)
            _install()

        spec.loader.exec_module = exec_module
        return spec


if _LOG:
    sys.meta_path.insert(0, _AfterJax())
