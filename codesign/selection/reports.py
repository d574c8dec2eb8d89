"""The thesis's comparison tables as data, rich tables, CSV and Markdown.

  * `comparison_table` — Tab. XIII/XIV/XV/XVI: distance, energy, CoT and CoT_mech per design, and
    the change of each against a baseline design (d1n in the thesis), in %.
  * `consistency_table` — Tab. XVII / Fig. 10: the best design and its CoT for each seed, and its
    CoT change against a reference design (the first optimisation's best).

Rows are plain dicts (`rows`), so callers can serialise them as they like. CSV has one row per
design (tidy); Markdown and the rich table follow the thesis's layout, one column per design.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from collections.abc import Mapping, Sequence
from typing import Protocol

from rich.markup import escape
from rich.table import Table

from codesign.selection.errors import ReportError
from geometry.design import FIELDS, SYMBOLS, Design

# (row key, thesis label, format)
METRICS: tuple[tuple[str, str, str], ...] = (
    ("distance_m", "Δs [m]", "{:.2f}"),
    ("energy_wh", "E [Wh]", "{:.2f}"),
    ("energy_mech_wh", "E_mech [Wh]", "{:.2f}"),
    ("cot", "CoT [J/m]", "{:.2f}"),
    ("cot_mech", "CoT_mech [J/m]", "{:.2f}"),
    ("cot_change_pct", "CoT vs {base} [%]", "{:+.1f}"),
    ("cot_mech_change_pct", "CoT_mech vs {base} [%]", "{:+.1f}"),
)
_UNITS = {
    "thigh_scale": "[-]",
    "shank_scale": "[-]",
    "foot_scale": "[-]",
    "wheel_diameter_mm": "[mm]",
    "spring_offset_mm": "[mm]",
}


class EnergyLike(Protocol):
    """What a comparison needs of a result: an `EvalResult` fits."""

    distance: float
    energy_wh: float
    energy_mech_wh: float
    cot: float
    cot_mech: float


def change_pct(value: float, reference: float) -> float:
    """(value − reference) / reference in %, NaN when the reference is 0 or not finite."""
    if not math.isfinite(reference) or reference == 0.0 or not math.isfinite(value):
        return math.nan
    return (value - reference) / reference * 100.0


def _fmt(fmt: str, value: object) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return "—"
    return fmt.format(value) if isinstance(value, (int, float)) else str(value)


def _csv(rows: Sequence[dict], keys: Sequence[str]) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(keys), lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    for row in rows:
        writer.writerow(
            {k: ("" if isinstance(row[k], float) and math.isnan(row[k]) else row[k]) for k in keys}
        )
    return out.getvalue()


def _markdown(header: Sequence[str], body: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in body]
    return "\n".join(lines) + "\n"


@dataclasses.dataclass(frozen=True)
class ComparisonTable:
    """Designs side by side on one task (thesis Tab. XIV); build with `comparison_table`."""

    title: str
    baseline: str
    rows: tuple[dict, ...]

    @property
    def designs(self) -> list[str]:
        return [r["design"] for r in self.rows]

    def changes(self, metric: str = "cot") -> dict[str, float]:
        """Design → change of `metric` ("cot" or "cot_mech") against the baseline, in %."""
        return {r["design"]: r[f"{metric}_change_pct"] for r in self.rows}

    def _body(self) -> list[list[str]]:
        return [
            [label.format(base=self.baseline)] + [_fmt(fmt, r[key]) for r in self.rows]
            for key, label, fmt in METRICS
        ]

    def to_rich(self) -> Table:
        table = Table(title=escape(self.title) or None)
        table.add_column("Metric")
        for name in self.designs:
            table.add_column(escape(name), justify="right")
        for line in self._body():
            table.add_row(*map(escape, line))
        return table

    def to_markdown(self) -> str:
        return _markdown(["Metric"] + self.designs, self._body())

    def to_csv(self) -> str:
        return _csv(self.rows, ["design"] + [k for k, _, _ in METRICS] + ["failed"])


def comparison_table(
    results_by_design: Mapping[str, EnergyLike], baseline: str = "d1n", *, title: str = ""
) -> ComparisonTable:
    """The rows of thesis Tab. XIV for some designs on one task.

    Args:
      results_by_design: design label → its result (`EvalResult`, ...), in the
        column order wanted.
      baseline: the label every change is measured against.
      title: e.g. "Task 1, simulation".

    Raises:
      ReportError: no results, or the baseline missing.
    """
    if not results_by_design:
        raise ReportError("comparison_table needs at least one design's result")
    if baseline not in results_by_design:
        raise ReportError(f"baseline {baseline!r} is not among the designs: {', '.join(results_by_design)}")
    base = results_by_design[baseline]
    rows = []
    for name, r in results_by_design.items():
        mech_wh = float(getattr(r, "energy_mech_wh", math.nan))
        rows.append(
            {
                "design": name,
                "distance_m": float(r.distance),
                "energy_wh": float(r.energy_wh),
                "energy_mech_wh": mech_wh,
                "cot": float(r.cot),
                "cot_mech": float(r.cot_mech),
                "cot_change_pct": change_pct(float(r.cot), float(base.cot)),
                "cot_mech_change_pct": change_pct(float(r.cot_mech), float(base.cot_mech)),
                "failed": bool(getattr(r, "failed", False)),
            }
        )
    return ComparisonTable(title=title, baseline=baseline, rows=tuple(rows))


@dataclasses.dataclass(frozen=True)
class ConsistencyEntry:
    """One optimisation run's best design (or the reference design) and its CoT."""

    label: str
    design: Design
    cot: float
    seed: int | None = None


