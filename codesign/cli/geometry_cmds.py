"""`dogger export`: print files for a design."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from codesign.cli._common import console, refusals

DESIGN_HELP = ("a name (d1n, d2n, d1star, d2star), five numbers λ1,λ2,λ3,ø,o, name=value pairs "
               "(thigh_scale=0.9,wheel_diameter_mm=20: the others at their nominal; a first pair space=FILE "
               "picks a design space), or a .toml file")


def export(
    design: str = typer.Option(..., "--design", "-d", help=f"Design: {DESIGN_HELP}."),
    out: Path = typer.Option(..., "--out", "-o",
                             help="Output directory: created, or an existing empty one (a mount point, `.`) "
                                  "written into."),
    formats: str = typer.Option("stl,3mf,step", "--format", help="Comma-separated: stl, 3mf, step."),
    print_settings: Optional[Path] = typer.Option(None, "--print-settings",
                                                  help="TOML with a \\[print] table overriding the spec's "
                                                       "(layer_height, line_width, perimeters, "
                                                       "top_bottom_layers, infill, nozzle)."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty output directory."),
) -> None:
    """Write every printed part as STL/3MF (print pose) and STEP (design frame), build plates per
    material, PrusaSlicer configs and a manifest (masses, print settings, orientations, plates)."""
    with refusals():
        from geometry import Design
        from printable.settings import load_print_settings

        d = Design.parse(design)
        settings = load_print_settings(print_settings) if print_settings else None
        fmts = tuple(f.strip().lower() for f in formats.split(",") if f.strip())
        import cadquery  # noqa: F401  (imported before the clock starts: the budget is for the work)

        from printable.export import export_design

        t0 = time.perf_counter()
        with console.status(f"building and checking the parts of {d.label()} ..."):
            manifest = export_design(d, out, formats=fmts, force=force, settings=settings)
        elapsed = time.perf_counter() - t0
    _summary(manifest, out, elapsed)


def _summary(m: dict, out: Path, elapsed: float) -> None:
    table = Table(title=f"{m['design_label']}  →  {out}", title_justify="left")
    for col, justify in (("part", "left"), ("count", "right"), ("material", "left"),
                         ("printed g", "right"), ("solid g", "right"), ("print bbox mm", "right"),
                         ("slicer profile", "left")):
        table.add_column(col, justify=justify)
    for p in m["parts"]:
        table.add_row(p["name"], str(p["count"]), p["material"], f"{p['printed_mass_g']:.1f}",
                      f"{p['solid_mass_g']:.1f}", " × ".join(f"{x:.0f}" for x in p["bbox_mm"]),
                      p["print"]["slicer_profile"])
    console.print(table)
    mass = m["mass"]
    ps = m["print_settings"]
    console.print(
        f"robot mass {mass['total_kg']:.3f} kg (printed parts {mass['printed_kg'] * 1e3:.0f} g, "
        f"bought parts {mass['non_printed_kg']:.3f} kg) · print {ps['perimeters']} perimeters, "
        f"{ps['top_bottom_layers']} top/bottom layers, {ps['infill'] * 100:.0f} % infill · "
        f"checks passed: {sum(len(p['checks']) for p in m['parts']) + len(m['design_checks'])} · "
        f"{elapsed:.2f} s"
    )
    plates = ", ".join(f"{p['file']} ({len(p['objects'])})" for p in m["plates"])
    support = [p["name"] for p in m["parts"] if p["print"]["needs_support"]]
    console.print(f"parts lie on their largest face, centred on the bed; support needed (as PrusaSlicer finds "
                  f"it; their profiles turn it on): {', '.join(support) or 'none'} · plates: {plates}")


def register(app: typer.Typer) -> None:
    app.command("export")(export)
