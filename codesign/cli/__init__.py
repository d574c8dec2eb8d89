"""The `dogger` command line (typer). Each command group lives in its own module of this package
and imports its heavy libraries inside the command body, so `dogger --help` and the robot commands
work on a machine without JAX or cadquery."""

from __future__ import annotations

import importlib
import sys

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
    "codesign.cli.space_cmds",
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


# Top-level modules of each extra of pyproject.toml (the base install is numpy, python-can,
# onnxruntime, typer, rich, tomli-w: what a robot gets from `pip install dogger-codesign`).
EXTRA_OF_MODULE = {
    **dict.fromkeys(("cadquery", "OCP", "trimesh", "manifold3d", "lxml", "networkx", "yourdfpy"), "cad"),
    **dict.fromkeys(("mujoco", "scipy"), "sim"),
    **dict.fromkeys(("jax", "jaxlib", "flax", "optax", "tensorboardX", "onnx"), "train"),
    **dict.fromkeys(("optuna", "matplotlib", "psycopg2", "PIL"), "select"),
}


def missing_extra(exc: ModuleNotFoundError) -> str | None:
    """The one-line refusal for a module of an extra that is not installed, or None."""
    name = (exc.name or "").split(".")[0]
    extra = EXTRA_OF_MODULE.get(name)
    if extra is None:
        return None
    words = [a for a in sys.argv[1:] if not a.startswith("-")]
    groups = {g.name for g in app.registered_groups}
    command = " ".join(["dogger", *words[:2 if words and words[0] in groups else 1]])
    return (f"`{command}` needs the '{extra}' extra ({exc.name} is not installed): "
            f"pip install 'dogger-codesign[{extra}]'")


def main() -> None:
    from codesign.cli.compile_cache import configure

    configure()  # before any command imports jax
    try:
        app()
    except ModuleNotFoundError as exc:
        message = missing_extra(exc)
        if message is None:
            raise
        from codesign.cli._common import fail

        try:
            fail(message)
        except typer.Exit as done:
            sys.exit(done.exit_code)
