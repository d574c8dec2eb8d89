"""Where the test suite's JAX time goes: `python bench/compile_profile.py [PYTEST ARGS]` runs pytest
(default: the whole suite as `make test` runs it) with bench/compile_log/ on PYTHONPATH, whose
sitecustomize logs every trace, lowering, XLA compile and persistent-cache hit of every process
(xdist workers and the CLI processes tests start), then prints per test the seconds of each and the
programs compiled for over 5 s. `--log FILE` summarises a log already written instead of running.

How issue 32's levers were found: the design bank baked into the training step as constants (the
specialised-policy test compiled the smoke study's programs again), and the episode programs that
each test compiles at its own batch size and length."""

from __future__ import annotations

import collections
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
KINDS = {"jaxpr_trace_duration": "trace", "jaxpr_to_mlir_module_duration": "lower",
         "backend_compile_duration": "compile", "cache_retrieval_time_sec": "cache read"}


def run(args: list[str], log: Path) -> int:
    env = dict(os.environ, DOGGER_COMPILE_LOG=str(log),
               PYTHONPATH=os.pathsep.join(filter(None, [str(ROOT / "bench" / "compile_log"), os.environ.get("PYTHONPATH")])))
    cmd = [sys.executable, "-m", "pytest", "-q", *(args or ["-n", "2", "--dist", "loadgroup"])]
    return subprocess.call(cmd, cwd=ROOT, env=env)


def summarise(log: Path, top: int = 25) -> None:
    per: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    programs: dict[str, list[str]] = collections.defaultdict(list)
    for line in log.read_text().splitlines():
        _pid, _t, test, event, name, seconds = line.split("\t")
        test, kind = test.split(" ")[0], KINDS.get(event.rsplit("/", 1)[-1])
        if kind:
            per[test][kind] += float(seconds)
        if kind == "compile" and float(seconds) > 5:
            programs[test].append(f"{name} {float(seconds):.0f} s")
        if event.endswith("cache_hits"):
            per[test]["hits"] += 1
    _twice(log)
    totals = collections.Counter()
    for c in per.values():
        totals.update(c)
    print("seconds summed over the processes (traces nest: an outer trace's time includes its inner ones)")
    print("  ".join(f"{k} {totals[k]:.0f}" for k in ("trace", "lower", "compile", "cache read")),
          f"  persistent-cache hits {totals['hits']:.0f}")
    print(f"{'trace':>7} {'lower':>6} {'compile':>8} {'hits':>5}  test")
    for test, c in sorted(per.items(), key=lambda kv: -(kv[1]["trace"] + kv[1]["compile"]))[:top]:
        print(f"{c['trace']:7.1f} {c['lower']:6.1f} {c['compile']:8.1f} {c['hits']:5.0f}  {test}")
        if programs[test]:
            print(" " * 31 + ", ".join(programs[test]))


def _twice(log: Path) -> None:
    """The programs whose persistent-cache key missed more than once (compiled in several processes,
    or again in one): each time's test and compile seconds."""
    missed: dict[str, list[tuple[str, str, float]]] = collections.defaultdict(list)
    last: dict[str, str] = {}  # pid -> the key it missed last: its next compile is that program's
    for line in log.read_text().splitlines():
        pid, _t, test, event, name, seconds = line.split("\t")
        if event == "key miss":
            last[pid] = name
            missed[name].append((pid, test.split(" ")[0], 0.0))
        elif event.endswith("backend_compile_duration") and pid in last:
            key = last.pop(pid)
            p, t, _ = missed[key][-1]
            missed[key][-1] = (p, t, float(seconds))
    again = {k: v for k, v in missed.items() if len(v) > 1 and max(s for *_, s in v) > 2}
    wasted = sum(sum(s for *_, s in v) - max(s for *_, s in v) for v in again.values())
    print(f"programs compiled more than once: {len(again)}, {wasted:.0f} s of compile beyond the first")
    for key, times in sorted(again.items(), key=lambda kv: -sum(s for *_, s in kv[1])):
        print(f"  {key.split('|')[0]} {key.split('|')[1][-12:]}: " + "; ".join(
            f"{s:.0f} s in {pid} {test}" for pid, test, s in times))


def main(argv: list[str]) -> int:
    if argv[:1] == ["--log"]:
        summarise(Path(argv[1]))
        return 0
    log = Path(tempfile.mkdtemp(prefix="dogger-compile-log-")) / "compile.log"
    code = run(argv, log)
    summarise(log)
    print(f"log: {log}")
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
