"""Build plates: every printed part of the whole robot, per material, arranged on the configured bed.

Footprints are the parts' print-pose bounding rectangles plus a gap; trimesh's rectangle packer
(`trimesh.path.packing.rectangles`, seeded: the same plates every time) fills one plate at a time
until every part is placed. A part that cannot go on an empty plate is refused before anything is
written.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from geometry.catalogue import LEGS
from printable.checks import PrintabilityError

GAP_MM = 6.0  # between parts, and from the bed's edge
SEED = 0


@dataclasses.dataclass(frozen=True)
class Placement:
    part: str
    leg: str
    centre_mm: tuple[float, float]  # footprint centre on the bed
    turned: bool  # turned 90° about z from the part's print pose

    @property
    def name(self) -> str:
        return f"{self.part}_{self.leg}"

    def transform(self) -> np.ndarray:
        """Plate transform of the part's print-pose mesh re-centred at the bed origin (x, y)."""
        t = np.eye(4)
        if self.turned:
            t[:2, :2] = [[0.0, -1.0], [1.0, 0.0]]
        t[:2, 3] = self.centre_mm
        return t


@dataclasses.dataclass(frozen=True)
class Plate:
    material: str
    index: int  # 1-based within the material
    placements: tuple[Placement, ...]

    @property
    def file(self) -> str:
        return f"plates/{self.material}_{self.index}.3mf"


def _copies(count: int) -> list[str]:
    """The leg label of each copy: FL, FR, RL, RR (FL1, FL2, ... for parts with several per leg)."""
    per_leg = max(count // len(LEGS), 1)
    if per_leg == 1:
        return list(LEGS)[:count]
    return [f"{leg}{i + 1}" for leg in LEGS for i in range(per_leg)]


def arrange(footprints: dict[str, tuple[str, int, tuple[float, float]]], bed_mm: tuple[float, float, float],
            printer: str) -> list[Plate]:
    """footprints: part -> (material, count, (x, y) extents in its print pose, mm)."""
    from trimesh.path.packing import rectangles

    usable = np.array(bed_mm[:2], dtype=np.float64) - GAP_MM  # a half gap round every part
    plates: list[Plate] = []
    for material in sorted({m for m, _, _ in footprints.values()}):
        todo = [(part, leg, np.asarray(ext, dtype=np.float64))
                for part, (m, count, ext) in footprints.items() if m == material
                for leg in _copies(count)]
        todo.sort(key=lambda t: (-float(np.prod(t[2])), t[0], t[1]))
        for part, _, ext in todo:
            if not (np.all(ext <= usable) or np.all(ext[::-1] <= usable)):
                raise PrintabilityError(part, "printer bed",
                                        f"{ext[0]:.1f} × {ext[1]:.1f} mm footprint with a {GAP_MM:g} mm margin "
                                        f"does not fit {printer} {bed_mm[0]:g} × {bed_mm[1]:g} mm")
        index = 0
        while todo:
            sizes = np.array([ext + GAP_MM for _, _, ext in todo])
            bounds, inserted = rectangles(sizes, size=usable + GAP_MM, rotate=True, seed=SEED, iterations=8)
            if not np.any(inserted):
                part, _, ext = todo[0]
                raise PrintabilityError(part, "printer bed", f"{ext[0]:.1f} × {ext[1]:.1f} mm does not fit "
                                        f"{printer} {bed_mm[0]:g} × {bed_mm[1]:g} mm")
            index += 1
            placed, rest = [], []
            it = iter(bounds)
            for (part, leg, ext), ok in zip(todo, inserted):
                if not ok:
                    rest.append((part, leg, ext))
                    continue
                box = next(it)
                size = box[1] - box[0]
                turned = not np.allclose(size, ext + GAP_MM, atol=1e-6)
                centre = (box[0] + box[1]) / 2 + (np.asarray(bed_mm[:2]) - (usable + GAP_MM)) / 2
                placed.append(Placement(part, leg, (float(centre[0]), float(centre[1])), bool(turned)))
            plates.append(Plate(material, index, tuple(sorted(placed, key=lambda p: (p.part, p.leg)))))
            todo = rest
    return plates


def check_plate(plate: Plate, footprints: dict, bed_mm) -> None:
    """No overlap and inside the bed (the packer's promise, checked)."""
    boxes = []
    for p in plate.placements:
        ext = np.asarray(footprints[p.part][2], dtype=np.float64)
        ext = ext[::-1] if p.turned else ext
        lo, hi = np.asarray(p.centre_mm) - ext / 2, np.asarray(p.centre_mm) + ext / 2
        if np.any(lo < -1e-6) or np.any(hi > np.asarray(bed_mm[:2]) + 1e-6):
            raise PrintabilityError(p.part, "plate layout", f"{p.name} leaves the bed on {plate.file}")
        for q, (qlo, qhi) in boxes:
            if np.all(lo < qhi - 1e-6) and np.all(qlo < hi - 1e-6):
                raise PrintabilityError(p.part, "plate layout", f"{p.name} overlaps {q} on {plate.file}")
        boxes.append((p.name, (lo, hi)))
