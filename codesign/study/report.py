"""The study report: `report/index.html` and its PNGs (matplotlib, Agg; MuJoCo renders).

Contents, in order:
  1. the study (spec, policy, versions, stage times) and warnings (a smoke policy; a task where
     every design failed, so its "best" design is only the penalty's tie-break);
  2. the designs side by side: parameter table with each task's CoT and change against the baseline,
     radar chart of the parameters normalised to their ranges (thesis Fig. 9 left);
  3. CoT and CoT_mech change against the baseline per task (Fig. 9 right);
  4. per task: the comparison table (Tab. XIV), the Optuna optimisation history, the parameter
     importances (`optuna.importance.get_param_importances`, PED-ANOVA), the forward-velocity
     tracking of every compared design over the evaluation episode;
  5. per selected design: renders standing (its home keyframe) and walking (the bundle's ONNX
     policy in the robot runtime on emulated motors, MuJoCo physics of its MJCF), with that run's
     distance and CoT; or, when no offscreen OpenGL backend works, a note saying why;
  6. the output files: print files, model folder, bundle.
"""

from __future__ import annotations

import html
import json
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

RENDER_SECONDS = 4.0
WALK_FRAMES = 4


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _nan(v: Any) -> Any:
    return math.nan if v is None else v


def _fmt(v: Any, fmt: str = "{:.2f}") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    return fmt.format(v)


# ----- figures ------------------------------------------------------------------------------


def value_range(values: list[float], margin: float = 0.05) -> tuple[float, float]:
    """Axis limits around `values` with `margin` of their span either side (a span of 1 % of the
    value when they are all equal)."""
    lo, hi = min(values), max(values)
    pad = margin * ((hi - lo) or 0.01 * abs(hi) or 1.0)
    return lo - pad, hi + pad


def history_png(summary: dict, path: Path) -> tuple[tuple[float, float], tuple[float, float]]:
    """Top: the objective per trial and the best so far, scaled to the designs that walked (a
    penalised trial is drawn at the top edge, so one fall does not flatten the other 999); bottom:
    the best so far alone, scaled to its range after the first tenth of the trials, where TPE's late
    gains show. Returns the two panels' y ranges."""
    plt = _pyplot()
    fig, (ax, zoom) = plt.subplots(2, 1, figsize=(6.0, 4.6), sharex=True, height_ratios=(3, 2))
    done = sorted((t for t in summary["trials"] if t["state"] == "COMPLETE" and t["value"] is not None),
                  key=lambda t: t["number"])
    good = [t for t in done if not t["failed"]]
    bad = [t for t in done if t["failed"]]
    if good:
        ax.scatter([t["number"] for t in good], [t["value"] for t in good], s=8, alpha=0.6, color="#2c7bb6",
                   linewidths=0, label="trial CoT", zorder=3)
        lo, hi = value_range([t["value"] for t in good])
        ax.set_ylim(lo, hi)
        if bad:
            ax.scatter([t["number"] for t in bad], [hi] * len(bad), s=26, marker="x", color="#d7191c", clip_on=False,
                       label=f"fell: penalty {summary['penalty']:g} (drawn at the top edge)", zorder=5)
    if done:
        numbers = [t["number"] for t in done]
        best = np.minimum.accumulate([t["value"] for t in done])
        for a in (ax, zoom):
            a.step(numbers, best, where="post", color="black", linewidth=1.4, label="best so far", zorder=4)
        late = best[len(best) // 10:]  # from the first tenth of the trials on (the start-up's plunge above)
        walked = late[late < summary["penalty"]]
        zoom.set_ylim(*value_range(list(walked if len(walked) else late), margin=0.08))
    zoom.set_xlabel("trial")
    ax.set_ylabel("CoT [J/m]")
    zoom.set_ylabel("best CoT [J/m]")
    ax.set_title(f"{summary['task']}: optimisation history ({summary['n_complete']} trials)", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return ax.get_ylim(), zoom.get_ylim()


def importance_png(db: Path, study_name: str, path: Path) -> str:
    """Parameter importances as bars; returns "" or why they could not be computed (no PNG then)."""
    import optuna

    from geometry.design import FIELDS, SYMBOLS

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:  # read a copy: the study's own storage stays untouched
        copy = Path(tmp) / db.name
        shutil.copy2(db, copy)
        study = optuna.load_study(study_name=study_name, storage=f"sqlite:///{copy}")
        values = {t.value for t in study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))}
        if len(values) < 2:
            return "every trial has the same value, so no parameter explains any of it"
        try:
            imp = optuna.importance.get_param_importances(study)
        except (RuntimeError, ValueError, ZeroDivisionError) as exc:
            return f"optuna could not compute them: {exc}"
        del study
    plt = _pyplot()
    names = [f for f in FIELDS if f in imp][::-1]
    fig, ax = plt.subplots(figsize=(5.0, 2.6))
    ax.barh([SYMBOLS[f] for f in names], [imp[f] for f in names], color="#1a9641")
    for y, f in enumerate(names):
        ax.text(imp[f], y, f" {imp[f]:.2f}", va="center", fontsize=7)
    ax.set_xlim(0, max(1e-9, max(imp.values())) * 1.25)
    ax.set_xlabel("importance (PED-ANOVA, normalised)")
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return ""


