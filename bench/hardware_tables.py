"""The simulation against the only real-robot data there is: the thesis's hardware tables.

Runs d1n, d2n, d1star and d2star with a policy on task 1 and on task 2's evaluation sequence
(task2_eval: the runs of Tab. XV), as `dogger evaluate` runs them (the task's evaluation protocol:
no pushes unless the task says so), and prints, per task, the hardware (Tab. XIII / XV), the
thesis's simulation (Tab. XIV / XVI) and this project's figures under each energy accounting and
power model from the same episode:

  sampled             Eq. 8: Eq. 4 once per 20 ms control step (the thesis's accounting)
  integral            Eq. 4 over every 4 ms physics step (what a power board integrates)
  sampled, datasheet  / integral, datasheet: Eq. 4's terms with the CyberGear's datasheet read as a
                      3-phase machine (HARDWARE.md §2, derived): winding loss 1.5·(τ/K_T)²·R_line
                      (R is line-to-line), back-EMF term √3·K_v·τ·q̇/K_T (K_v line-to-line rms)

Then the goals of issue 28 per row (Δs within 5 %, CoT change vs d1n within 3 points, the
hardware's order, E within 10 %), met or missed. Exit 0 whether or not they are met (it measures).

    python bench/hardware_tables.py [--policy codesign/policies/universal] [--tasks task1,task2]
        [--seed 0] [--disturbances] [--distance floor|path] [--json out.json]

About 3.5 min per task on this 2-core CPU (4 designs × 6000 steps, the compile included).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from codesign import hardware_tables as ht  # noqa: E402
from robot.energy import P_SYSTEM_W  # noqa: E402
from robot.measure import JOULES_PER_WH, distance  # noqa: E402

DATASHEET_COPPER = 1.5  # 3 phases × (R_line / 2) per phase
DATASHEET_EMF = math.sqrt(3.0)  # line-to-line K_v: P = √3·K_v·I·ω
VARIANTS = {  # name -> (which samples, factor on the winding loss, factor on the back-EMF term)
    "sampled": ("", 1.0, 1.0),
    "integral": ("_mean", 1.0, 1.0),
    "sampled, datasheet": ("", DATASHEET_COPPER, DATASHEET_EMF),
    "integral, datasheet": ("_mean", DATASHEET_COPPER, DATASHEET_EMF),
}


def rows_of(ep, dt: float, distance_mode: str) -> dict[str, dict[str, ht.Row]]:
    """variant -> design -> Row, all from one episode."""
    out: dict[str, dict[str, ht.Row]] = {}
    steps = ep.power_mech.shape[1]
    seconds = steps * dt
    for name, (which, kc, ke) in VARIANTS.items():
        rows = {}
        for i, d in enumerate(ht.DESIGNS):
            power = kc * ep.power_terms["copper" + which][i] + ke * ep.power_terms["emf" + which][i]
            e_mech = float(power.sum() * dt)
            e = e_mech + P_SYSTEM_W * seconds
            ds = distance(ep.xy[i], dt, distance_mode)
            rows[d] = ht.Row(ds, e / JOULES_PER_WH, e_mech / JOULES_PER_WH, e / ds if ds > 0 else math.inf)
        out[name] = rows
    return out


def phases(ep, commands: np.ndarray) -> dict[str, dict[str, float]]:
    """Mean P_mech (sampled, W) per design while commanded to stand and while commanded to walk."""
    still = np.all(commands == 0.0, axis=1)
    out = {}
    for i, d in enumerate(ht.DESIGNS):
        p = ep.power_mech[i]
        out[d] = {"standing_w": float(p[still].mean()) if still.any() else math.nan,
                  "walking_w": float(p[~still].mean()) if (~still).any() else math.nan}
    return out


def static_torques() -> str:
    """The motors' static torques at `home` (C MuJoCo, the keyframe's feed-forward, 2 s settled) and
    the 12 motors' winding loss: what standing costs each design in the model."""
    from geometry.design import Design
    from mjcf_builder.standing import settled_torques
    from robot.energy import PowerModel

    pm = PowerModel()
    lines = ["| design | hip abduction N·m | hip pitch N·m | knee N·m | winding loss W |", "|---|---|---|---|---|"]
    for name in ht.DESIGNS + ("1,1,1,50,10",):
        forces = settled_torques(Design.named(name) if "," not in name else Design.parse(name))
        f = forces.mean(axis=0)
        loss = float(((forces / pm.torque_constant) ** 2).sum() * pm.resistance_ohm)
        lines.append(f"| {name} | {f[0]:+.2f} | {f[1]:+.2f} | {f[2]:+.2f} | {loss:.1f} |")
    return "\n".join(lines)


