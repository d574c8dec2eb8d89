"""Slice an export as a user would and set PrusaSlicer's filament against the manifest.

    python -m printable.slicer_check EXPORT_DIR [EXPORT_DIR ...] [--slicer prusa-slicer] [--plates]

Per part: `prusa-slicer --export-gcode --load prusaslicer_<profile>.ini <part>.stl`, the profile the
manifest names for the part (`parts[].print.slicer_profile`). With `--plates`, also every plate as it
is: `prusa-slicer --export-gcode plates/<plate>.3mf`, nothing else (the 3MF carries its printer,
filament and print settings). PrusaSlicer's own arranging is left on, as a user runs it.

The G-code is read for the filament PrusaSlicer counts ("; filament used [mm]", times the filament's
cross-section and density: its [g] line, unrounded), split by feature (`;TYPE:` sections, as its
G-code preview's legend shows them) into the parts and their support material, which is removed
after printing and is not in the manifest's printed mass. A plate's extrusions are also checked to
lie on the footprints the manifest gives its parts (PrusaSlicer kept the layout).
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from printable.settings import FILAMENT_DIAMETER_MM

_LENGTH = re.compile(r"^; filament used \[mm\] = ([0-9.]+)", re.M)
_MOVE = re.compile(r"^G1\b(.*)$")
_WORD = re.compile(r"([XYZEF])(-?[0-9.]+)")
SUPPORT_TYPES = ("Support material", "Support material interface")


def find_slicer(name: str = "prusa-slicer") -> str | None:
    return shutil.which(name)


@dataclasses.dataclass(frozen=True)
class Sliced:
    """What one G-code file says."""

    filament_mm: float  # PrusaSlicer's "filament used [mm]"
    by_type_mm: dict[str, float]  # filament length per ;TYPE: feature
    points: np.ndarray  # (n, 2) XY of the parts' extruding moves' ends (not support), mm

    def grams(self, density_g_cm3: float, types: tuple[str, ...] | None = None, exclude: bool = False) -> float:
        """Filament mass of all features, or of `types` (or of all but them, with `exclude`)."""
        if types is None:
            length = self.filament_mm
        else:
            chosen = sum(v for k, v in self.by_type_mm.items() if k in types)
            share = (sum(self.by_type_mm.values()) - chosen if exclude else chosen) / max(
                sum(self.by_type_mm.values()), 1e-12)
            length = self.filament_mm * share
        return length * math.pi * FILAMENT_DIAMETER_MM**2 / 4 * density_g_cm3 / 1000.0

    def part_grams(self, density_g_cm3: float) -> float:
        return self.grams(density_g_cm3, SUPPORT_TYPES, exclude=True)

    def support_grams(self, density_g_cm3: float) -> float:
        return self.grams(density_g_cm3, SUPPORT_TYPES)


def read_gcode(path: Path) -> Sliced:
    """Filament per feature and where it went, from PrusaSlicer's G-code (relative or absolute E)."""
    text = Path(path).read_text(errors="replace")
    found = _LENGTH.findall(text)
    if not found:
        raise RuntimeError(f"{Path(path).name}: no 'filament used [mm]' line")
    relative, kind, e_abs = False, "Custom", 0.0
    x = y = 0.0
    by_type: dict[str, float] = {}
    points = []
    for line in text.splitlines():
        if line.startswith(";TYPE:"):
            kind = line[6:].strip()
        elif line.startswith("M83"):
            relative = True
        elif line.startswith("M82"):
            relative = False
        elif line.startswith("G92"):
            m = _WORD.findall(line)
            e_abs = next((float(v) for k, v in m if k == "E"), e_abs)
        elif line.startswith("G1"):
            words = dict(_WORD.findall(line.split(";", 1)[0]))
            x, y = float(words.get("X", x)), float(words.get("Y", y))
            if "E" in words:
                e = float(words["E"])
                de = e if relative else e - e_abs
                e_abs = e_abs if relative else e
                if de > 0 and ("X" in words or "Y" in words):  # an extrusion (not an unretract)
                    by_type[kind] = by_type.get(kind, 0.0) + de
                    if kind not in SUPPORT_TYPES:  # support reaches a few mm beyond its part
                        points.append((x, y))
    return Sliced(float(found[0]), by_type, np.asarray(points, dtype=np.float64).reshape(-1, 2))


def slice_file(slicer: str, model: Path, work: Path, config: Path | None = None) -> Sliced:
    """`prusa-slicer --export-gcode [--load CONFIG] MODEL`, as a user runs it."""
    gcode = work / (model.stem + ".gcode")
    cmd = [slicer, "--export-gcode", *(["--load", str(config)] if config else []), "-o", str(gcode), str(model)]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if run.returncode != 0 or not gcode.exists():
        raise RuntimeError(f"{slicer} failed on {model.name} (exit {run.returncode}): "
                           f"{(run.stderr or run.stdout).strip()[-400:]}")
    return read_gcode(gcode)