def tracking_png(npz: Path, path: Path, title: str) -> None:
    """Forward velocity of each design over the evaluation episode, with the command."""
    from codesign.selection.charts import design_colours

    data = np.load(npz)
    vx, cmd, dt = data["forward_velocity"], data["commands"], float(data["dt"])
    labels = [str(x) for x in data["labels"]]
    t = np.arange(vx.shape[1]) * dt
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    colours = design_colours(labels)
    for i, lab in enumerate(labels):
        ax.plot(t, vx[i], color=colours[lab], linewidth=2.0 if lab.endswith("*") else 1.1, label=lab)
    ax.plot(t, cmd[: len(t), 0], color="black", linestyle="--", linewidth=1.0, label="command vx")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("forward velocity [m/s]")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


# ----- renders: the bundle walking in the robot runtime ---------------------------------------


def walk_frames(bundle_dir: Path, commands: np.ndarray, dt: float, seconds: float = RENDER_SECONDS):
    """(standing qpos, walking qpos frames, SimReport dict or None, error) of the bundle's policy."""
    from robot.bundle import load_bundle
    from robot.commands import ScheduleSource
    from robot.mujoco_plant import MujocoPlant
    from robot.sim import simulate

    class Recording(MujocoPlant):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.frames = [self.data.qpos.copy()]

        def step(self, step_dt: float) -> None:
            super().step(step_dt)
            self.frames.append(self.data.qpos.copy())

    b = load_bundle(bundle_dir)
    m = b.config.model
    plant = Recording(b.model_path, m.actuators, imu_quat_sensor=m.imu_quat_sensor,
                      imu_gyro_sensor=m.imu_gyro_sensor, torso_body=m.torso_body, power=b.config.power_model)
    standing = plant.frames[0].copy()
    steps = max(1, min(len(commands), int(round(seconds / dt))))
    try:
        sched = ScheduleSource.from_steps(commands[:steps], dt, b.config.command_bounds)
        report = simulate(b, sched, plant=plant).to_dict()
        error = ""
    except Exception as exc:  # the run is an illustration: report what stopped it, keep the frames
        report, error = None, f"{type(exc).__name__}: {exc}"
    frames = plant.frames
    picks = np.linspace(len(frames) // WALK_FRAMES, len(frames) - 1, WALK_FRAMES).round().astype(int)
    return standing, [frames[i] for i in picks], report, error


# ----- the page -----------------------------------------------------------------------------

_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
table { border-collapse: collapse; margin: 0.8em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th:first-child, td:first-child { text-align: left; }
img { max-width: 100%; border: 1px solid #eee; }
img.broken { outline: 3px solid red; }
.note { background: #fff6d5; border-left: 4px solid #e6c619; padding: 0.5em 1em; }
.figs { display: flex; flex-wrap: wrap; gap: 1em; align-items: flex-start; }
.figs > * { min-width: 0; }
code { background: #f4f4f4; padding: 0 0.2em; }
"""

# Marks images that did not load, and counts them on <body data-images="loaded/total">.
_CHECK_IMAGES = """
<script>
window.addEventListener("load", function () {
  var imgs = document.images, ok = 0;
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; } else { imgs[i].classList.add("broken"); }
  }
  document.body.setAttribute("data-images", ok + "/" + imgs.length);
});
</script>
"""


def _e(x: Any) -> str:
    return html.escape(str(x))


def _table(header: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{_e(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{_e(c)}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


def _trip(t: Any) -> str:
    if isinstance(t, dict):
        return f"{t.get('kind', '?')} at {float(t.get('time', 0.0)):.2f} s ({t.get('detail', '')})"
    return str(t)


def _img(src: str, alt: str) -> str:
    return f'<img src="{_e(src)}" alt="{_e(alt)}">'


def _section_study(ctx, selected: dict, policy: dict) -> str:
    spec, record = ctx.spec, ctx.folder.record
    notes = []
    if spec.preset == "smoke":
        notes.append("Preset <code>smoke</code>: the policy trains for seconds and does not walk; "
                     "this report checks the pipeline, not the method. Use <code>quick</code> or "
                     "<code>paper</code> for results.")
    for name, sel in selected.items():
        if sel["best_is_penalty"]:
            notes.append(f"Task <code>{_e(name)}</code>: every design failed (fell or NaN) and scored "
                         f"the penalty {sel['penalty']:g} J/m; its selected design is only the "
                         "lowest-numbered trial.")
    stages = record.get("stages", {})
    steps = f", {policy['env_steps']:,} env steps" if "env_steps" in policy else ""
    rows = [
        ["study", spec.name], ["preset", spec.preset],
        ["policy", f"{policy['source']} (checkpoint sha256 {policy['sha256'][:16]}…{steps})"],
        ["seed", str(spec.seed)], ["tasks", ", ".join(spec.task_names)],
        ["selection", f"{spec.trials} trials per task, batches of {spec.batch}, "
                      f"{spec.startup_trials} start-up trials"],
        ["episode steps", ", ".join(f"{t.name}: {t.episode_steps}" for t in ctx.tasks)],
        ["package / robot spec", f"dogger-codesign {record.get('package_version')} / "
                                 f"{str(record.get('robot_spec_sha256'))[:16]}…"],
        ["stage times", ", ".join(f"{n} {stages[n]['seconds']:.0f} s" for n in stages)],
    ]
    return ("<h2>Study</h2>" + _table(["", ""], rows)
            + "".join(f'<p class="note">{n}</p>' for n in notes))


def _section_designs(ctx, designs: dict, evals: dict, work: Path) -> str:
    from codesign.selection.charts import radar_chart_png
    from geometry.design import FIELDS, SYMBOLS

    base = ctx.spec.baseline
    radar_chart_png(designs, work / "designs_radar.png")
    header = (["design"] + [SYMBOLS[f] for f in FIELDS]
              + [f"{t.name} CoT [J/m] (vs {base})" for t in ctx.tasks])
    rows = []
    for lab, d in designs.items():
        cells = [lab] + [f"{x:.2f}" if i < 3 else f"{x:.1f}" for i, x in enumerate(d.as_vector())]
        for t in ctx.tasks:
            r = next((r for r in evals[t.name]["rows"] if r["design"] == lab), None)
            cells.append("" if r is None else f"{_fmt(r['cot'])} ({_fmt(r['cot_change_pct'], '{:+.1f}')} %)")
        rows.append(cells)
    return ("<h2>Designs side by side</h2>" + _table(header, rows)
            + "<p>ø and o in mm; <code>TASK*</code> is the design selected for TASK. Changes are against "
            f"{_e(base)} under the same seed (common random numbers).</p>"
            + '<div class="figs">' + _img("designs_radar.png", "design parameters, radar chart") + "</div>")


def _section_cot(ctx, evals: dict, work: Path) -> str:
    from codesign.selection.charts import bar_chart_png
    from codesign.selection.reports import ComparisonTable

    base = ctx.spec.baseline
    tables = {t.name: ComparisonTable(title=evals[t.name]["title"], baseline=base,
                                      rows=tuple({k: _nan(v) for k, v in r.items()}
                                                 for r in evals[t.name]["rows"]))
              for t in ctx.tasks}
    bar_chart_png(tables, work / "cot_change.png", metric="cot")
    bar_chart_png(tables, work / "cot_mech_change.png", metric="cot_mech")
    return (f'<h2>Cost of transport against {_e(base)}</h2><div class="figs">'
            + _img("cot_change.png", "CoT change per task") + _img("cot_mech_change.png", "CoT_mech change")
            + "</div>")


def _section_task(ctx, task, ev: dict, sel: dict, work: Path) -> str:
    from codesign.selection.reports import METRICS

    spec, root, name = ctx.spec, ctx.root, task.name
    body = [[label.format(base=spec.baseline)] + [_fmt(r[key], fmt) for r in ev["rows"]]
            for key, label, fmt in METRICS]
    body.append(["failed"] + ["yes" if r["failed"] else "no" for r in ev["rows"]])
    history_png(sel, work / f"history_{name}.png")
    why = importance_png(root / "select" / sel["storage"], sel["study_name"], work / f"importance_{name}.png")
    tracking_png(root / "evaluate" / f"{name}_tracking.npz", work / f"tracking_{name}.png",
                 f"{name}: forward velocity over the evaluation episode (seed {spec.seed})")
    figs = [_img(f"history_{name}.png", f"{name} optimisation history"),
            _img(f"importance_{name}.png", f"{name} parameter importances") if not why
            else f'<p class="note">Parameter importances for {_e(name)} not shown: {_e(why)}.</p>']
    vector = ", ".join(f"{x:g}" for x in sel["best_design"])
    return (f"<h2>Task {_e(name)}</h2><p>{_e(task.description)}</p>"
            f"<p>Selected: <b>{_e(vector)}</b> (trial #{sel['best_trial']}, CoT {sel['best_value']:.2f} "
            f"J/m in selection; {sel['n_failed_designs']} of {sel['n_complete']} trials failed).</p>"
            + _table(["metric"] + [r["design"] for r in ev["rows"]], body)
            + '<div class="figs">' + "".join(figs) + "</div>"
            + '<div class="figs">' + _img(f"tracking_{name}.png", f"{name} velocity tracking") + "</div>")


def _section_renders(ctx, work: Path) -> tuple[str, dict[str, Any]]:
    from codesign.study.render import render_all
    from codesign.study.runner import selected_label

    items, sims = [], {}
    for t in ctx.tasks:
        scene = str(ctx.root / "export" / t.name / "mjcf" / "scene.xml")
        standing, walking, sim, err = walk_frames(ctx.root / "bundle" / t.name, t.commands(ctx.spec.seed),
                                                  t.control_dt)
        sims[t.name] = (sim, err)
        items.append({"scene": scene, "frames": [standing.tolist()], "width": 400, "height": 300,
                      "out": str(work / f"render_{t.name}_standing.png")})
        items.append({"scene": scene, "frames": [f.tolist() for f in walking], "width": 320, "height": 240,
                      "out": str(work / f"render_{t.name}_walking.png")})
    with tempfile.TemporaryDirectory() as tmp:
        backend, errors = render_all({"items": items}, Path(tmp) / "job.json")
    out = ["<h2>Renders</h2>"]
    if backend is None:
        out.append('<p class="note">Renders skipped: no offscreen OpenGL backend of MuJoCo worked on this '
                   "machine (" + _e("; ".join(errors)) + "). Install EGL (<code>libegl1</code>) or "
                   "OSMesa (<code>libosmesa6</code>) and run "
                   "<code>dogger study resume DIR --redo report</code>.</p>")
    for t in ctx.tasks:
        sim, err = sims[t.name]
        run = ""
        if sim is not None:
            trips = ", ".join(_trip(x) for x in sim["run"].get("trips", [])) or "none"
            run = (f" Emulated run: {sim['seconds']:.1f} s, {sim['distance_m']:.2f} m, "
                   f"CoT {_fmt(sim['cot_j_per_m'])} J/m, safety trips: {_e(trips)}.")
        if err:
            run += f" The emulated run stopped: {_e(err)}."
        label = selected_label(t.name)
        seconds = min(RENDER_SECONDS, t.episode_steps * t.control_dt)
        out.append(f"<h3>{_e(label)}</h3><p>Standing in its home keyframe; walking (the first "
                   f"{seconds:g} s of the task's commands, frames left to right) under the "
                   f"bundle's ONNX policy in the robot runtime on emulated motors.{run}</p>")
        if backend is not None:
            out.append("<p>" + _img(f"render_{t.name}_standing.png", f"{label} standing") + "</p><p>"
                       + _img(f"render_{t.name}_walking.png", f"{label} walking") + "</p>")
    info = {"render_backend": backend, "render_errors": errors,
            "emulated": {k: v[0] for k, v in sims.items()}}
    return "".join(out), info


def _section_outputs(ctx) -> str:
    rows = [[f"{t.name}*", f"export/{t.name}/print/", f"export/{t.name}/mjcf/scene.xml", f"bundle/{t.name}/"]
            for t in ctx.tasks]
    return ("<h2>Outputs</h2><p>Relative to the study folder.</p>"
            + _table(["design", "print files", "model", "policy bundle"], rows)
            + f"<p>Deploy with <code>dogger deploy {_e(ctx.root)}/bundle/TASK --to HOST:/opt/dogger/bundle"
            "</code>.</p>")


def build_report(ctx, work: Path) -> dict[str, Any]:
    """Write index.html and its PNGs into `work` (the report stage's folder); returns stage info."""
    from codesign.study.runner import selected_label
    from geometry.design import Design

    spec, root = ctx.spec, ctx.root
    selected = ctx.selected()
    evals = {t.name: json.loads((root / "evaluate" / f"{t.name}.json").read_text()) for t in ctx.tasks}
    designs = {lab: Design.from_vector(v) for lab, v in spec.designs_to_compare}
    for t in ctx.tasks:
        designs[selected_label(t.name)] = Design.from_vector(selected[t.name]["best_design"])
    renders, info = _section_renders(ctx, work)
    parts = [_section_study(ctx, selected, ctx.policy_info()), _section_designs(ctx, designs, evals, work),
             _section_cot(ctx, evals, work)]
    parts += [_section_task(ctx, t, evals[t.name], selected[t.name], work) for t in ctx.tasks]
    parts += [renders, _section_outputs(ctx)]
    title = f"Dogger study {_e(spec.name)}"
    page = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{title}</title>'
            f"<style>{_CSS}</style></head>\n<body>\n"
            f"<h1>Dogger co-design study <code>{_e(spec.name)}</code></h1>\n"
            + "\n".join(parts) + _CHECK_IMAGES + "\n</body></html>\n")
    (work / "index.html").write_text(page)
    return {**info, "images": sorted(p.name for p in work.glob("*.png"))}


__all__ = ["build_report", "history_png", "importance_png", "tracking_png", "walk_frames"]