def table(task: str, variants: dict[str, dict[str, ht.Row]], fell: dict[str, bool]) -> str:
    hw, th = ht.HARDWARE[task], ht.THESIS_SIM[task]
    cols = {"hardware": hw, "thesis sim": th} | variants
    lines = [f"### {task} (evaluated on {ht.EVALUATION_TASK[task]})", "",
             "| design | quantity | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for d in ht.DESIGNS:
        for q, fmt in (("distance_m", "{:.2f}"), ("energy_wh", "{:.3f}"), ("energy_mech_wh", "{:.3f}"),
                       ("cot", "{:.1f}")):
            cells = []
            for rows in cols.values():
                v = getattr(rows[d], q)
                cells.append("—" if v is None else fmt.format(v))
            label = {"distance_m": "Δs m", "energy_wh": "E Wh", "energy_mech_wh": "E_mech Wh", "cot": "CoT J/m"}[q]
            lines.append(f"| {d}{' (fell)' if fell.get(d) else ''} | {label} | " + " | ".join(cells) + " |")
        if d != ht.BASELINE:
            lines.append(f"| {d} | CoT vs d1n % | " + " | ".join(f"{ht.change_pct(r, d):+.1f}" for r in cols.values())
                         + " |")
    lines += ["", "| goal | " + " | ".join(list(cols)[1:]) + " |", "|---|" + "---|" * (len(cols) - 1)]
    verdicts = {name: ht.judge(task, rows) for name, rows in list(cols.items())[1:]}

    def cell(v, key, fmt):
        return ", ".join(fmt(d, v["designs"][d]) for d in ht.DESIGNS) + (" ✓" if v["met"][key] else " ✗")

    lines.append("| Δs within 5 % of hardware | " + " | ".join(
        cell(v, "distance", lambda d, p: f"{p['distance_pct']:+.0f}") for v in verdicts.values()) + " |")
    lines.append("| CoT change within 3 points | " + " | ".join(
        cell(v, "change", lambda d, p: f"{p['change_error_points']:+.1f}") for v in list(verdicts.values())) + " |")
    lines.append("| E within 10 % | " + " | ".join(
        cell(v, "energy", lambda d, p: f"{p['energy_pct']:+.0f}") for v in verdicts.values()) + " |")
    lines.append("| hardware's order " + " < ".join(ht.order(hw)) + " | " + " | ".join(
        " < ".join(v["order"]) + (" ✓" if v["order_ok"] else " ✗") for v in verdicts.values()) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default=str(Path(__file__).resolve().parents[1] / "codesign/policies/universal"))
    ap.add_argument("--tasks", default="task1,task2")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--disturbances", action="store_true", help="keep the task's pushes and noise (selection's)")
    ap.add_argument("--distance", default="floor", choices=("floor", "path"))
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--no-static", action="store_true", help="skip the static torques at home")
    args = ap.parse_args()
    from codesign.cli._common import quiet_mjx_import

    quiet_mjx_import()
    from codesign.selection.mjx_evaluator import MjxEvaluator
    from codesign.task import load_task
    from geometry.design import Design

    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    bad = [t for t in tasks if t not in ht.HARDWARE]
    if bad:
        print(f"--tasks: {', '.join(bad)} has no hardware table; allowed: {', '.join(ht.HARDWARE)}", file=sys.stderr)
        return 2
    if not args.no_static:
        print("### What standing costs in the model (home, 2 s settled; per-leg means)\n")
        print(static_torques() + "\n", flush=True)
    vectors = np.array([Design.named(d).as_vector() for d in ht.DESIGNS])
    report: dict = {"policy": args.policy, "seed": args.seed, "disturbances": args.disturbances,
                    "distance": args.distance, "tasks": {}}
    for name in tasks:
        task = load_task(ht.EVALUATION_TASK[name])
        t0 = time.monotonic()
        ev = MjxEvaluator(args.policy, task, pad=False, disturbances=args.disturbances)
        results = ev(vectors, args.seed)
        ep = ev.last_episode
        variants = rows_of(ep, ep.dt, args.distance)
        fell = {d: bool(r.fell) for d, r in zip(ht.DESIGNS, results)}
        print(table(name, variants, fell))
        split = phases(ep, task.commands(args.seed))
        if any(math.isfinite(v["standing_w"]) for v in split.values()):
            print("\nP_mech (sampled) while commanded to stand / to walk, W: " + ", ".join(
                f"{d} {v['standing_w']:.1f} / {v['walking_w']:.1f}" for d, v in split.items()))
        print(f"\n({time.monotonic() - t0:.0f} s; seed {args.seed}; disturbances "
              f"{'on' if args.disturbances else 'off'}; distance {args.distance})\n", flush=True)
        report["tasks"][name] = {"variants": {v: {d: r.__dict__ for d, r in rows.items()} for v, rows in variants.items()},
                                 "judged": {v: ht.judge(name, rows) for v, rows in variants.items()}, "fell": fell,
                                 "phases": split}
    if args.json:
        args.json.write_text(json.dumps(report, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
