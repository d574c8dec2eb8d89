"""Sim-to-sim agreement: `dogger robot sim` (C MuJoCo plant, emulated CyberGear motors, the 50 Hz runtime
through the CAN path) against `dogger evaluate` (MJX) on the same designs, task and seed.

For each design a bundle is written exactly as `dogger bundle` writes one (the deploy.toml defaults,
stand-up ramp included), the task's per-step commands become the runtime's schedule (which starts
when the ramp ends), and the plant's window after the ramp is compared with the MJX episode of the
same length. The task's random disturbances (pushes, observation noise, spring-offset noise) exist
only in MJX, so `agreement_task` switches them off unless asked to keep them (docs/robot.md gives
both). `bench/sim_agreement.py` prints the table; `tests/robot/test_sim_agreement.py` checks two designs.
"""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from codesign.task import Disturbances, Task, load_task
from geometry.design import Design

PACKAGED_POLICY = Path(__file__).resolve().parent / "policies" / "universal"
NAMED_DESIGNS = ("d1n", "d2n", "d1star", "d2star")
COT_GOAL = 0.05  # per design, relative
SPEARMAN_GOAL = 0.9
NO_DISTURBANCES = Disturbances(kick_velocity_mps=0.0, push_interval_steps=10, observation_noise=False,
                               spring_offset_noise=False)


def agreement_task(task: str | Task, steps: int | None = None, *, disturbances: bool = False) -> Task:
    """`task` cut to `steps` control steps, without its disturbances unless `disturbances`."""
    t = load_task(task) if not isinstance(task, Task) else task
    changes: dict[str, Any] = {}
    if steps is not None:
        changes["episode_steps"] = int(steps)
        changes["name"] = f"{t.name}_{int(steps)}"
    if not disturbances:
        changes["disturbances"] = NO_DISTURBANCES
        changes["name"] = changes.get("name", t.name) + "_nodist"
    else:  # kept in the MJX evaluation (the plant has none)
        changes["disturbances"] = dataclasses.replace(t.disturbances, in_evaluation=True)
    return dataclasses.replace(t, **changes)


def random_designs(n: int, seed: int = 0) -> list[Design]:
    """`n` designs drawn uniformly from the box (ø snapped as the design bank does), seeded."""
    from codesign.env.bank import sample_designs

    return [Design.from_vector(v) for v in sample_designs(n, np.random.default_rng(seed))] if n else []


def write_design_bundle(design: Design, out: Path, policy: Path = PACKAGED_POLICY, *, meshes: bool = False) -> Path:
    """A bundle of `policy` for `design`, as `dogger bundle` writes it (visual meshes off by default:
    they have no mass and no contacts)."""
    from codesign.bundle import deploy_params_from_spec, training_env, write_bundle
    from codesign.evaluation import checkpoint_file
    from codesign.ppo.export import policy_arrays
    from mjcf_builder.writer import write_model_dir

    with tempfile.TemporaryDirectory() as tmp:
        write_model_dir(design, Path(tmp) / "mjcf", meshes=meshes)
        return write_bundle(policy_arrays(checkpoint_file(policy)), design.space_vector(),
                            deploy_params_from_spec(design, env=training_env(policy)), Path(tmp) / "mjcf", out,
                            overwrite=True, space=design.space)


def sim_bundle(bundle_dir: Path, task: Task, seed: int = 0, *, telemetry=None):
    """`dogger robot sim BUNDLE --schedule TASK --seed SEED` in-process: the `SimReport`."""
    from robot.bundle import load_bundle
    from robot.commands import ScheduleSource
    from robot.sim import simulate

    b = load_bundle(bundle_dir)
    schedule = ScheduleSource.from_steps(task.commands(seed), task.control_dt, b.config.command_bounds, task.name)
    payload = b.root / "model" / "scene_payload.xml"
    model = payload if task.payload_kg > 0 and payload.is_file() else None
    return simulate(b, schedule, telemetry=telemetry, model_path=model, energy_mode=task.measure.energy,
                    distance_mode=task.measure.distance)


def evaluate(policy: Path, task: Task, designs: Sequence[Design], seed: int = 0, *, batch: int | None = None) -> list:
    """`dogger evaluate`'s figures (MJX, common random numbers): an `EvalResult` per design.

    The designs run in batches of `batch` (default: all in one); the compiled episode stays cached
    in this process per (policy, task, batch), so `robot report` and a test reuse it."""
    import hashlib

    from codesign.evaluation import checkpoint_file
    from codesign.study.evaluators import evaluator_for

    ckpt = checkpoint_file(policy)
    sha = hashlib.sha256(ckpt.read_bytes()).hexdigest()
    vectors = np.array([d.as_vector() for d in designs])
    return evaluator_for(ckpt, sha, task, batch or len(designs),
                         disturbances=task.disturbances.in_evaluation)(vectors, seed)


def _pct(a: float, b: float) -> float:
    """(a − b)/b in %."""
    return 100.0 * (a - b) / b if b and math.isfinite(a) and math.isfinite(b) else math.nan


