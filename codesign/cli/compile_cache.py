"""A persistent JAX compilation cache for every `dogger` command.

The MJX episode, the PPO step and the evaluation programs take 20-60 s each to compile (CPU or
GPU) and are the same program from one command to the next: a rerun `dogger select`, a resumed
study or training, `dogger evaluate` after `select`. JAX keeps compiled programs on disk when
JAX_COMPILATION_CACHE_DIR names a folder (keyed by the program, the jax version and the device, so
another card or version misses and compiles). The folder, in order of precedence:

  JAX_COMPILATION_CACHE_DIR   set by the user: used as it is
  DOGGER_JAX_CACHE            a folder, or `off` for no cache
  $XDG_CACHE_HOME/dogger/jax  (default ~/.cache/dogger/jax); delete it to reclaim the space

Inside the folder (except where JAX_COMPILATION_CACHE_DIR is set) programs go to a subfolder per host
CPU, `host-<12 hex>`, a digest of the CPU's architecture, model name and instruction-set flags. JAX's
own key holds the program, jax version and device kind but not the CPU's features, and an XLA:CPU
program is machine code for the features of the CPU that compiled it. A cache folder reached from
another CPU (a home folder shared between hosts, a cache restored on another CI runner, a VM moved to
other hardware) made XLA reject every entry with a screenful of "Loading XLA:CPU AOT result. Target
machine feature +avx512f is not supported on the host machine ... could lead to SIGILL" lines and
compile again; keyed by the CPU, such a process compiles into its own subfolder instead. (One case
keying cannot cure: on some Intel CPUs XLA records the LLVM tuning flags +prefer-no-gather and
+prefer-no-scatter as compile features and then finds them missing from the host's list, so it
rejects its own entries on the same machine, jax-ml/jax#38445. There DOGGER_JAX_CACHE=off stops
the lines; the programs are compiled either way.)

A folder that cannot be made means no cache, never a failed command.

Set before jax is imported: jax reads JAX_COMPILATION_CACHE_DIR at import, and with a cache folder it
adds an XLA option naming a subfolder to every program's compile options, which are part of the key.
A process that imported jax first compiles without it, under other keys than a process that set the
folder first: its programs and theirs never hit each other (measured in issue 32, where a profiler
that imported jax at start-up made the study's worker processes miss the study process's programs).
"""

from __future__ import annotations

import hashlib
import os
import platform
from collections.abc import MutableMapping
from pathlib import Path

ENV = "JAX_COMPILATION_CACHE_DIR"
CPUINFO = Path("/proc/cpuinfo")


def host_cpu_description(cpuinfo: Path = CPUINFO) -> str:
    """Architecture, CPU model name and sorted instruction-set flags (Linux /proc/cpuinfo; elsewhere
    what `platform` knows)."""
    model, flags = "", ""
    try:
        for line in cpuinfo.read_text(errors="replace").splitlines():
            key, _, value = line.partition(":")
            key = key.strip().lower()
            if key in ("model name", "cpu model", "hardware") and not model:
                model = value.strip()
            elif key in ("flags", "features") and not flags:
                flags = " ".join(sorted(value.split()))
    except OSError:
        pass
    return f"{platform.machine()}\n{model or platform.processor()}\n{flags}"


def host_key(cpuinfo: Path = CPUINFO) -> str:
    """`host-` and 12 hex digits of the host CPU's description."""
    return "host-" + hashlib.sha256(host_cpu_description(cpuinfo).encode()).hexdigest()[:12]


def default_folder(environ: MutableMapping[str, str]) -> Path:
    base = environ.get("XDG_CACHE_HOME") or str(Path(environ.get("HOME") or Path.home()) / ".cache")
    return Path(base) / "dogger" / "jax"


def configure(environ: MutableMapping[str, str] = os.environ, cpuinfo: Path = CPUINFO) -> str | None:
    """Set JAX_COMPILATION_CACHE_DIR in `environ` (before jax is imported) to the host CPU's subfolder;
    the folder used, or None."""
    if environ.get(ENV):
        return environ[ENV]
    choice = environ.get("DOGGER_JAX_CACHE", "")
    if choice.lower() == "off":
        return None
    folder = (Path(choice) if choice else default_folder(environ)) / host_key(cpuinfo)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        about = folder / "host.txt"
        if not about.exists():
            about.write_text(host_cpu_description(cpuinfo) + "\n")
    except OSError:
        return None
    environ[ENV] = str(folder)
    return str(folder)
