"""`dogger inertia-check` (mass properties from CAD, meshes, MJCF, scale and the user's CAD URDF) and
`dogger urdf` (the model as URDF for ROS)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Optional

import typer

from codesign.cli._common import console, refusals
from codesign.cli.geometry_cmds import DESIGN_HELP


def inertia_check(
    design: str = typer.Option(..., "--design", "-d", help=f"Design: {DESIGN_HELP}."),
    weighed: Optional[Path] = typer.Option(
        None, "--weighed", help="CSV of weighed printed parts: header part,mass_g[,count] (count pieces "
                                "weighed together, default 1)."),
    cad_urdf: Optional[Path] = typer.Option(
        None, "--cad-urdf", help="URDF exported from your own CAD (with <inertial>), compared link by link."),
    name_map: Optional[Path] = typer.Option(
        None, "--name-map",
        help='TOML with a \\[links] table our_body = "their_link" for --cad-urdf ("" skips a body); '
             "default: the link names of `dogger urdf`."),
    leg: str = typer.Option("all", "--leg", help="Leg(s) to list: FL, FR, RL, RR (comma-separated) or all."),
    mass_tol: float = typer.Option(1.0, "--mass-tol", help="Mass tolerance, % of the CAD value."),
    inertia_tol: float = typer.Option(2.0, "--inertia-tol",
                                      help="Inertia tolerance, % in the worst direction (principal moments and axes)."),
    com_tol: float = typer.Option(2.0, "--com-tol", help="CoM tolerance, mm."),
    as_json: bool = typer.Option(False, "--json", help="Print the report as JSON instead of tables."),
) -> None:
    """Mass, CoM and inertia of each body from the CAD solids, the meshes and the MJCF (and your CAD
    URDF), side by side. Exit 1 if a body is out of tolerance, 2 on bad input."""
    with refusals():
        from geometry import Design
        from mjcf_builder.inertia_check import Tolerances, legs_option, render, run_check

        d = Design.parse(design)
        legs = legs_option(leg)
        tol = Tolerances(mass_tol / 100.0, inertia_tol / 100.0, com_tol / 1000.0)
        with console.status(f"building the solids and meshes of {d.label()} ..."):
            report = run_check(d, legs=legs, weighed=weighed, cad_urdf=cad_urdf, name_map=name_map,
                               tolerances=tol)
    if as_json:
        typer.echo(json.dumps(report.to_dict(), indent=2))
    else:
        render(report, console)
    if not report.ok:
        raise typer.Exit(1)


def urdf(
    design: str = typer.Option(..., "--design", "-d", help=f"Design: {DESIGN_HELP}."),
    out: Path = typer.Option(..., "--out", "-o", help="Output directory (created; must be empty)."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty output directory."),
    meshes: bool = typer.Option(True, "--meshes/--no-meshes", help="Visual meshes of the printed parts."),
    weighed: Optional[Path] = typer.Option(
        None, "--weighed", help="CSV of the printed parts' scale masses (part,mass_g[,count], as inertia-check): "
                                "build the model of the parts as printed."),
    package: Optional[str] = typer.Option(
        None, "--package", help="ROS package name: mesh paths become package://NAME/meshes/..."),
    variant: str = typer.Option(
        "mimic", "--variant", help="mimic: passive hinges as <mimic> joints of the motors; open-loop: every "
                                   "hinge a plain joint, loops cut (pinocchio loads it)."),
) -> None:
    """Write dogger.urdf (links and inertials as the MJCF, loops as mimic joints), meshes/ and a README."""
    with refusals():
        from geometry import Design
        from mjcf_builder.urdf import write_urdf_dir

        d = Design.parse(design)
        with console.status(f"writing the URDF of {d.label()} ..."):
            s = write_urdf_dir(d, out, force=force, meshes=meshes, weighed=weighed, package=package, variant=variant)
    console.print(f"[bold]{s['label']}[/] → {s['path']}: {s['total_mass_kg']:.3f} kg, {s['links']} links "
                  f"({s['frame_links']} mimic frame links), {len(s['actuated_joints'])} motor joints, "
                  f"{len(s['mimic_joints'])} mimic joints, {len(s['meshes'])} meshes")
    console.print(f"closed loops ({s['variant']}): see {out / 'README.md'}")


def register(app: typer.Typer) -> None:
    app.command("inertia-check")(inertia_check)
    app.command("urdf")(urdf)
