"""Suite-wide set-up: one JAX compilation cache for the whole run; xdist workers' terminal size.

Many tests compile the same XLA programs (the smoke trainer's step, the evaluation episode) from
fresh closures, in this process and in the worker processes they start; JAX's persistent cache
keys on the program, so the second compile of each is a disk read. The cache lives in a temporary
folder for this run only (removed at the end), so no run sees another's programs.

`make test` runs the suite on two pytest-xdist workers, which start with COLUMNS=80 set; rich
fixes a console's width from COLUMNS when the console is made (at import), so the CLI tests that
ask for wide output (`env={"COLUMNS": ...}`) would get 80 there and nowhere else. The workers drop it.
"""

from __future__ import annotations

import os
import shutil
import tempfile

_OWN_CACHE: str | None = None


def pytest_configure(config) -> None:
    global _OWN_CACHE
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ.pop("COLUMNS", None)
        os.environ.pop("LINES", None)
    if "JAX_COMPILATION_CACHE_DIR" not in os.environ:  # before any test module imports jax
        _OWN_CACHE = tempfile.mkdtemp(prefix="dogger-jax-cache-")
        os.environ["JAX_COMPILATION_CACHE_DIR"] = _OWN_CACHE
        os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "2")


def pytest_unconfigure(config) -> None:
    if _OWN_CACHE:
        shutil.rmtree(_OWN_CACHE, ignore_errors=True)


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def packaged_d1n(tmp_path_factory):
    """d1n's model and a bundle of the packaged universal policy for it, as `dogger view d1n --policy
    codesign/policies/universal` builds them: (work folder, scene.xml, loaded bundle). Built once for
    the view and report tests."""
    pytest.importorskip("mujoco")
    from pathlib import Path

    from codesign.cli.view_cmds import resolve

    work = tmp_path_factory.mktemp("packaged_d1n")
    packaged = Path(__file__).resolve().parents[1] / "codesign" / "policies" / "universal"
    scene, bundle = resolve("d1n", packaged, work)
    return work, scene, bundle
