"""bench/export_time.py as a user runs it: it prints the seconds per design and their median.

Not a timed test: the ≤ 3 s goal is the bench's own verdict line (speed is measured by benchmarks,
on a quiet machine), so a loaded CI machine cannot fail it."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("cadquery")
REPO = Path(__file__).resolve().parents[2]


def test_export_bench_prints_each_design_and_their_median():
    run = subprocess.run([sys.executable, str(REPO / "bench" / "export_time.py"), "0"], capture_output=True,
                         text=True, timeout=600, cwd=REPO, env={"PYTHONPATH": str(REPO), "PATH": "/usr/bin:/bin"})
    assert run.returncode == 0, run.stderr[-500:]
    rows = re.findall(r"^(d1n|d2n|d1star|d2star)\s+([0-9.]+) s$", run.stdout, re.M)
    assert [r[0] for r in rows] == ["d1n", "d2n", "d1star", "d2star"]
    median = float(re.search(r"export time per design: median ([0-9.]+) s", run.stdout).group(1))
    middle = sorted(float(r[1]) for r in rows)[1:3]
    assert median == pytest.approx(sum(middle) / 2, abs=0.011)  # the figure is the designs' median
    assert 0.0 < median < 600.0 and "goal" in run.stdout, run.stdout
