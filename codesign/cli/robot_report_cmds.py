"""`dogger robot report TELEMETRY --distance M`: a run's telemetry as the thesis's hardware row
(Tab. XIII / XV), beside `dogger evaluate`'s figures for the same design, task and seed (Tab. XIV / XVI).

From the telemetry (JSON lines that `robot run` or `robot sim` write with `--telemetry-file`, 25 Hz):

* the window: from the end of the stand-up ramp (first sample + deploy.toml `control.stand_up_s`,
  when the schedule's clock starts) to the last sample before any trip into damping;
* Δs: the distance the user measured (`--distance`); the log's own estimate beside it is the
  commanded distance ∫|(vx, vy)| dt (the robot has no odometry);
* E: the power board's energy counter over the window;
* E_mech and CoT_mech: Eq. 4 on the motors' feedback (τ, q̇) of every sample, summed as Eq. 8;
  E_model = E_mech + P_system·T;
* CoT = E / Δs (E_model / Δs without a power board), and E_model / Δs, which is on the evaluation's own
  accounting (Eq. 8 at the control rate) and is the one held against the evaluation's CoT by the
  plausibility check: a power board measures the integral of the motors' power, which in the
  simulation is 1.5-2x the end-of-period samples the evaluation sums (docs/robot.md).

The evaluation runs the task (cut to the logged window when that is shorter) on MJX for the bundle's
design, unless `--no-evaluate`.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Optional

import typer

from codesign.cli._common import console, err_console, fail, refusals

WH = 3600.0


class TelemetryError(ValueError):
    """A telemetry file that cannot be read as a run."""


def read_telemetry(path: Path) -> list[dict[str, Any]]:
    """The samples of a JSON-lines telemetry file, in time order."""
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as exc:
        raise TelemetryError(f"{path}: cannot read: {exc.strerror or exc}") from None
    samples = []
    for no, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            s = json.loads(line)
        except json.JSONDecodeError as exc:
            raise TelemetryError(f"{path}: line {no}: not JSON ({exc.msg})") from None
        missing = [k for k in ("t", "state", "cmd", "qd", "tau") if k not in s] if isinstance(s, dict) else ["all"]
        if missing:
            raise TelemetryError(f"{path}: line {no}: not a telemetry sample (missing {', '.join(missing)})")
        samples.append(s)
    if len(samples) < 2:
        raise TelemetryError(f"{path}: {len(samples)} sample(s); a run needs at least 2")
    return sorted(samples, key=lambda s: s["t"])


def hardware_row(samples: list[dict[str, Any]], *, stand_up_s: float, power_model, distance_m: float | None) -> dict:
    """Tab. XIII's row from telemetry samples (see the module docstring)."""
    import numpy as np

    from robot.energy import motor_power

    t0 = samples[0]["t"]
    running = []
    for s in samples:
        if s["state"] != "running":
            break  # a trip: the run ends there
        if s["t"] >= t0 + stand_up_s - 1e-6:
            running.append(s)
    if len(running) < 2:
        raise TelemetryError(f"the log has {len(running)} running sample(s) after the {stand_up_s:g} s stand-up")
    t = np.array([s["t"] for s in running])
    dt = np.diff(t)
    dt = np.append(dt, np.median(dt))  # each sample stands for the period up to the next one
    seconds = float(dt.sum())
    tau = np.array([s["tau"] for s in running], dtype=float)
    qd = np.array([s["qd"] for s in running], dtype=float)
    e_mech = float(np.sum(motor_power(np, tau, qd, power_model) * dt))
    e_model = e_mech + power_model.system_power_w * seconds
    board = [s.get("energy_wh") for s in (running[0], running[-1])]
    e_board = None if None in board else (board[1] - board[0]) * WH
    cmds = [s["cmd"] for s in running]
    estimate = float(sum(math.hypot(c[0], c[1]) * d for c, d in zip(cmds, dt)))
    ds = estimate if distance_m is None else float(distance_m)
    energy = e_board if e_board is not None else e_model
    # E_mech as the thesis computes it on the hardware (App. E): the board's E minus P_system·T; from
    # the motors' telemetry (Eq. 4 at the log's rate) only when there is no board
    e_mech_hw = e_board - power_model.system_power_w * seconds if e_board is not None else e_mech
    per = (lambda e: e / ds if ds > 0 else math.inf)
    trips = [s["reason"] for s in samples if s["state"] != "running" and s.get("reason")]
    return {"seconds": seconds, "samples": len(running), "rate_hz": len(running) / seconds if seconds else 0.0,
            "distance_m": ds, "distance_measured": distance_m is not None, "distance_estimate_m": estimate,
            "commanded_m": estimate,
            "energy_wh": energy / WH, "energy_board_wh": None if e_board is None else e_board / WH,
            "energy_model_wh": e_model / WH, "energy_mech_wh": e_mech_hw / WH, "energy_mech_telemetry_wh": e_mech / WH,
            "cot": per(energy), "cot_model": per(e_model), "cot_mech": per(e_mech_hw),
            "trip": trips[0] if trips else None}


def _pct(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)) or b == 0:
        return None
    return 100.0 * (a - b) / b


