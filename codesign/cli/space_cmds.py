"""`dogger space show|list`: what a design-space file declares, and the checks it passed.

Reads only: nothing is written. A bad file is one red line (file, parameter, rule) and exit 2.
"""

from __future__ import annotations

import typer
from rich.markup import escape
from rich.table import Table

from codesign.cli._common import console, refusals

space_app = typer.Typer(
    help="Design spaces (docs/design_spaces.md): a design's parameters, bounds and what each drives.",
    no_args_is_help=True)


def show(
    source: str = typer.Argument(..., metavar="FILE",
                                 help="A design-space .toml file, or the name of a shipped one (thesis)."),
) -> None:
    """Print each parameter (symbol, unit, bounds, nominal, resolution, off value, what it drives in
    the robot spec), the constraints and named designs, and the checks the file passed."""
    with refusals():
        from geometry.space import load_space

        space = load_space(source)
    console.print(f"[bold]design space {escape(space.name)}[/]  {escape(space.file)}")
    console.print(f"sha256 {space.sha256}")
    if space.description:
        console.print(escape(space.description))
    table = Table(title=f"vector [{', '.join(space.symbols.values())}]", title_justify="left")
    for col, justify in (("#", "right"), ("symbol", "left"), ("name", "left"), ("unit", "left"),
                         ("low", "right"), ("high", "right"), ("nominal", "right"), ("resolution", "right"),
                         ("off", "left"), ("drives", "left")):
        table.add_column(col, justify=justify)
    for i, p in enumerate(space.parameters):
        off = "-" if p.off is None else f"{p.show(p.off)} = {p.off_label}" + (
            f" (no {', '.join(p.removes)})" if p.removes else "")
        drives = ", ".join(("× " if d.kind == "scale" else "= ") + d.target for d in p.drives)
        table.add_row(str(i), p.symbol, p.name, p.unit or "-", p.show(p.low), p.show(p.high), p.show(p.nominal),
                      "-" if p.resolution is None else p.show(p.resolution), escape(off), escape(drives))
    console.print(table)
    console.print("drives: × scales a robot-spec length by the value, = sets a robot-spec value to it")
    for c in space.constraints:
        console.print(f"constraint {escape(c.name)}: {escape(c.text(space.symbols))}"
                      + (f"  ({escape(c.description)})" if c.description else ""))
    for name, values in space.designs:
        console.print(f"design {name} = [{', '.join(p.show(x) for p, x in zip(space.parameters, values))}]")
    for check in space.checks:
        console.print(f"[green]ok[/] {escape(check)}")


def list_spaces() -> None:
    """The design spaces shipped with dogger (give one by name or a file of your own)."""
    with refusals():
        from geometry.space import packaged_space, packaged_spaces

        for name in packaged_spaces():
            s = packaged_space(name)
            console.print(f"{name}  [{', '.join(s.symbols.values())}]  {escape(s.file)}  {escape(s.description)}")


def register(app: typer.Typer) -> None:
    space_app.command("show")(show)
    space_app.command("list")(list_spaces)
    app.add_typer(space_app, name="space")
