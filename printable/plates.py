"""Build plates: every printed part of the whole robot, per material, arranged on the configured bed.

Footprints are the parts' print-pose bounding rectangles plus a gap, packed by the maximal-rectangles
algorithm (Jylänki, "A thousand ways to pack the bin", 2010: best short side fit, 90° turns allowed),
each copy on the first plate it fits, for a few orders of the parts; the layout with the fewest plates
is kept (deterministic: the same plates every time). A part that cannot go on an empty plate is
refused before anything is written.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from geometry.catalogue import LEGS
from printable.checks import PrintabilityError

GAP_MM = 6.0  # between parts, and from the bed's edge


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


_EPS = 1e-9
# Orders the parts are offered to the packer in; the layout with the fewest plates wins (then the
# fullest first plates, then the first order).
ORDERS = (lambda s: -s[0] * s[1], lambda s: -max(s), lambda s: -min(s), lambda s: -(s[0] + s[1]))


class MaxRects:
    """One bed for the maximal-rectangles packer (best short side fit, 90° turns allowed): the free
    space is kept as the maximal empty rectangles, each part goes where it leaves the least margin."""

    def __init__(self, size: np.ndarray) -> None:
        self.size = np.asarray(size, dtype=np.float64)
        self.free = [(0.0, 0.0, float(size[0]), float(size[1]))]

    def find(self, w: float, h: float) -> tuple | None:
        best = None
        for fx, fy, fw, fh in self.free:
            for rw, rh in ((w, h), (h, w)):
                if rw <= fw + _EPS and rh <= fh + _EPS:
                    score = (min(fw - rw, fh - rh), max(fw - rw, fh - rh), fy, fx)
                    if best is None or score < best[0]:
                        best = (score, (fx, fy, rw, rh))
        return None if best is None else best[1]

    def place(self, rect: tuple) -> None:
        x, y, w, h = rect
        out = []
        for f in self.free:
            fx, fy, fw, fh = f
            if x >= fx + fw - _EPS or x + w <= fx + _EPS or y >= fy + fh - _EPS or y + h <= fy + _EPS:
                out.append(f)
                continue
            if x > fx + _EPS:
                out.append((fx, fy, x - fx, fh))
            if x + w < fx + fw - _EPS:
                out.append((x + w, fy, fx + fw - x - w, fh))
            if y > fy + _EPS:
                out.append((fx, fy, fw, y - fy))
            if y + h < fy + fh - _EPS:
                out.append((fx, y + h, fw, fy + fh - y - h))
        self.free = [f for i, f in enumerate(out)
                     if not any(j != i and _inside(f, g) and (not _inside(g, f) or j < i) for j, g in enumerate(out))]


def _inside(a: tuple, b: tuple) -> bool:
    return (a[0] >= b[0] - _EPS and a[1] >= b[1] - _EPS and a[0] + a[2] <= b[0] + b[2] + _EPS
            and a[1] + a[3] <= b[1] + b[3] + _EPS)


def _pack(sizes: list[np.ndarray], bin_size: np.ndarray) -> list[list[tuple[int, tuple]]]:
    """Beds of (item index, (x, y, w, h)): each item, in the order given, on the first bed it fits."""
    beds: list[tuple[MaxRects, list]] = []
    for i, (w, h) in enumerate(sizes):
        for bed, items in beds:
            rect = bed.find(w, h)
            if rect is not None:
                bed.place(rect)
                items.append((i, rect))
                break
        else:
            bed = MaxRects(bin_size)
            rect = bed.find(w, h)
            bed.place(rect)
            beds.append((bed, [(i, rect)]))
    return [items for _, items in beds]


def arrange(footprints: dict[str, tuple[str, int, tuple[float, float]]], bed_mm: tuple[float, float, float],
            printer: str) -> list[Plate]:
    """footprints: part -> (material, count, (x, y) extents in its print pose, mm).

    Per material, every copy's footprint plus the gap goes on the first plate where it fits
    (maximal-rectangles packing), for a few orders of the parts; the layout with the fewest plates is
    kept. Each plate's layout is centred on the bed."""
    usable = np.array(bed_mm[:2], dtype=np.float64) - GAP_MM  # a half gap round every part
    bin_size = usable + GAP_MM
    plates: list[Plate] = []
    for material in sorted({m for m, _, _ in footprints.values()}):
        todo = [(part, leg, np.asarray(ext, dtype=np.float64))
                for part, (m, count, ext) in footprints.items() if m == material
                for leg in _copies(count)]
        todo.sort(key=lambda t: (t[0], t[1]))
        for part, _, ext in todo:
            if not (np.all(ext <= usable) or np.all(ext[::-1] <= usable)):
                raise PrintabilityError(part, "printer bed",
                                        f"{ext[0]:.1f} × {ext[1]:.1f} mm footprint with a {GAP_MM:g} mm margin "
                                        f"does not fit {printer} {bed_mm[0]:g} × {bed_mm[1]:g} mm")
        best = None
        for key in ORDERS:
            order = sorted(range(len(todo)), key=lambda i: (key(tuple(todo[i][2] + GAP_MM)), i))
            beds = _pack([todo[i][2] + GAP_MM for i in order], bin_size)
            beds = [[(order[i], rect) for i, rect in items] for items in beds]
            fill = [-sum(r[2] * r[3] for _, r in items) for items in beds]
            if best is None or (len(beds), fill) < best[0]:
                best = ((len(beds), fill), beds)
        for index, items in enumerate(best[1], start=1):
            plates.append(_plate(material, index, [(todo[i], rect) for i, rect in items], bed_mm))
    return plates


def _plate(material: str, index: int, placed: list[tuple[tuple, tuple]], bed_mm) -> Plate:
    """Placements of the packed (item, (x, y, w, h)) rectangles, the layout's bounding box centred on the bed."""
    boxes = np.array([[r[0], r[1], r[0] + r[2], r[1] + r[3]] for _, r in placed])
    lo = boxes[:, :2].min(0) + GAP_MM / 2
    hi = boxes[:, 2:].max(0) - GAP_MM / 2
    shift = np.asarray(bed_mm[:2], dtype=np.float64) / 2 - (lo + hi) / 2
    out = []
    for (part, leg, ext), (x, y, w, h) in placed:
        turned = not (abs(w - ext[0] - GAP_MM) < 1e-6 and abs(h - ext[1] - GAP_MM) < 1e-6)
        centre = np.array([x + w / 2, y + h / 2]) + shift
        out.append(Placement(part, leg, (float(centre[0]), float(centre[1])), bool(turned)))
    return Plate(material, index, tuple(sorted(out, key=lambda p: (p.part, p.leg))))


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