def report(
    telemetry: Path = typer.Argument(..., help="telemetry JSON lines (robot run/sim --telemetry-file)"),
    distance: Optional[float] = typer.Option(None, "--distance", help="Δs measured on the floor, m "
                                             "(default: the log's estimate, the commanded distance)"),
    bundle: Path = typer.Option(..., "--bundle", help="the bundle that ran (design, stand-up, power constants)"),
    task: Optional[str] = typer.Option(None, "--task", help="the task it ran (task1, task2 or a task .toml), "
                                       "for `dogger evaluate`'s figures"),
    seed: int = typer.Option(0, "--seed", help="the task's seed"),
    policy: Optional[Path] = typer.Option(None, "--policy", help="run folder of the bundle's policy "
                                          "(default: the shipped universal policy)"),
    evaluate: bool = typer.Option(True, "--evaluate/--no-evaluate", help="run the MJX evaluation beside it"),
    as_json: bool = typer.Option(False, "--json", help="print the rows as JSON"),
) -> None:
    """A run's telemetry as the thesis's hardware row (Δs, E, E_mech, CoT, CoT_mech), beside the evaluation."""
    from robot.bundle import load_bundle
    from robot.plausibility import implausible

    with refusals():
        if distance is not None and not (math.isfinite(distance) and distance >= 0):
            fail(f"--distance = {distance} is out of range; allowed: a distance >= 0 m")
        b = load_bundle(bundle)
        cfg = b.config
        samples = read_telemetry(telemetry)
        row = hardware_row(samples, stand_up_s=cfg.control.stand_up_s, power_model=cfg.power_model,
                           distance_m=distance)
        ev = None
        if evaluate and task is not None:
            from codesign.cli._common import quiet_mjx_import
            from codesign.sim_agreement import PACKAGED_POLICY
            from codesign.sim_agreement import evaluate as mjx_evaluate
            from codesign.task import load_task
            from geometry import Design

            loaded = load_task(task)
            steps = int(round(row["seconds"] / loaded.control_dt))
            if steps < loaded.episode_steps:
                import dataclasses

                loaded = dataclasses.replace(loaded, episode_steps=steps)
            quiet_mjx_import()
            from geometry.space import space_from_record

            # the bundle's design over its space (the manifest's record, verified by its sha256)
            design = Design.from_vector(cfg.design.vector, space_from_record(b.manifest['design_space'])
                                        if cfg.design.over_space else None)
            result = mjx_evaluate(policy or PACKAGED_POLICY, loaded, [design], seed, batch=1)[0]
            ev = {"task": loaded.name, "steps": loaded.episode_steps, "distance_m": result.distance,
                  "energy_wh": result.energy_wh, "energy_mech_wh": result.energy_mech_wh, "cot": result.cot,
                  "cot_mech": result.cot_mech, "fell": result.fell}
    reasons = implausible(distance_m=row["distance_m"], commanded_m=row["commanded_m"], cot=row["cot"],
                          mech_energy_j=row["energy_mech_wh"] * WH, reference_cot=None if ev is None else ev["cot"],
                          compared_cot=row["cot_model"])
    if row["trip"]:
        reasons.insert(0, f"the run tripped: {row['trip']}")
    diffs = {} if ev is None else {k: _pct(row[k], ev[k]) for k in
                                   ("distance_m", "energy_wh", "energy_mech_wh", "cot", "cot_mech")}
    if ev is not None:
        diffs["cot_model"] = _pct(row["cot_model"], ev["cot"])
    if as_json:
        typer.echo(json.dumps({"design": list(cfg.design.vector), "robot": row, "evaluate": ev,
                               "diff_pct": diffs, "implausible": reasons}, indent=2))
    else:
        _print(row, ev, diffs, list(cfg.design.vector))
    for reason in reasons:
        err_console.print(f"[bold red]implausible:[/] {reason}")
    if reasons:
        raise typer.Exit(1)


def _print(row: dict, ev: dict | None, diffs: dict, design: list[float]) -> None:
    from rich.table import Table

    f = lambda x, d=2: "n/a" if x is None else ("inf" if math.isinf(x) else f"{x:.{d}f}")  # noqa: E731
    p = lambda k: "" if not diffs or diffs.get(k) is None else f"{diffs[k]:+.1f} %"  # noqa: E731
    table = Table(title=f"design {','.join(f'{v:g}' for v in design)}: {row['seconds']:.1f} s after the stand-up, "
                        f"{row['samples']} samples ({row['rate_hz']:.0f} Hz)")
    for col in ("", "robot (log)", "evaluate (MJX)" if ev else "", "difference" if ev else ""):
        table.add_column(col, justify="right")
    src = "measured" if row["distance_measured"] else "estimate"
    e_src = "power board" if row["energy_board_wh"] is not None else "Eq. 2-4, no power board"
    rows = [(f"Δs [m] ({src})", f(row["distance_m"]), ev and f(ev["distance_m"]), p("distance_m")),
            ("Δs log estimate [m] (commanded)", f(row["distance_estimate_m"]), "", ""),
            (f"E [Wh] ({e_src})", f(row["energy_wh"], 4), ev and f(ev["energy_wh"], 4), p("energy_wh")),
            ("E_mech [Wh] (motor feedback)", f(row["energy_mech_wh"], 4), ev and f(ev["energy_mech_wh"], 4),
             p("energy_mech_wh")),
            ("CoT [J/m]", f(row["cot"]), ev and f(ev["cot"]), p("cot")),
            ("CoT [J/m] (E_mech from feedback + P_system·T)", f(row["cot_model"]), ev and f(ev["cot"]),
             p("cot_model")),
            ("CoT_mech [J/m]", f(row["cot_mech"]), ev and f(ev["cot_mech"]), p("cot_mech"))]
    for r in rows:
        table.add_row(*(c or "" for c in r))
    console.print(table)
    if ev is not None:
        console.print(f"evaluate: task {ev['task']} ({ev['steps']} steps), the bundle's design"
                      + (", [red]fell[/]" if ev["fell"] else ""))