def compare(export_dir: Path, slicer: str, jobs: int = 2, skip: tuple[str, ...] = (),
            fmt: str = "stl") -> list[dict]:
    """One row per part (but those in `skip`): its `fmt` file sliced with the profile the manifest
    names (the 3MF carries it itself); manifest grams, slicer grams of the part and of its support."""
    export_dir = Path(export_dir)
    m = json.loads((export_dir / "manifest.json").read_text())
    with tempfile.TemporaryDirectory(prefix="dogger-slice-") as tmp:
        def one(part: dict) -> dict:
            model = export_dir / part["files"][fmt]["path"]
            profile = part["print"]["slicer_profile"]
            config = None if fmt == "3mf" else export_dir / profile
            s = slice_file(slicer, model, Path(tmp), config)
            rho = part["print"]["settings"]["density_g_cm3"]
            return {"design": m["design_label"], "part": part["name"], "material": part["material"],
                    "profile": profile, "manifest_g": part["printed_mass_g"], "slicer_g": s.part_grams(rho),
                    "support_g": s.support_grams(rho), "needs_support": part["print"]["needs_support"],
                    "ratio": s.part_grams(rho) / part["printed_mass_g"]}

        with ThreadPoolExecutor(max_workers=jobs) as pool:
            return list(pool.map(one, [p for p in m["parts"] if p["name"] not in skip]))


def off_footprints(points: np.ndarray, plate: dict, parts: dict[str, dict], slack_mm: float = 1.0) -> int:
    """How many extrusion points lie outside every footprint of the plate's objects (+ `slack_mm`)."""
    inside = np.zeros(len(points), dtype=bool)
    for o in plate["objects"]:
        ext = np.asarray(parts[o["part"]]["print"]["bbox_mm"][:2], dtype=np.float64)
        ext = ext[::-1] if o["turned_90deg"] else ext
        lo = np.asarray(o["centre_mm"]) - ext / 2 - slack_mm
        hi = np.asarray(o["centre_mm"]) + ext / 2 + slack_mm
        inside |= np.all((points >= lo) & (points <= hi), axis=1)
    return int((~inside).sum())


def compare_plates(export_dir: Path, slicer: str, jobs: int = 2) -> list[dict]:
    """One row per plate, sliced with nothing but the 3MF: manifest grams of its parts, slicer grams
    of the parts and of support, and the extrusions that fell outside the plate's footprints."""
    export_dir = Path(export_dir)
    m = json.loads((export_dir / "manifest.json").read_text())
    parts = {p["name"]: p for p in m["parts"]}
    with tempfile.TemporaryDirectory(prefix="dogger-slice-") as tmp:
        def one(plate: dict) -> dict:
            s = slice_file(slicer, export_dir / plate["file"], Path(tmp))
            rho = parts[plate["objects"][0]["part"]]["print"]["settings"]["density_g_cm3"]
            return {"design": m["design_label"], "part": plate["file"], "material": plate["material"],
                    "profile": f"prusaslicer_{plate['profile']}.ini (in the 3MF)",
                    "manifest_g": plate["printed_mass_g"], "slicer_g": s.part_grams(rho),
                    "support_g": s.support_grams(rho), "needs_support": plate["support"],
                    "ratio": s.part_grams(rho) / plate["printed_mass_g"],
                    "off_footprint": off_footprints(s.points, plate, parts), "extrusions": len(s.points)}

        with ThreadPoolExecutor(max_workers=jobs) as pool:
            return list(pool.map(one, m["plates"]))


def table(rows: list[dict]) -> str:
    lines = ["| design | part or plate | profile | manifest g | PrusaSlicer g (parts) | support g | "
             "slicer / manifest |", "|---|---|---|---:|---:|---:|---:|"]
    lines += [f"| {r['design']} | {r['part']} | {r['profile']} | {r['manifest_g']:.2f} | {r['slicer_g']:.2f} | "
              f"{r['support_g']:.2f} | {r['ratio']:.3f} |" for r in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    slicer_name = "prusa-slicer"
    if "--slicer" in args:
        i = args.index("--slicer")
        if i + 1 >= len(args):
            print("error: --slicer needs a program name", file=sys.stderr)
            return 2
        slicer_name = args[i + 1]
        del args[i:i + 2]
    plates = "--plates" in args
    args = [a for a in args if a != "--plates"]
    if not args or any(a.startswith("-") for a in args):
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    for d in args:
        if not (Path(d) / "manifest.json").is_file():
            print(f"error: {d}: no manifest.json (give folders written by dogger export)", file=sys.stderr)
            return 2
    slicer = find_slicer(slicer_name)
    if slicer is None:
        print(f"error: {slicer_name} not found on PATH", file=sys.stderr)
        return 2
    rows = [r for d in args for r in compare(Path(d), slicer)]
    if plates:
        rows += [r for d in args for r in compare_plates(Path(d), slicer)]
    print(table(rows))
    worst = max(abs(r["ratio"] - 1) for r in rows)
    print(f"\nworst deviation {worst * 100:.1f} % over {len(rows)} parts and plates")
    off = [r for r in rows if r.get("off_footprint")]
    if off:
        print("plates not kept as laid out: " + ", ".join(f"{r['part']} ({r['off_footprint']} extrusions off)"
                                                          for r in off))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
