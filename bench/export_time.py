"""Export time per design: `python bench/export_time.py [N] [--profile]` prints seconds per design (after imports).

Times `printable.export.export_design` (build the solids, mesh, orient, find supports, check, pack the
plates, write STL + 3MF + STEP + plates + profiles + manifest) for the four named designs and N random
designs of the box, after one warm-up export (imports and OCC's first-call set-up are not counted).
The goal is ≤ 3 s per design (issue 30). With --profile it also prints where the time of one export
goes (cProfile, cumulative seconds of the export's stages).
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GOAL_S = 3.0
STAGES = (("geometry/parts.py", "leg_parts", "solids (cadquery booleans)"),
          ("printable/export.py", "mesh_of", "tessellation"),
          ("printable/orient.py", "print_pose", "print pose"),
          ("printable/orient.py", "support_need", "support (per-layer overhangs)"),
          ("printable/plates.py", "arrange", "plate packing"),
          ("printable/export.py", "_write_part", "part files (STL, 3MF, STEP)"),
          ("printable/export.py", "_write_plates", "plate 3MFs"))


def profile(design, folder: Path) -> list[tuple[str, float]]:
    from printable.export import export_design

    prof = cProfile.Profile()
    prof.enable()
    export_design(design, folder)
    prof.disable()
    stats = pstats.Stats(prof).stats
    out = []
    for file, func, label in STAGES:
        total = sum(v[3] for (f, _, fn), v in stats.items() if fn == func and f.endswith(file))
        out.append((label, total))
    return out


def main(n_random: int = 4, with_profile: bool = False) -> float:
    import cadquery  # noqa: F401
    import trimesh  # noqa: F401

    from geometry import Design
    from geometry.design import BOX_HIGH, BOX_LOW
    from printable.export import export_design

    rng = np.random.default_rng(0)
    designs = [Design.named(n) for n in ("d1n", "d2n", "d1star", "d2star")]
    designs += [Design.from_box(rng.uniform(BOX_LOW, BOX_HIGH)) for _ in range(n_random)]
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        export_design(Design.named("d1n"), Path(tmp) / "warm-up")
        for i, d in enumerate(designs):
            t0 = time.perf_counter()
            export_design(d, Path(tmp) / f"d{i}")
            times.append(time.perf_counter() - t0)
            print(f"{d.label():44s} {times[-1]:6.2f} s")
        if with_profile:
            print("\nwhere one export's time goes (d2star, cProfile: its overhead included):")
            for label, seconds in profile(Design.named("d2star"), Path(tmp) / "profiled"):
                print(f"  {label:34s} {seconds:6.2f} s")
    median = float(np.median(times))
    print(f"\nexport time per design: median {median:.2f} s, max {max(times):.2f} s ({len(designs)} designs, "
          f"STL + 3MF + STEP + plates; goal ≤ {GOAL_S:g} s: {'met' if median <= GOAL_S else 'NOT met'})")
    return median


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--profile"]
    main(int(args[0]) if args else 4, "--profile" in sys.argv[1:])
