"""Suite-wide set-up: one JAX compilation cache for the whole run; xdist workers' terminal size.

Many tests compile the same XLA programs (the smoke trainer's step, the evaluation episode) from
fresh closures, in this process and in the worker processes they start; JAX's persistent cache
keys on the program, so the second compile of each is a disk read. The cache lives in a temporary
folder for this run only (removed at the end), so no run sees another's programs.

`make test` runs the suite on two pytest-xdist workers, which start with COLUMNS=80 set; rich
fixes a console's width from COLUMNS when the console is made (at import), so the CLI tests that
ask for wide output (`env={"COLUMNS": ...}`) would get 80 there and nowhere else. The workers drop it.

Outside tools (PrusaSlicer, Chromium, urdfdom's check_urdf, PostgreSQL, an offscreen OpenGL backend):
a test that needs one asks the `need_tool` fixture. Where the tool is missing the test is skipped,
"missing tool NAME", and the run's summary counts those skips; but `.ci/run` lists in DOGGER_CI_TOOLS
the tools it installed or found, and a test that finds one of those missing fails instead.

Scheduling (`make test` runs `--dist loadgroup`): each file's tests stay on one worker (its module
fixtures are built once), and every test that uses the session's smoke study (tests/study/conftest.py,
~10 minutes of training, selection and report on a CI core) runs on one worker, so that it is built
once and not once per worker. That group is handed out first: it is the longest.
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

MISSING_TOOL = "missing tool "


def ci_tools() -> set[str]:
    """The tools `.ci/run` provided (DOGGER_CI_TOOLS, comma-separated); empty outside CI."""
    return {t.strip() for t in os.environ.get("DOGGER_CI_TOOLS", "").split(",") if t.strip()}


@pytest.fixture(scope="session")
def need_tool():
    """`need_tool(name, found, hint)`: `found` if truthy (a path, a URL, a backend); else the test is
    skipped as "missing tool NAME: HINT", or fails where `.ci/run` provided that tool."""

    def need(name: str, found, hint: str):
        if found:
            return found
        if name in ci_tools():
            pytest.fail(f"{name} is missing although .ci/run provides it on this machine: {hint}", pytrace=False)
        pytest.skip(f"{MISSING_TOOL}{name}: {hint}")

    return need


def pytest_terminal_summary(terminalreporter) -> None:
    """Count the tests skipped for a missing tool, by tool."""
    counts: dict[str, int] = {}
    for report in terminalreporter.stats.get("skipped", []):
        reason = str(report.longrepr[2]) if isinstance(report.longrepr, tuple) else str(report.longrepr)
        reason = reason.removeprefix("Skipped: ")
        if reason.startswith(MISSING_TOOL):
            name = reason[len(MISSING_TOOL):].split(":", 1)[0]
            counts[name] = counts.get(name, 0) + 1
    if counts:
        terminalreporter.write_line("skipped for a missing tool: " + ", ".join(
            f"{name} {n}" for name, n in sorted(counts.items())) + f" ({sum(counts.values())} in all)")
    else:
        terminalreporter.write_line("skipped for a missing tool: none")


SMOKE_GROUP = "smoke_study"


def pytest_collection_modifyitems(config, items) -> None:
    """The xdist groups of the module docstring; the smoke-study group first (longest job first)."""
    for item in items:
        if item.get_closest_marker("xdist_group") is None:
            uses_smoke = SMOKE_GROUP in getattr(item, "fixturenames", ())
            item.add_marker(pytest.mark.xdist_group(SMOKE_GROUP if uses_smoke else item.nodeid.split("::")[0]))
    items.sort(key=lambda item: item.get_closest_marker("xdist_group").args[0] != SMOKE_GROUP)  # stable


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
