"""`dogger mjcf`: the MuJoCo model folder of a design."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from codesign.cli._common import console, refusals
from codesign.cli.geometry_cmds import DESIGN_HELP


def mjcf(
    design: str = typer.Option(..., "--design", "-d", help=f"Design: {DESIGN_HELP}."),
    out: Path = typer.Option(..., "--out", "-o", help="Output directory (created; must be empty)."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty output directory."),
    meshes: bool = typer.Option(True, "--meshes/--no-meshes", help="Visual meshes of the printed parts."),
    weighed: Optional[Path] = typer.Option(
        None, "--weighed", help="CSV of the printed parts' scale masses (part,mass_g[,count], as inertia-check): "
                                "build the model of the parts as printed."),
) -> None:
    """Write dogger.xml, scene.xml, scene_payload.xml, assets/ and a README for the design."""
    with refusals():
        from geometry import Design
        from mjcf_builder.writer import write_model_dir

        d = Design.parse(design)
        with console.status(f"building the model of {d.label()} ..."):
            s = write_model_dir(d, out, force=force, meshes=meshes, weighed=weighed)
    console.print(f"[bold]{s['label']}[/] → {out}: {s['total_mass_kg']:.3f} kg, nv {s['nv']}, "
                  f"{s['neq']} loop closures, {s['nu']} actuators")
    console.print(f"view it: python -m mujoco.viewer --mjcf {out / 'scene.xml'}")


def register(app: typer.Typer) -> None:
    app.command("mjcf")(mjcf)
