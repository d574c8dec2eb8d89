"""`dogger train` and `dogger policy eval`."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from codesign.cli._common import console, quiet_mjx_import, refusals

policy_app = typer.Typer(help="Evaluate trained policies.", no_args_is_help=True)


def train(
    preset: str = typer.Option("smoke", "--preset", help="smoke (CI), quick (CPU minutes) or paper (Tab. VI, GPU)."),
    config: Optional[Path] = typer.Option(None, "--config", help="TOML with [ppo]/[env] tables overriding the preset."),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder: config.toml, checkpoints, TensorBoard logs."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last checkpoint."),
    steps: Optional[int] = typer.Option(None, "--steps", help="Override the preset's total env steps."),
) -> None:
    """Train the universal design-aware policy (PPO on the MJX quadruped)."""
    with refusals():
        from codesign import training

        overrides = {"num_timesteps": steps} if steps is not None else None
        training.resolve(preset, config, overrides)  # refuse bad input before any import of JAX/MJX
        quiet_mjx_import()
        result = training.run(preset, out, config_file=config, resume=resume, overrides=overrides)
    console.print(f"trained {result.env_steps:,} env steps in {result.iterations} iterations → {result.checkpoint}")


def evaluate(
    policy: Path = typer.Option(..., "--policy", help="A run folder or checkpoint file."),
    designs: str = typer.Option("d1n,d2n,d1star,d2star", "--designs", help="Names or λ1,λ2,λ3,ø,o;..."),
    speed: float = typer.Option(0.5, "--speed", help="Forward command, m/s."),
    seconds: float = typer.Option(20.0, "--seconds", help="Episode length, s."),
    seed: int = typer.Option(0, "--seed"),
) -> None:
    """Forward tracking error, falls and reward terms of the policy on each design (no DR)."""
    with refusals():
        import numpy as np

        from geometry import parse_designs

        ds = parse_designs(designs)
        if not 0 < seconds <= 600:
            raise ValueError(f"--seconds = {seconds} is out of range; allowed: 0 to 600")
        quiet_mjx_import()
        from codesign.evaluation import evaluate_policy

        rows = evaluate_policy(policy, ds, speed=speed, seconds=seconds, seed=seed)
    table = Table(title=f"{policy}: {speed} m/s forward for {seconds:g} s")
    for col in ("design", "vx mean", "|vx − cmd|", "fell", "CoT J/m", "P_mech W"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r["label"], f"{r['vx_mean']:.3f}", f"{r['tracking_error']:.3f}", "yes" if r["fell"] else "no",
                      f"{r['cot']:.1f}", f"{r['power_mech']:.1f}")
    console.print(table)
    del np


def register(app: typer.Typer) -> None:
    app.command("train")(train)
    policy_app.command("eval")(evaluate)
    app.add_typer(policy_app, name="policy")
