"""The `dogger` command line (typer). Each command group lives in its own module of this package
and imports its heavy libraries inside the command body, so `dogger --help` and the robot commands
work on a machine without JAX or cadquery."""

from __future__ import annotations

import importlib

import typer

app = typer.Typer(
    name="dogger",
    help="Co-design toolkit for the Dogger quadruped: design -> parts -> model -> policy -> robot.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Modules that add commands to `app` when imported (each defines `register(app)`).
_COMMAND_MODULES = (
    "codesign.cli.geometry_cmds",
    "codesign.cli.model_cmds",
    "codesign.cli.inertia_cmds",
    "codesign.cli.train_cmds",
    "codesign.cli.select_cmds",
    "codesign.cli.bundle_cmds",
    "codesign.cli.robot_cmds",
    "codesign.cli.study_cmds",
    "codesign.cli.view_cmds",
)


def _register_all() -> None:
    for name in _COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # command group not written yet
                continue
            raise
        module.register(app)


_register_all()


def main() -> None:
    from codesign.cli.compile_cache import configure

    configure()  # before any command imports jax
    app()
