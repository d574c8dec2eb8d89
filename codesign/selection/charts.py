"""The thesis's Fig. 9 charts as PNG files (matplotlib, Agg backend, imported on use).

  * `bar_chart_png` — Fig. 9 right: relative CoT change against the baseline per series (e.g.
    "Task 1 sim", "Task 2 sim"), one bar per design.
  * `radar_chart_png` — Fig. 9 left (and Fig. 10a/b): the design parameters normalised to their
    sampling ranges, one polygon per design.

Colours follow Fig. 9: purple d1n, blue d2n, green d1*, yellow d2*; other designs take further
colours of matplotlib's default cycle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from codesign.selection.errors import ReportError
from codesign.selection.reports import ComparisonTable
from geometry.design import THESIS, Design

DESIGN_COLOURS: dict[str, str] = {
    "d1n": "#7b3294",  # purple
    "d2n": "#2c7bb6",  # blue
    "d1star": "#1a9641",  # green
    "d2star": "#e6c619",  # yellow
}
_OTHER = ("#d7191c", "#fdae61", "#404040", "#a6611a", "#80cdc1", "#f1b6da")
_ALIASES = {"d1*": "d1star", "d2*": "d2star"}


def design_colours(names: list[str]) -> dict[str, str]:
    """The Fig. 9 colour of each named design; distinct other colours for the rest, in order."""
    out, k = {}, 0
    for name in names:
        key = _ALIASES.get(name.lower(), name.lower())
        if key in DESIGN_COLOURS:
            out[name] = DESIGN_COLOURS[key]
        else:
            out[name] = _OTHER[k % len(_OTHER)]
            k += 1
    return out


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: str | Path, dpi: int = 150) -> Path:
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(out, dpi=dpi, bbox_inches="tight")
    except OSError as exc:
        raise ReportError(f"cannot write chart {out}: {exc.strerror or exc}") from None
    return out


def bar_chart_png(
    series: Mapping[str, ComparisonTable], path: str | Path, *, metric: str = "cot", title: str = "",
    dpi: int = 150, omit_baseline: bool = False,
) -> Path:
    """Grouped bars of the `metric` change (%) against each table's baseline (Fig. 9 right).

    Args:
      series: label (e.g. "Task 1 sim") → the comparison table of that task/setting.
      path: the PNG to write.
      metric: "cot" or "cot_mech".
      title: the figure title.
      dpi: resolution of the PNG.
      omit_baseline: leave out the baseline's bars (0 % by definition; the zero line stands for it).

    Returns:
      The path written.
    """
    if not series:
        raise ReportError("bar_chart_png needs at least one comparison table")
    if metric not in ("cot", "cot_mech"):
        raise ReportError(f"metric = {metric!r}; allowed: cot, cot_mech")
    designs: list[str] = []
    for table in series.values():
        designs += [d for d in table.designs if d not in designs and not (omit_baseline and d == table.baseline)]
    if not designs:
        raise ReportError("bar_chart_png: no design besides the baseline to draw")
    # each group holds the designs its table has (no empty slot for a design of another task)
    groups = [[d for d in designs if d in table.changes(metric)] for table in series.values()]
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(max(5.6, 1.6 + 1.4 * len(series) * max(1, len(designs)) / 4), 3.6))
    width = 0.8 / max(len(g) for g in groups)
    x = np.arange(len(series))
    colours = design_colours(designs)
    labelled: set[str] = set()
    for i, (table, group) in enumerate(zip(series.values(), groups, strict=True)):
        for k, name in enumerate(group):
            v = table.changes(metric)[name]
            bars = ax.bar([x[i] + (k - (len(group) - 1) / 2) * width], [v], width, color=colours[name],
                          label=None if name in labelled else name)
            labelled.add(name)
            ax.bar_label(bars, labels=["" if math.isnan(v) else f"{v:+.1f}"], fontsize=7)
    ax.axhline(0.0, color="black", linewidth=0.8)
    ax.margins(y=0.18)  # room for the bar labels below the title
    ax.set_xticks(x, list(series))
    baseline = next(iter(series.values())).baseline
    ax.set_ylabel(f"{'CoT' if metric == 'cot' else 'CoT_mech'} change vs {baseline} [%]")
    ax.set_title(
        title or f"Relative {'CoT' if metric == 'cot' else 'CoT_mech'} change compared to {baseline}"
    )
    ax.legend(fontsize=8)
    out = _save(fig, path, dpi)
    plt.close(fig)
    return out


def normalised(design: Design) -> np.ndarray:
    """The design's parameters mapped to [0, 1] over its design space's sampling box."""
    return design.space.normalise(design.space_vector())


def space_of(designs: Mapping[str, Design]):
    """The one design space of `designs` (a chart or table shows one space's parameters)."""
    spaces = {d.space for d in designs.values() if isinstance(d, Design)}
    if len(spaces) > 1:
        raise ReportError(f"designs of {len(spaces)} design spaces ({', '.join(sorted(s.name for s in spaces))}) "
                          "cannot share one chart")
    return spaces.pop() if spaces else THESIS


def radar_chart_png(designs: Mapping[str, Design], path: str | Path, *, title: str = "", dpi: int = 150) -> Path:
    """One polygon per design over the five parameters, normalised to their ranges (Fig. 9 left).

    Args:
      designs: label → design, drawn in order.
      path: the PNG to write.
      title: the figure title.

    Returns:
      The path written.
    """
    if not designs:
        raise ReportError("radar_chart_png needs at least one design")
    plt = _pyplot()
    s = space_of(designs)
    angles = np.linspace(0.0, 2.0 * np.pi, s.dimension, endpoint=False)
    closed = np.append(angles, angles[0])
    fig, ax = plt.subplots(figsize=(4.2, 4.2), subplot_kw={"projection": "polar"})
    colours = design_colours(list(designs))
    for k, (name, design) in enumerate(designs.items()):
        if not isinstance(design, Design):
            raise ReportError(f"radar_chart_png: {name!r} is a {type(design).__name__}, not a Design")
        colour = colours[name]
        values = np.append(normalised(design), normalised(design)[0])
        width = max(1.2, 3.4 - 0.6 * k)  # earlier designs drawn wider, so coinciding edges stay visible
        ax.plot(closed, values, color=colour, linewidth=width, label=name)
        ax.fill(closed, values, color=colour, alpha=0.12)
    labels = [f"{p.symbol}\n[{lo:g}, {hi:g}]" for p, lo, hi in zip(s.parameters, s.box_low, s.box_high, strict=True)]
    ax.set_xticks(angles, labels, fontsize=8)
    ax.set_ylim(0.0, 1.0)
    ax.set_yticks([0.25, 0.5, 0.75, 1.0], ["", "", "", ""])
    ax.set_title(title or "Design parameters (normalised to their ranges)", fontsize=9)
    ax.legend(loc="upper right", bbox_to_anchor=(1.3, 1.1), fontsize=8)
    out = _save(fig, path, dpi)
    plt.close(fig)
    return out
