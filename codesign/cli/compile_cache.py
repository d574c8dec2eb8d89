"""A persistent JAX compilation cache for every `dogger` command.

The MJX episode, the PPO step and the evaluation programs take 20-60 s each to compile (CPU or
GPU) and are the same program from one command to the next: a rerun `dogger select`, a resumed
study or training, `dogger evaluate` after `select`. JAX keeps compiled programs on disk when
JAX_COMPILATION_CACHE_DIR names a folder (keyed by the program, the jax version and the device, so
another card or version misses and compiles). The folder, in order of precedence:

  JAX_COMPILATION_CACHE_DIR   set by the user: used as it is
  DOGGER_JAX_CACHE            a folder, or `off` for no cache
  $XDG_CACHE_HOME/dogger/jax  (default ~/.cache/dogger/jax); delete it to reclaim the space

A folder that cannot be made means no cache, never a failed command.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

ENV = "JAX_COMPILATION_CACHE_DIR"


def default_folder(environ: MutableMapping[str, str]) -> Path:
    base = environ.get("XDG_CACHE_HOME") or str(Path(environ.get("HOME") or Path.home()) / ".cache")
    return Path(base) / "dogger" / "jax"


def configure(environ: MutableMapping[str, str] = os.environ) -> str | None:
    """Set JAX_COMPILATION_CACHE_DIR in `environ` (before jax is imported); the folder used, or None."""
    if environ.get(ENV):
        return environ[ENV]
    choice = environ.get("DOGGER_JAX_CACHE", "")
    if choice.lower() == "off":
        return None
    folder = Path(choice) if choice else default_folder(environ)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    environ[ENV] = str(folder)
    return str(folder)
