"""robot/ runs on a Jetson: numpy, python-can and onnxruntime only, nothing of the rest of the project."""

import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_robot_imports_and_loads_a_bundle_without_heavy_packages(make_bundle):
    bundle = make_bundle()
    script = textwrap.dedent(f"""
        import importlib.abc, pkgutil, sys
        BLOCKED = ("geometry", "mjcf_builder", "codesign", "printable", "mujoco", "jax", "onnx", "tomli_w",
                   "cadquery", "smbus2")
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] in BLOCKED:
                    raise ImportError("blocked: " + name)
        sys.meta_path.insert(0, Block())
        import robot
        for m in pkgutil.iter_modules(robot.__path__):
            importlib.import_module("robot." + m.name)
        from robot.bundle import OnnxPolicy, load_bundle
        b = load_bundle({str(bundle)!r})
        print(OnnxPolicy(b.policy_path)([0.0] * 540).shape)
    """)
    out = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(12,)"