@dataclasses.dataclass(frozen=True)
class ConsistencyTable:
    """Best design per seed against a reference (thesis Tab. XVII, Fig. 10c/d)."""

    title: str
    reference: str
    rows: tuple[dict, ...]

    def _header(self) -> list[str]:
        return (
            ["Design", "seed"]
            + [f"{SYMBOLS[f]} {_UNITS[f]}" for f in FIELDS]
            + ["CoT [J/m]", f"vs {self.reference} [%]"]
        )

    def _body(self) -> list[list[str]]:
        return [
            [r["label"], "" if r["seed"] is None else str(r["seed"])]
            + [f"{r[f]:.2f}" if f.endswith("scale") else f"{r[f]:.0f}" for f in FIELDS]
            + [_fmt("{:.2f}", r["cot"]), _fmt("{:+.2f}", r["change_pct"])]
            for r in self.rows
        ]

    def to_rich(self) -> Table:
        table = Table(title=escape(self.title) or None)
        for i, name in enumerate(self._header()):
            table.add_column(escape(name), justify="left" if i == 0 else "right")
        for line in self._body():
            table.add_row(*map(escape, line))
        return table

    def to_markdown(self) -> str:
        return _markdown(self._header(), self._body())

    def to_csv(self) -> str:
        return _csv(self.rows, ["label", "seed", *FIELDS, "cot", "change_pct"])


def consistency_table(
    entries: Sequence[ConsistencyEntry], reference: str, *, title: str = ""
) -> ConsistencyTable:
    """Tab. XVII: each run's best design and CoT, and its change against `reference` in %.

    Args:
      entries: the reference design's entry and one per seed, in the order wanted.
      reference: label of the entry every change is measured against (e.g. "d1star").
      title: e.g. "Task 1".

    Raises:
      ReportError: no entries, duplicate labels, or the reference missing.
    """
    labels = [e.label for e in entries]
    if not entries:
        raise ReportError("consistency_table needs at least one entry")
    if len(set(labels)) != len(labels):
        raise ReportError(f"consistency_table labels must be unique, got {labels}")
    if reference not in labels:
        raise ReportError(f"reference {reference!r} is not among the entries: {', '.join(labels)}")
    ref_cot = entries[labels.index(reference)].cot
    rows = tuple(
        {
            "label": e.label,
            "seed": e.seed,
            **e.design.as_dict(),
            "cot": float(e.cot),
            "change_pct": change_pct(float(e.cot), float(ref_cot)),
        }
        for e in entries
    )
    return ConsistencyTable(title=title, reference=reference, rows=rows)


def entries_from_results(
    results_by_seed: Mapping[int, object], *, prefix: str = "d*"
) -> list[ConsistencyEntry]:
    """Consistency entries from `SelectionResult`s keyed by seed (labels `d*_<seed>`)."""
    return [
        ConsistencyEntry(f"{prefix}_{seed}", r.best_design, r.best_value, seed)  # type: ignore[attr-defined]
        for seed, r in results_by_seed.items()
    ]
