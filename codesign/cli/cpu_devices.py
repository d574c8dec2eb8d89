"""CPU cores as JAX devices, for processes that evaluate designs.

JAX gives a CPU one device, and an MJX episode of a round of designs keeps about one core of it
busy. XLA's `--xla_force_host_platform_device_count=N` makes N CPU devices instead, and
`codesign.rollout` then splits each batch of designs over them (2.1x on 2 cores for 20 designs,
docs/selection.md). XLA reads the flag when JAX starts its CPU backend, so it is set first thing.
Only for processes that do not train: PPO spreads over every local device (`num_devices = 0`),
and N CPU devices would change what batch sizes its config allows. A GPU machine is unaffected:
its episodes run on the GPU, the default device.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping

FLAG = "--xla_force_host_platform_device_count"


def cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def split_cpu(count: int, environ: MutableMapping[str, str] = os.environ) -> int:
    """Ask XLA for `count` CPU devices (before jax starts), unless XLA_FLAGS already names a count:
    that one stays. The count in force."""
    flags = environ.get("XLA_FLAGS", "").split()
    given = [f for f in flags if f.startswith(FLAG + "=")]
    if given:
        return int(given[-1].split("=", 1)[1])
    if count > 1:
        environ["XLA_FLAGS"] = " ".join([*flags, f"{FLAG}={count}"])
    return max(count, 1)
