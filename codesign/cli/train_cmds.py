"""`dogger train` and `dogger policy eval`."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer
from rich.table import Table

from codesign.cli._common import console, err_console, quiet_mjx_import, refusals, require_backend

policy_app = typer.Typer(help="Evaluate trained policies.", no_args_is_help=True)


def _log_to_console() -> None:
    """The trainer's progress lines (about 100 per run), above the progress bar on a terminal."""
    import logging

    from rich.logging import RichHandler

    handler = RichHandler(console=console, show_path=False, show_level=False)
    logging.basicConfig(level=logging.WARNING, format="%(message)s", handlers=[handler])
    logging.getLogger("codesign.ppo").setLevel(logging.INFO)


def train(
    preset: str = typer.Option("smoke", "--preset", help="smoke (CI), quick (CPU minutes) or paper (Tab. VI, GPU)."),
    config: Optional[Path] = typer.Option(None, "--config", help="TOML with [ppo]/[env] tables overriding the preset."),
    out: Path = typer.Option(..., "--out", "-o", help="Run folder: config.toml, checkpoints, TensorBoard logs."),
    resume: bool = typer.Option(False, "--resume", help="Continue the run in --out from its last checkpoint."),
    steps: Optional[int] = typer.Option(None, "--steps", help="Override the preset's total env steps."),
    time_limit: Optional[float] = typer.Option(
        None, "--time-limit", help="Seconds of wall time (compilation included); then checkpoint and stop."),
    backend: Optional[str] = typer.Option(
        None, "--backend", help="Physics: jax (MJX, default) or warp (MuJoCo Warp, NVIDIA GPU; the warp extra)."),
) -> None:
    """Train the universal design-aware policy (PPO on the MJX quadruped)."""
    with refusals():
        from codesign import training

        if time_limit is not None and not time_limit > 0:
            raise ValueError(f"--time-limit = {time_limit} is out of range; allowed: > 0 seconds")
        overrides = {"num_timesteps": steps} if steps is not None else None
        env_overrides = {"backend": backend} if backend is not None else None
        # refuse bad input before any import of JAX/MJX
        _, env_cfg, _ = training.resolve(preset, config, overrides, env_overrides)
        require_backend(env_cfg.backend)
        _log_to_console()
        quiet_mjx_import()
        result = training.run(preset, out, config_file=config, resume=resume, overrides=overrides,
                              stop_after_s=time_limit, env_overrides=env_overrides)
    console.print(f"trained {result.env_steps:,} env steps in {result.iterations} iterations → {result.checkpoint}")
    if not result.complete:
        console.print(f"stopped at the time limit; continue with: dogger train --preset {preset} --out {out} --resume")


def evaluate(
    policy: Path = typer.Option(..., "--policy", help="A run folder or checkpoint file."),
    designs: str = typer.Option("d1n,d2n,d1star,d2star", "--designs",
                                help="Names, or designs (λ1,λ2,λ3,ø,o or name=value pairs) separated by ';'."),
    speed: float = typer.Option(0.5, "--speed", help="Forward command, m/s."),
    seconds: float = typer.Option(20.0, "--seconds", help="Episode length, s."),
    seed: int = typer.Option(0, "--seed"),
    backend: str = typer.Option("jax", "--backend", help="Physics: jax (MJX) or warp (MuJoCo Warp, NVIDIA GPU)."),
) -> None:
    """Forward tracking error, falls and reward terms of the policy on each design (no DR)."""
    with refusals():
        import numpy as np

        from codesign.bundle import check_policy_designs, policy_space
        from geometry import parse_designs

        ds = parse_designs(designs, policy_space(policy))
        check_policy_designs(policy, ds)
        if not 0 < seconds <= 600:
            raise ValueError(f"--seconds = {seconds} is out of range; allowed: 0 to 600")
        require_backend(backend)
        quiet_mjx_import()
        from codesign.evaluation import evaluate_policy

        rows = evaluate_policy(policy, ds, speed=speed, seconds=seconds, seed=seed, backend=backend)
    table = Table(title=f"{policy}: {speed} m/s forward for {seconds:g} s")
    for col in ("design", "vx mean", "|vx − cmd|", "fell", "CoT J/m", "P_mech W"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r["label"], f"{r['vx_mean']:.3f}", f"{r['tracking_error']:.3f}", "yes" if r["fell"] else "no",
                      f"{r['cot']:.1f}", f"{r['power_mech']:.1f}")
    console.print(table)
    from robot.plausibility import implausible

    for r in rows:
        for reason in implausible(distance_m=r["distance"], commanded_m=r["commanded"], cot=r["cot"],
                                  mech_energy_j=r["energy_mech_j"], fell=r["fell"]):
            err_console.print(f"[bold red]implausible:[/] {r['label']}: {reason}")
    del np


def bundle(
    policy: Path = typer.Option(..., "--policy", help="A run folder or checkpoint file."),
    design: str = typer.Option(..., "--design", "-d", help="The design the robot is built to."),
    out: Path = typer.Option(..., "--out", "-o", help="Bundle directory to create."),
    force: bool = typer.Option(False, "--force", help="Replace an existing bundle."),
    meshes: bool = typer.Option(True, "--meshes/--no-meshes", help="Visual meshes in the bundled model."),
    weighed: Optional[Path] = typer.Option(
        None, "--weighed", help="CSV of the printed parts' scale masses (part,mass_g[,count], as inertia-check): "
                                "build the model of the parts as printed."),
) -> None:
    """Policy as ONNX (normaliser inside) + deploy.toml + the design's MJCF + checksums, for the robot."""
    with refusals():
        import tempfile

        from codesign.bundle import check_policy_designs, deploy_params_from_spec, training_env, write_bundle
        from codesign.evaluation import checkpoint_file
        from codesign.ppo.export import policy_arrays
        from geometry import Design
        from mjcf_builder.writer import write_model_dir

        d = Design.parse(design)
        check_policy_designs(policy, [d])  # a design of another design space than the policy's: refused
        if out.exists() and not force:
            raise FileExistsError(f"{out} exists; pass --force to replace it")
        arrays = policy_arrays(checkpoint_file(policy))
        with tempfile.TemporaryDirectory() as tmp:
            model = write_model_dir(d, Path(tmp) / "mjcf", meshes=meshes, weighed=weighed)
            write_bundle(arrays, d.space_vector(), deploy_params_from_spec(d, env=training_env(policy)), Path(tmp) / "mjcf", out, overwrite=force,
                         manifest_extra={"weighed": model["weighed"]}, space=d.space)
    console.print(f"bundle for {d.label()} → {out} (policy.onnx, deploy.toml, model/, manifest.json)")
    console.print(f"try it on emulated motors: dogger robot sim {out} --schedule task1")


def register(app: typer.Typer) -> None:
    app.command("train")(train)
    app.command("bundle")(bundle)
    policy_app.command("eval")(evaluate)
    app.add_typer(policy_app, name="policy")
