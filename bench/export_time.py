"""Export time per design: `python bench/export_time.py [N]` prints seconds per design (after imports).

Times `printable.export.export_design` (build, mesh, check, write STL + 3MF + STEP + manifest) for the
four named designs and N random designs of the box.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main(n_random: int = 4) -> None:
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
        for i, d in enumerate(designs):
            t0 = time.perf_counter()
            export_design(d, Path(tmp) / f"d{i}")
            times.append(time.perf_counter() - t0)
            print(f"{d.label():40s} {times[-1]:6.2f} s")
    print(f"export time per design: median {np.median(times):.2f} s, max {max(times):.2f} s "
          f"({len(designs)} designs, STL + 3MF + STEP)")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 4)