def compare(policy: Path, task: Task, designs: Sequence[Design], seed: int = 0, *,
            work: Path | None = None, progress=None, batch: int | None = None) -> list[dict[str, Any]]:
    """One row per design: MJX vs robot-sim distance, energy, CoT (and CoT_mech), differences in %."""
    mjx = evaluate(policy, task, designs, seed, batch=batch)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(work or tmp)
        for i, (d, ev) in enumerate(zip(designs, mjx)):
            bundle = write_design_bundle(d, root / f"bundle_{i}", policy)
            sim = sim_bundle(bundle, task, seed)
            # both sides by the task's [measure] definitions (robot.measure): Δs the route walked,
            # E_mech by the task's accounting; the other accounting is kept beside it
            mech_wh = sim.mech_energy_sampled_wh if sim.energy_mode == "sampled" else sim.mech_energy_wh
            system_wh = sim.energy_model_wh - sim.mech_energy_wh
            row = {
                "design": d.label(), "vector": d.as_vector().tolist(), "task": task.name, "seed": seed,
                "mjx": {"distance_m": ev.distance, "energy_wh": ev.energy_wh, "energy_mech_wh": ev.energy_mech_wh,
                        "cot": ev.cot, "cot_mech": ev.cot_mech, "fell": ev.fell},
                "sim": {"distance_m": sim.distance_m, "energy_wh": mech_wh + system_wh,
                        "energy_mech_wh": mech_wh, "cot": sim.cot_j_per_m, "cot_mech": sim.cot_mech_j_per_m,
                        "path_distance_m": sim.path_distance_m, "energy_mode": sim.energy_mode,
                        "energy_integral_wh": sim.energy_model_wh, "energy_board_wh": sim.energy_wh,
                        "energy_mech_integral_wh": sim.mech_energy_wh, "cot_integral": sim.cot_integral_j_per_m,
                        "cot_sampled": sim.cot_sampled_j_per_m,
                        "seconds": sim.seconds, "trips": [t.kind for t in sim.run.trips],
                        "implausible": sim.implausible, "base_height_m": sim.base_height_m},
            }
            row["diff_pct"] = {k: _pct(row["sim"][k], row["mjx"][k])
                               for k in ("distance_m", "energy_wh", "energy_mech_wh", "cot", "cot_mech")}
            row["diff_pct"]["cot_integral"] = _pct(sim.cot_integral_j_per_m, ev.cot)
            rows.append(row)
            if progress is not None:
                progress(row)
    return rows


def spearman(a: Sequence[float], b: Sequence[float]) -> float:
    """Spearman's rank correlation (average ranks for ties)."""
    def ranks(x):
        x = np.asarray(x, dtype=float)
        order = np.argsort(x, kind="mergesort")
        r = np.empty(len(x))
        r[order] = np.arange(len(x), dtype=float)
        for v in np.unique(x):  # ties share their mean rank
            r[x == v] = r[x == v].mean()
        return r

    ra, rb = ranks(a), ranks(b)
    if len(ra) < 2 or ra.std() == 0 or rb.std() == 0:
        return math.nan
    return float(np.corrcoef(ra, rb)[0, 1])


def summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Spearman of CoT across the designs, the largest |CoT difference| and whether the goals hold."""
    cot_mjx = [r["mjx"]["cot"] for r in rows]
    cot_sim = [r["sim"]["cot"] for r in rows]
    worst = max((abs(r["diff_pct"]["cot"]) for r in rows), default=math.nan)
    rho = spearman(cot_mjx, cot_sim) if len(rows) > 2 else math.nan
    rho_int = spearman(cot_mjx, [r["sim"]["cot_integral"] for r in rows]) if len(rows) > 2 else math.nan
    return {"designs": len(rows), "spearman_cot": rho, "spearman_cot_integral": rho_int,
            "max_abs_cot_diff_pct": worst,
            "within_5pct": sum(abs(r["diff_pct"]["cot"]) <= 100 * COT_GOAL for r in rows),
            "goal_met": bool(worst <= 100 * COT_GOAL and (len(rows) <= 2 or rho >= SPEARMAN_GOAL))}


def markdown(rows: list[dict[str, Any]], summ: dict[str, Any]) -> str:
    head = ("| design | Δs MJX m | Δs sim m | Δs % | E MJX Wh | E sim Wh | E % | E_mech % | CoT MJX | CoT sim "
            "| CoT % | CoT_mech MJX | CoT_mech sim | CoT sim, Eq. 4 integral | % |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        m, s, p = r["mjx"], r["sim"], r["diff_pct"]
        lines.append(f"| {r['design']} | {m['distance_m']:.2f} | {s['distance_m']:.2f} | {p['distance_m']:+.1f} "
                     f"| {m['energy_wh']:.4f} | {s['energy_wh']:.4f} | {p['energy_wh']:+.1f} | {p['energy_mech_wh']:+.1f} "
                     f"| {m['cot']:.1f} | {s['cot']:.1f} | {p['cot']:+.1f} | {m['cot_mech']:.1f} | {s['cot_mech']:.1f} "
                     f"| {s['cot_integral']:.1f} | {p['cot_integral']:+.1f} |")
    lines.append("")
    lines.append(f"Spearman (CoT, {summ['designs']} designs): {summ['spearman_cot']:.3f}; "
                 f"largest |CoT difference| {summ['max_abs_cot_diff_pct']:.1f} %; "
                 f"{summ['within_5pct']}/{summ['designs']} within 5 %. With the sim's Eq. 4 integral: Spearman "
                 f"{summ['spearman_cot_integral']:.3f}")
    return "\n".join(lines)
