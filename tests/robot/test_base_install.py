"""The robot's own install (issue 18 item 8): `pip install dogger-codesign` gives numpy, python-can,
onnxruntime, typer, rich and tomli-w. On it the robot commands work, and every command that needs an
extra says which one and the pip command, exit 2, no traceback.

How it is proved, cheaply: the CLI runs in a subprocess whose import system can reach only the standard
library, this project's packages, and the distributions that pyproject.toml's base `dependencies` pull
in (their closure, read from the installed metadata). Every other module is refused with the same
ModuleNotFoundError an absent package gives. This is stricter than a venv built from the base wheels
(nothing installed by accident can leak in, and the allowed set is computed from pyproject, so a new
base dependency or a new heavy import is caught) and takes about a second per command instead of
installing ~60 MB of wheels.
"""

import json
import os
import re
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PROJECT_PACKAGES = ("codesign", "robot", "geometry", "mjcf_builder", "printable")


def _name(requirement: str) -> str:
    return re.split(r"[\s\[<>=!~;(]", requirement.strip(), maxsplit=1)[0].lower().replace("_", "-")


def base_distributions() -> set[str]:
    """pyproject's base dependencies and everything they require (markers for this interpreter)."""
    from packaging.requirements import Requirement

    base = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    todo, seen = [_name(r) for r in base], set()
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for req in metadata.requires(name) or []:
            r = Requirement(req)
            if r.marker is None or r.marker.evaluate({"extra": ""}):
                todo.append(_name(req))
    return seen


def top_level_modules(dist: str) -> set[str]:
    d = metadata.distribution(dist)
    names = set((d.read_text("top_level.txt") or "").split())
    for f in d.files or []:
        first = f.parts[0]
        if first.endswith((".dist-info", ".data")) or first in ("..", "bin"):
            continue
        names.add(first.split(".")[0] if first.endswith((".py", ".so", ".pyd")) else first)
    return {n for n in names if n.isidentifier()}


BLOCKER = r"""
import importlib.abc, sys
ALLOWED = set(sys.stdlib_module_names) | set(%r)

class BaseInstallOnly(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        top = name.split(".")[0]
        if top in ALLOWED or top.startswith("_"):
            return None
        raise ModuleNotFoundError(f"No module named {name!r}", name=name)

sys.meta_path.insert(0, BaseInstallOnly())
for mod in [m for m in sys.modules if m.split(".")[0] not in ALLOWED and not m.startswith("_")]:
    del sys.modules[mod]
sys.argv = ["dogger", *sys.argv[1:]]
from codesign.cli import main
main()
"""


@pytest.fixture(scope="module")
def allowed():
    mods = set(PROJECT_PACKAGES)
    for dist in base_distributions():
        mods |= top_level_modules(dist)
    assert {"numpy", "can", "onnxruntime", "typer", "rich"} <= mods
    assert not {"mujoco", "jax", "cadquery", "onnx", "scipy", "optuna"} & mods
    return sorted(mods)


RUNNER = r"""
import contextlib, io, json
from codesign.cli import main
results = []
for argv in json.loads(sys.argv[1]):
    out, err = io.StringIO(), io.StringIO()
    sys.argv = ["dogger", *argv]
    code = 0
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            main()
        except SystemExit as done:
            code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
        except BaseException as exc:  # a traceback: reported, the test fails
            import traceback
            code, err = 99, io.StringIO(traceback.format_exc())
    results.append({"argv": argv, "code": code, "out": out.getvalue(), "err": err.getvalue()})
print("RESULTS" + json.dumps(results))
"""


def dogger_many(allowed, calls):
    """Run each argv through `dogger`'s main() in ONE base-install subprocess (imports dominate the time)."""
    code = BLOCKER.replace("sys.argv = [\"dogger\", *sys.argv[1:]]\nfrom codesign.cli import main\nmain()\n", "")
    code = code % (allowed,) + RUNNER
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200", "DOGGER_JAX_CACHE": "off"}
    done = subprocess.run([sys.executable, "-c", code, json.dumps([[str(a) for a in c] for c in calls])], cwd=ROOT,
                          env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.split("RESULTS", 1)[1])


def test_the_blocker_really_blocks(allowed):
    out = subprocess.run([sys.executable, "-c", BLOCKER.split("sys.argv")[0] % (allowed,) + "import mujoco"],
                         env={**os.environ, "PYTHONPATH": str(ROOT)}, capture_output=True, text=True)
    assert out.returncode == 1 and "ModuleNotFoundError: No module named 'mujoco'" in out.stderr


NEEDS_EXTRA = [
    (["robot", "sim", "{bundle}", "--schedule", "{sched}"], "sim", "dogger robot sim"),
    (["export", "--design", "d1n", "--out", "{out}"], "cad", "dogger export"),
    (["mjcf", "--design", "d1n", "--out", "{out}"], "sim", "dogger mjcf"),
]


def test_the_base_install_runs_the_robot_commands_and_names_the_extras_of_the_others(allowed, make_bundle, tmp_path):
    bundle = make_bundle()
    sched = tmp_path / "s.toml"
    sched.write_text("[[schedule]]\nt = 0\nvx = 0\nvy = 0\nyaw = 0\n[[schedule]]\nt = 1\nvx = 0\nvy = 0\nyaw = 0\n")
    legs = tmp_path / "legs.toml"
    values = {"bundle": bundle, "sched": sched, "out": tmp_path / "out"}
    calls = [["robot", "check", bundle], ["robot", "check", bundle, "--emulate"],
             ["robot", "legs", "--design", "d1n", "--legs-file", legs], ["--help"]]
    calls += [[a.format(**values) for a in args] for args, _, _ in NEEDS_EXTRA]
    from codesign.cli import app

    groups = {g.name: g.typer_instance for g in app.registered_groups}
    helps = [[c.name, "--help"] for c in app.registered_commands] + [
        [g, c.name, "--help"] for g, t in groups.items() for c in t.registered_commands]
    results = dogger_many(allowed, calls + helps)
    help_results, results = results[len(calls):], results[:len(calls)]
    assert [(r["argv"], r["err"][-300:]) for r in help_results if r["code"] != 0] == []  # every --help works
    sim_help = next(r for r in help_results if r["argv"] == ["robot", "sim", "--help"])
    assert "[[schedule]]" in sim_help["out"]  # rich markup no longer eats it
    check, emulate, legs_result, helped = results[:4]
    assert check["code"] == 0 and "contract dogger-policy-1" in check["out"], check
    assert emulate["code"] == 0, emulate
    assert "mujoco is not installed" in emulate["out"] and "every motor answers" in emulate["out"]
    assert legs_result["code"] == 0 and legs.is_file() and helped["code"] == 0
    for (args, extra, command), r in zip(NEEDS_EXTRA, results[4:]):
        text = " ".join((r["out"] + r["err"]).split())
        assert r["code"] == 2, r
        assert f"`{command}` needs the '{extra}' extra" in text, text
        assert f"pip install 'dogger-codesign[{extra}]'" in text and "Traceback" not in text
    assert not (tmp_path / "out").exists()


def test_the_base_install_reads_design_spaces(allowed):
    """`dogger space show|list` need numpy alone (one constraint is decided without scipy)."""
    show, listed = dogger_many(allowed, [["space", "show", "hips_and_feet"], ["space", "list"]])
    assert show["code"] == 0, show
    assert "constraint legs_clear" in show["out"] and "ok 1 constraint(s) satisfiable" in show["out"]
    assert listed["code"] == 0 and "thesis" in listed["out"] and "hips_and_feet" in listed["out"], listed
