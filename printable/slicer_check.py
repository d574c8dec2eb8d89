"""Slice an export's parts with PrusaSlicer and compare its filament estimate with the manifest.

    python -m printable.slicer_check EXPORT_DIR [--slicer prusa-slicer]

Each part's 3MF is sliced as exported (its print pose and per-object settings) with the export's
`prusaslicer_<material>.ini`; the G-code's "filament used [g]" figure is set against the manifest's printed
mass (computed, like PrusaSlicer's own [g] line, from the filament length, which it rounds less).
Nothing is rotated or re-arranged (`--dont-arrange`).
"""

from __future__ import annotations

import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from printable.settings import FILAMENT_DIAMETER_MM

# PrusaSlicer rounds the [g] and [cm3] lines to 0.01 (1 % of a 1 g part); the length is to 0.01 mm.
_LENGTH = re.compile(r"^; filament used \[mm\] = ([0-9.]+)", re.M)


def find_slicer(name: str = "prusa-slicer") -> str | None:
    return shutil.which(name)


def slice_grams(slicer: str, model: Path, config: Path, work: Path, density_g_cm3: float,
                diameter_mm: float = FILAMENT_DIAMETER_MM) -> float:
    """PrusaSlicer's filament estimate (g) for one 3MF/STL at one config: its filament length times
    the filament's cross-section and density (what its own [g] line computes, unrounded)."""
    gcode = work / (model.stem + ".gcode")
    run = subprocess.run([slicer, "--export-gcode", "--dont-arrange", "--load", str(config), "-o", str(gcode),
                          str(model)], capture_output=True, text=True, timeout=300)
    if run.returncode != 0 or not gcode.exists():
        raise RuntimeError(f"{slicer} failed on {model.name}: {(run.stderr or run.stdout).strip()[-400:]}")
    found = _LENGTH.findall(gcode.read_text(errors="replace"))
    if not found:
        raise RuntimeError(f"{gcode.name}: no 'filament used [mm]' line")
    return float(found[0]) * math.pi * diameter_mm**2 / 4 * density_g_cm3 / 1000.0


def compare(export_dir: Path, slicer: str, jobs: int = 2, skip: tuple[str, ...] = ()) -> list[dict]:
    """One row per part (but those in `skip`): manifest grams, slicer grams, ratio."""
    export_dir = Path(export_dir)
    m = json.loads((export_dir / "manifest.json").read_text())
    with tempfile.TemporaryDirectory(prefix="dogger-slice-") as tmp:
        def one(part: dict) -> dict:
            model = export_dir / part["files"]["3mf"]["path"]
            config = export_dir / m["slicer_configs"][part["material"]]
            grams = slice_grams(slicer, model, config, Path(tmp), part["print"]["settings"]["density_g_cm3"])
            return {"design": m["design_label"], "part": part["name"], "material": part["material"],
                    "manifest_g": part["printed_mass_g"], "slicer_g": grams,
                    "ratio": grams / part["printed_mass_g"]}

        with ThreadPoolExecutor(max_workers=jobs) as pool:
            return list(pool.map(one, [p for p in m["parts"] if p["name"] not in skip]))


def table(rows: list[dict]) -> str:
    lines = ["| design | part | material | manifest g | PrusaSlicer g | slicer / manifest |",
             "|---|---|---|---:|---:|---:|"]
    lines += [f"| {r['design']} | {r['part']} | {r['material']} | {r['manifest_g']:.2f} | {r['slicer_g']:.2f} | "
              f"{r['ratio']:.3f} |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    slicer_name = "prusa-slicer"
    if "--slicer" in args:
        i = args.index("--slicer")
        slicer_name = args[i + 1]
        del args[i:i + 2]
    if not args:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    slicer = find_slicer(slicer_name)
    if slicer is None:
        print(f"error: {slicer_name} not found on PATH", file=sys.stderr)
        return 2
    rows = [r for d in args for r in compare(Path(d), slicer)]
    print(table(rows))
    worst = max(abs(r["ratio"] - 1) for r in rows)
    print(f"\nworst deviation {worst * 100:.1f} % over {len(rows)} parts")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
