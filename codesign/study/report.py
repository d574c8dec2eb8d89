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
  5. the design space: each selected design's parameters against the sampling box, flagging a
     parameter within 2 % of a bound (the optimum may lie outside the box);
  6. per selected design: renders standing (its home keyframe) and walking (the bundle's ONNX
     policy in the robot runtime on emulated motors, MuJoCo physics of its MJCF): a frame strip
     stamped with times and an animated GIF, with that run's distance and CoT, and a note when the
     robot did not walk; or, when no offscreen OpenGL backend works, a note saying why;
  7. provenance: the sha256 of every file the report was built from, against stages.json;
  8. the output files: print files, model folder, bundle (paths in the study folder, not links).

Every figure is at least 1600 px wide (`DPI`), every axis has its unit, every figure a caption; the
page links only files inside the report folder and prints no absolute path.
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

RENDER_SECONDS = 8.0  # of the runtime simulation: the stand-up ramp (2 s by default), then walking
WALK_FRAMES = 5
GIF_FPS = 10
DPI = 360  # figures are 5.6 in wide or more; cropped to their content they stay >= 1600 px
FRAME_SIZE = (640, 480)  # one tile of a render strip, px
STILL_SIZE = (1600, 1200)  # the standing render, px
GIF_SIZE = (400, 300)
BOUND_MARGIN = 0.02  # a parameter within 2 % of its range from a bound is flagged
STALL_FRACTION = 0.25  # an emulated run covering less of the commanded distance "did not walk"
EMULATION_ATTEMPTS = 3  # runs of the emulation when one trips on missed CAN replies (wall-clock timeouts)


def missed_replies(sim: dict | None) -> bool:
    """The emulated run tripped on motor replies that came too late (a loaded machine, not the policy)."""
    return bool(sim) and any(isinstance(x, dict) and x.get("kind") == "missing_feedback"
                             for x in sim["run"].get("trips", []))


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")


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
    _save(fig, path)
    plt.close(fig)
    return ax.get_ylim(), zoom.get_ylim()


def importance_png(db: Path, study_name: str, path: Path, title: str = "") -> str:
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
    title = title or study_name
    fig, ax = plt.subplots(figsize=(6.0, 2.8))
    ax.barh([SYMBOLS[f] for f in names], [imp[f] for f in names], color="#1a9641")
    for y, f in enumerate(names):
        ax.text(imp[f], y, f" {imp[f]:.2f}", va="center", fontsize=7)
    ax.set_xlim(0, max(1e-9, max(imp.values())) * 1.25)
    ax.set_xlabel("importance [-] (PED-ANOVA, sums to 1)")
    ax.set_ylabel("parameter")
    ax.set_title(f"{title}: parameter importances for CoT", fontsize=9)
    _save(fig, path)
    plt.close(fig)
    return ""


AXES = (("forward_velocity", 0, "vx [m/s]"), ("lateral_velocity", 1, "vy [m/s]"), ("yaw_rate", 2, "yaw rate [rad/s]"))
SMOOTH_S = 1.0  # moving-average window of the tracking traces


def smooth(x: np.ndarray, n: int) -> np.ndarray:
    """Moving average over `n` samples along the last axis, same length (shorter windows at the ends)."""
    if n <= 1:
        return np.asarray(x, dtype=float)
    kernel = np.ones(n)
    num = np.apply_along_axis(lambda r: np.convolve(r, kernel, mode="same"), -1, np.asarray(x, dtype=float))
    den = np.convolve(np.ones(np.shape(x)[-1]), kernel, mode="same")
    return num / den


def commanded_axes(cmd: np.ndarray) -> list[int]:
    """The command axes a task uses: vx always, vy and yaw when any step commands them."""
    return [0] + [k for k in (1, 2) if np.any(np.abs(cmd[:, k]) > 1e-9)]


def tracking_png(npz: Path, path: Path, title: str) -> list[str]:
    """Per commanded axis (vx; vy and yaw rate when the task commands them) one panel: each design's
    velocity over the evaluation episode, a `SMOOTH_S` moving average, and the command. Returns the
    panels' axis names. Evaluations recorded before the per-axis arrays show vx only."""
    from codesign.selection.charts import design_colours

    data = np.load(npz)
    cmd, dt = data["commands"], float(data["dt"])
    labels = [str(x) for x in data["labels"]]
    axes = [a for a in AXES if a[0] in data.files and a[1] in commanded_axes(cmd)]
    t = np.arange(data["forward_velocity"].shape[1]) * dt
    n = max(1, int(round(SMOOTH_S / dt)))
    plt = _pyplot()
    fig, panels = plt.subplots(len(axes), 1, figsize=(7.0, 1.2 + 1.9 * len(axes)), sharex=True, squeeze=False)
    colours = design_colours(labels)
    for ax, (key, k, unit) in zip(panels[:, 0], axes, strict=True):
        vel = smooth(data[key], n)
        for i, lab in enumerate(labels):
            ax.plot(t, vel[i], color=colours[lab], linewidth=1.8 if lab.endswith("*") else 0.9, label=lab,
                    alpha=0.95 if lab.endswith("*") else 0.8)
        ax.plot(t, cmd[: len(t), k], color="black", linestyle="--", linewidth=1.0, label="command")
        ax.set_ylabel(unit)
    panels[0, 0].set_title(f"{title} ({SMOOTH_S:g} s moving average)", fontsize=9)
    panels[-1, 0].set_xlabel("time [s]")
    panels[0, 0].legend(fontsize=7, ncol=3, loc="lower right")
    _save(fig, path)
    plt.close(fig)
    return [a[0] for a in axes]


# ----- renders: the bundle walking in the robot runtime ---------------------------------------


def walk_frames(bundle_dir: Path, commands: np.ndarray, dt: float, seconds: float = RENDER_SECONDS):
    """(standing qpos, qpos per physics step, their simulated times [s], SimReport dict or None, error)
    of the bundle's policy in the robot runtime, commanded the first `seconds` of `commands`."""
    from robot.bundle import load_bundle
    from robot.commands import ScheduleSource
    from robot.mujoco_plant import MujocoPlant
    from robot.sim import simulate

    class Recording(MujocoPlant):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.frames = [self.data.qpos.copy()]
            self.times = [0.0]

        def step(self, step_dt: float) -> None:
            super().step(step_dt)
            self.frames.append(self.data.qpos.copy())
            self.times.append(self.times[-1] + step_dt)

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
    return standing, plant.frames, np.asarray(plant.times), report, error


def pick_times(times: np.ndarray, start: float, n: int) -> list[int]:
    """Indices of `n` frames evenly spaced in time from `start` to the last frame."""
    end = float(times[-1])
    start = min(max(0.0, start), end)
    return [int(np.argmin(np.abs(times - x))) for x in np.linspace(start, end, n)]


def commanded_path(cmds: np.ndarray, dt: float, start: float, end: float) -> float:
    """Distance [m] the commands ask for from `start` to `end` s: ∫ |(vx, vy)| dt."""
    a, b = int(round(start / dt)), int(round(end / dt))
    return float(np.sum(np.hypot(cmds[a:b, 0], cmds[a:b, 1])) * dt)


def path_length(frames: list, picks: list[int]) -> float:
    """Horizontal path [m] of the torso through the frames `picks` (in order)."""
    xy = np.array([[frames[i][0], frames[i][1]] for i in picks])
    return float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0


def torso_displacement(frames: list, i: int, j: int) -> float:
    """Horizontal distance [m] the free joint's position moved from frame i to frame j."""
    return float(np.hypot(frames[j][0] - frames[i][0], frames[j][1] - frames[i][1]))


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
figure { margin: 0.5em 0; max-width: 540px; }
figure.wide { max-width: 100%; }
figcaption { font-size: 0.85em; color: #444; }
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


def _figure(src: str, alt: str, caption: str, wide: bool = False) -> str:
    cls = ' class="wide"' if wide else ""
    return f"<figure{cls}>{_img(src, alt)}<figcaption>{caption}</figcaption></figure>"


def _display_path(path: str) -> str:
    """A path as the report may print it: from `codesign/` on for a packaged policy (of any checkout),
    else its last two parts (the page never shows the absolute paths of the machine it was made on)."""
    parts = Path(path).parts
    for i in range(len(parts) - 1, 0, -1):
        if parts[i - 1] == "codesign" and parts[i] == "policies":
            return "/".join(parts[i - 1:])
    return "/".join(parts[-2:]) if Path(path).is_absolute() else Path(path).as_posix()


def selection_wall_s(db: Path) -> float | None:
    """Seconds from the first trial's start to the last trial's end in an Optuna SQLite file (all
    sessions of the selection, pauses included), or None when it holds none (read-only)."""
    import datetime as dt
    import sqlite3

    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            lo, hi = con.execute("SELECT MIN(datetime_start), MAX(datetime_complete) FROM trials "
                                 "WHERE state = 'COMPLETE'").fetchone()
        finally:
            con.close()
    except sqlite3.Error:
        return None
    if not lo or not hi:
        return None
    return (dt.datetime.fromisoformat(str(hi)) - dt.datetime.fromisoformat(str(lo))).total_seconds()


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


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
    source = policy["source"] if policy["source"] == "train" else _display_path(policy["source"])
    times = []
    for n in stages:
        if n == "select":
            walls = {t: selection_wall_s(ctx.root / "select" / sel["storage"]) for t, sel in selected.items()}
            shown = ", ".join(f"{t} {_duration(w)}" for t, w in walls.items() if w is not None)
            times.append(f"select {shown or _duration(stages[n]['seconds'])}"
                         + (" (first trial's start to last trial's end)" if shown else ""))
        else:
            times.append(f"{n} {_duration(stages[n]['seconds'])}")
    rows = [
        ["study", spec.name], ["preset", spec.preset],
        ["policy", f"{source} (checkpoint sha256 {policy['sha256'][:16]}…{steps})"],
        ["seed", str(spec.seed)], ["tasks", ", ".join(spec.task_names)],
        ["selection", f"{spec.trials} trials per task, batches of {spec.batch}, "
                      f"{spec.startup_trials} start-up trials"],
        ["episode steps", ", ".join(f"{t.name}: {t.episode_steps}" for t in ctx.tasks)],
        ["package / robot spec", f"dogger-codesign {record.get('package_version')} / "
                                 f"{str(record.get('robot_spec_sha256'))[:16]}…"],
        ["stage times", ", ".join(times)],
    ]
    return ("<h2>Study</h2>" + _table(["", ""], rows)
            + "".join(f'<p class="note">{n}</p>' for n in notes))


def _section_designs(ctx, designs: dict, evals: dict, work: Path) -> str:
    from codesign.selection.charts import radar_chart_png
    from geometry.design import FIELDS, SYMBOLS

    base = ctx.spec.baseline
    radar_chart_png(designs, work / "designs_radar.png", dpi=DPI * 4 // 3)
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
            + "<p>λ1–λ3 are scale factors [-], ø and o in mm; <code>TASK*</code> is the design selected for "
            f"TASK. Changes are against {_e(base)} under the same seed (common random numbers).</p>"
            + '<div class="figs">' + _figure(
                "designs_radar.png", "design parameters, radar chart",
                "Design parameters normalised to their sampling ranges (0 = lower bound, 1 = upper bound; "
                "the ranges are printed under each parameter).") + "</div>")


def _section_cot(ctx, evals: dict, work: Path) -> str:
    from codesign.selection.charts import bar_chart_png
    from codesign.selection.reports import ComparisonTable
    from robot.energy import P_SYSTEM_W

    base = ctx.spec.baseline
    tables = {t.name: ComparisonTable(title=evals[t.name]["title"], baseline=base,
                                      rows=tuple({k: _nan(v) for k, v in r.items()}
                                                 for r in evals[t.name]["rows"]))
              for t in ctx.tasks}
    bar_chart_png(tables, work / "cot_change.png", metric="cot", dpi=DPI, omit_baseline=True)
    bar_chart_png(tables, work / "cot_mech_change.png", metric="cot_mech", dpi=DPI, omit_baseline=True)
    steps = ", ".join(f"{t.name} {t.episode_steps * t.control_dt:g} s" for t in ctx.tasks)
    caption = (f"Change against {_e(base)} (the zero line) in the evaluation episode of each task ({steps}), "
               "same seed for every design. CoT = E/Δs with E = E_mech + P_system·T: the electronics' "
               f"constant {P_SYSTEM_W:g} W is in every design's CoT alike, so E − E_mech = {P_SYSTEM_W:g} W × "
               "the episode time; CoT_mech counts the motors only (Eq. 4: copper loss and back-EMF term).")
    return (f'<h2>Cost of transport against {_e(base)}</h2><div class="figs">'
            + _figure("cot_change.png", "CoT change per task", "CoT change. " + caption)
            + _figure("cot_mech_change.png", "CoT_mech change", "CoT_mech change. " + caption)
            + "</div>")


def _section_task(ctx, task, ev: dict, sel: dict, work: Path) -> str:
    from codesign.selection.reports import METRICS

    spec, root, name = ctx.spec, ctx.root, task.name
    body = [[label.format(base=spec.baseline)] + [_fmt(r[key], fmt) for r in ev["rows"]]
            for key, label, fmt in METRICS]
    body.append(["failed"] + ["yes" if r["failed"] else "no" for r in ev["rows"]])
    history_png(sel, work / f"history_{name}.png")
    why = importance_png(root / "select" / sel["storage"], sel["study_name"], work / f"importance_{name}.png",
                         title=name)
    npz = root / "evaluate" / f"{name}_tracking.npz"
    figs = [_figure(f"history_{name}.png", f"{name} optimisation history",
                    f"CoT of every trial (blue) and the best so far (black); designs that fell scored the "
                    f"penalty {sel['penalty']:g} J/m and are drawn as red crosses at the top edge. Bottom: "
                    "the best so far from the first tenth of the trials on.")]
    figs.append(_figure(f"importance_{name}.png", f"{name} parameter importances",
                        "How much of the CoT's variance over the trials each parameter explains "
                        "(optuna.importance, PED-ANOVA).") if not why
                else f'<p class="note">Parameter importances for {_e(name)} not shown: {_e(why)}.</p>')
    if npz.is_file():
        shown = tracking_png(npz, work / f"tracking_{name}.png",
                             f"{name}: velocity tracking over the evaluation episode (seed {spec.seed})")
        tracking = _figure(f"tracking_{name}.png", f"{name} velocity tracking",
                           "Body-frame velocity of each design per commanded axis "
                           f"({', '.join(shown)}), {SMOOTH_S:g} s moving average; dashed: the command. "
                           "Thick lines: the selected designs.")
    else:
        tracking = (f'<p class="note">Velocity tracking for {_e(name)} not shown: '
                    f"<code>evaluate/{_e(name)}_tracking.npz</code> is not in the study folder.</p>")
    vector = ", ".join(f"{x:g}" for x in sel["best_design"])
    return (f"<h2>Task {_e(name)}</h2><p>{_e(task.description)}</p>"
            f"<p>Selected: <b>{_e(vector)}</b> (trial #{sel['best_trial']}, CoT {sel['best_value']:.2f} "
            f"J/m in selection; {sel['n_failed_designs']} of {sel['n_complete']} trials failed).</p>"
            + _table(["metric"] + [r["design"] for r in ev["rows"]], body)
            + '<div class="figs">' + "".join(figs) + "</div>"
            + '<div class="figs">' + tracking + "</div>")


def at_bounds(vector, margin: float = BOUND_MARGIN) -> list[tuple[str, str, float, float]]:
    """(field, "lower"/"upper", value, bound) for each parameter within `margin` of its range from
    a bound of the sampling box."""
    from geometry.design import BOX_HIGH, BOX_LOW, FIELDS

    out = []
    for f, x, lo, hi in zip(FIELDS, vector, BOX_LOW, BOX_HIGH, strict=True):
        span = hi - lo
        if x - lo <= margin * span:
            out.append((f, "lower", float(x), float(lo)))
        elif hi - x <= margin * span:
            out.append((f, "upper", float(x), float(hi)))
    return out


def _section_design_space(ctx, selected: dict) -> str:
    from geometry.design import BOX_HIGH, BOX_LOW, FIELDS, SYMBOLS

    rows, notes = [], []
    for name, sel in selected.items():
        flags = {f: side for f, side, _, _ in at_bounds(sel["best_design"])}
        rows.append([f"{name}*"] + [f"{x:.3g}" + (f" ({flags[f]} bound)" if f in flags else "")
                                    for f, x in zip(FIELDS, sel["best_design"], strict=True)])
        for f, side, x, b in at_bounds(sel["best_design"]):
            notes.append(f"Task <code>{_e(name)}</code>: {_e(SYMBOLS[f])} = {x:.3g} lies within "
                         f"{BOUND_MARGIN:.0%} of the range from its {side} bound {b:g}: the optimum may lie "
                         "outside the sampled design space; widen the box there before reading it as the "
                         "best design.")
    box = ["range"] + [f"[{lo:g}, {hi:g}]" for lo, hi in zip(BOX_LOW, BOX_HIGH, strict=True)]
    return ("<h2>Design space</h2><p>The selected designs against the sampling box (Tab. IX); a parameter "
            f"within {BOUND_MARGIN:.0%} of its range from a bound is flagged.</p>"
            + _table(["design"] + [SYMBOLS[f] for f in FIELDS], [box] + rows)
            + ("".join(f'<p class="note bound">{n}</p>' for n in notes)
               or "<p>No selected parameter is at a bound.</p>"))


def _section_renders(ctx, work: Path) -> tuple[str, dict[str, Any]]:
    from codesign.study.render import render_all
    from codesign.study.runner import selected_label

    items, sims, meta = [], {}, {}
    for t in ctx.tasks:
        scene = str(ctx.root / "export" / t.name / "mjcf" / "scene.xml")
        seconds = min(RENDER_SECONDS, t.episode_steps * t.control_dt)
        cmds = t.commands(ctx.spec.seed)
        for attempt in range(1, EMULATION_ATTEMPTS + 1):
            standing, frames, times, sim, err = walk_frames(ctx.root / "bundle" / t.name, cmds, t.control_dt,
                                                            seconds)
            if not missed_replies(sim):
                break
        from robot.bundle import load_bundle

        ramp = float(load_bundle(ctx.root / "bundle" / t.name).config.control.stand_up_s)
        picks = pick_times(times, ramp, WALK_FRAMES)
        gif = pick_times(times, 0.0, max(2, int(round(float(times[-1]) * GIF_FPS)) + 1))
        # the runtime plays the schedule from the end of its stand-up ramp (robot.runtime)
        commanded = commanded_path(cmds, t.control_dt, 0.0, seconds)
        walked = path_length(frames, [i for i in gif if times[i] >= ramp - 1e-9] or picks)
        sims[t.name] = (sim, err)
        meta[t.name] = {"frame_times_s": [round(float(times[i]), 3) for i in picks], "stand_up_s": ramp,
                        "walked_m": walked, "commanded_m": commanded, "attempts": attempt}
        items.append({"scene": scene, "frames": [standing.tolist()], "width": STILL_SIZE[0],
                      "height": STILL_SIZE[1], "out": str(work / f"render_{t.name}_standing.png")})
        items.append({"scene": scene, "frames": [frames[i].tolist() for i in picks],
                      "labels": [f"t = {times[i]:.1f} s" for i in picks],
                      "width": FRAME_SIZE[0], "height": FRAME_SIZE[1],
                      "out": str(work / f"render_{t.name}_walking.png"),
                      "gif": str(work / f"render_{t.name}_walking.gif"),
                      "gif_frames": [frames[i].tolist() for i in gif],
                      "gif_labels": [f"t = {times[i]:.1f} s" for i in gif], "gif_fps": GIF_FPS,
                      "gif_width": GIF_SIZE[0], "gif_height": GIF_SIZE[1]})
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
        m = meta[t.name]
        run = ""
        if sim is not None:
            trips = ", ".join(_trip(x) for x in sim["run"].get("trips", [])) or "none"
            run = (f" Emulated run: {sim['seconds']:.1f} s, {sim['distance_m']:.2f} m, "
                   f"CoT {_fmt(sim['cot_j_per_m'])} J/m, safety trips: {_e(trips)}.")
        if err:
            run += f" The emulated run stopped: {_e(err)}."
        if m["attempts"] > 1:
            run += (f" Run {m['attempts']} of up to {EMULATION_ATTEMPTS}: the earlier ones tripped on CAN replies "
                    "the emulated motors sent too late (reply timeouts are wall-clock time, a loaded machine).")
        label = selected_label(t.name)
        seconds = min(RENDER_SECONDS, t.episode_steps * t.control_dt)
        out.append(f"<h3>{_e(label)}</h3><p>Standing in its home keyframe; walking: the first "
                   f"{seconds:g} s of the task's commands (a {m['stand_up_s']:g} s stand-up ramp first) under "
                   f"the bundle's ONNX policy in the robot runtime on emulated motors, MuJoCo physics of its "
                   f"MJCF.{run} After the ramp the torso's path is {m['walked_m']:.2f} m long (sampled every "
                   f"{1 / GIF_FPS:g} s); the commands ask for {m['commanded_m']:.2f} m.</p>")
        if m["commanded_m"] > 0 and m["walked_m"] < STALL_FRACTION * m["commanded_m"]:
            out.append(f'<p class="note">{_e(label)} did not walk in the runtime simulation '
                       f"({m['walked_m']:.2f} m of the {m['commanded_m']:.2f} m commanded): its CoT there "
                       "says nothing about the design; the MJX evaluation above is the measurement.</p>")
        if backend is not None:
            times = ", ".join(f"{x:.1f}" for x in m["frame_times_s"])
            out.append(_figure(f"render_{t.name}_standing.png", f"{label} standing",
                               f"{_e(label)} at its home keyframe.", wide=True)
                       + _figure(f"render_{t.name}_walking.png", f"{label} walking",
                                 f"{_e(label)} walking, frames at t = {times} s of simulated time (stamped); "
                                 f"the camera follows the torso. Animation: "
                                 f'<a href="render_{t.name}_walking.gif">render_{t.name}_walking.gif</a> '
                                 f"({GIF_FPS} frames per simulated second).", wide=True))
    info = {"render_backend": backend, "render_errors": errors,
            "emulated": {k: v[0] for k, v in sims.items()}, "renders": meta}
    return "".join(out), info


def provenance(ctx) -> list[dict[str, Any]]:
    """Every file of the stages the report reads: path relative to the study folder, its sha256 now,
    and whether it matches stages.json (True, False, or None when its stage does not record it)."""
    from codesign.study.state import sha256_file

    stages = ctx.folder.record.get("stages", {})
    rows = []
    for stage in ("policy", "select", "evaluate", "bundle"):
        recorded = stages.get(stage, {}).get("files", {})
        folder = ctx.root / stage
        if not folder.is_dir():
            continue
        for p in sorted(folder.rglob("*")):
            if not p.is_file() or p.name.endswith(("-wal", "-shm", "-journal")):
                continue
            rel = p.relative_to(folder).as_posix()
            if stage == "bundle" and not rel.endswith(("policy.onnx", "deploy.toml", "manifest.json")):
                continue
            sha = sha256_file(p)
            rows.append({"file": f"{stage}/{rel}", "sha256": sha,
                         "matches_stages_json": None if rel not in recorded else recorded[rel] == sha})
    return rows


def _section_provenance(rows: list[dict[str, Any]]) -> str:
    def state(m):
        return "not recorded" if m is None else ("yes" if m else "NO: changed since its stage ran")

    bad = [r["file"] for r in rows if r["matches_stages_json"] is False]
    note = (f'<p class="note">{len(bad)} file(s) differ from what <code>stages.json</code> recorded: '
            f"{_e(', '.join(bad))}.</p>" if bad else "")
    return ("<h2>Provenance</h2><p>The files this report was built from (paths in the study folder), their "
            "sha256 when it was built, and whether they match <code>stages.json</code>; also in "
            '<a href="provenance.json">provenance.json</a>.</p>' + note
            + _table(["file", "sha256", "matches stages.json"],
                     [[r["file"], r["sha256"][:16] + "…", state(r["matches_stages_json"])] for r in rows]))


def _section_consistency(ctx, work: Path) -> str:
    """Tab. XVII and Fig. 10 from DIR/consistency/ (codesign/study/consistency.py), when it has been run."""
    import shutil

    from codesign.study.consistency import FOLDER

    found = [(t.name, ctx.root / FOLDER / f"{t.name}.json") for t in ctx.tasks]
    found = [(name, json.loads(path.read_text())) for name, path in found if path.is_file()]
    if not found:
        return ('<h2>Consistency over seeds (Tab. XVII, Fig. 10)</h2><p class="note">Not run for this study: '
                "<code>dogger consistency --study DIR --seeds 5</code> repeats each task's selection with five "
                "other seeds and adds the table here.</p>")
    parts = ["<h2>Consistency over seeds (Tab. XVII, Fig. 10)</h2>"]
    for name, data in found:
        header = ["design", "seed", "λ1", "λ2", "λ3", "ø [mm]", "o [mm]", "CoT [J/m]", f"vs {data['reference']} [%]",
                  "CoT in its selection [J/m]"]
        rows = [[r["label"], str(r["seed"]), f"{r['thigh_scale']:.2f}", f"{r['shank_scale']:.2f}",
                 f"{r['foot_scale']:.2f}", f"{r['wheel_diameter_mm']:.0f}", f"{r['spring_offset_mm']:.0f}",
                 _fmt(r["cot"]), _fmt(r["change_pct"], "{:+.2f}"), _fmt(r.get("cot_in_select"))]
                for r in data["rows"]]
        spread = data.get("change_pct_range")
        thesis = data.get("thesis_change_pct_range")
        goal = data.get("goal_pct")
        line = (f"Against the study's pick: {spread[0]:+.2f} … {spread[1]:+.2f} %" if spread
                else "No run's pick walked")
        if thesis:
            line += f" (thesis: {thesis[0]:+.2f} … {thesis[1]:+.2f} %"
            line += f"; goal ≤ {goal:g} %)" if goal is not None else ")"
        figs = []
        for suffix, alt, caption in (("cot", "CoT change per seed", "CoT of each seed's pick against the study's "
                                      "pick, all evaluated in one batch on the same episode."),
                                     ("designs", "parameters per seed", "The picks' parameters, normalised to "
                                      "the sampling box: different designs can reach near-equal CoT.")):
            src = ctx.root / FOLDER / f"{name}_{suffix}.png"
            if src.is_file():
                shutil.copyfile(src, work / f"consistency_{name}_{suffix}.png")
                figs.append(_figure(f"consistency_{name}_{suffix}.png", f"{name} {alt}", caption))
        parts.append(f"<h3>{_e(name)}</h3><p>{_e(data['title'])}. {_e(line)}. Each selection: "
                     f"{data['trials']} trials, batches of {data['batch']}, {data['startup_trials']} start-up.</p>"
                     + _table(header, rows) + '<div class="figs">' + "".join(figs) + "</div>")
    return "".join(parts)


def _section_specialised(ctx) -> str:
    """Tab. XVIII from DIR/specialised/ (codesign/study/specialised.py), when it has been run."""
    from codesign.study import specialised

    data = specialised.load(ctx.root)
    head = "<h2>Universal against specialised policies (Tab. XVIII, Fig. 11)</h2>"
    if data is None:
        return (head + '<p class="note">Not run for this study: <code>dogger specialise --study DIR</code> trains '
                "a policy on each compared design alone, with this study's preset, and adds the table here.</p>")
    header = ["design", "π_u reward", "π_s reward", "π_u vs π_s [%]", "thesis π_u / π_s", "CoT π_u [J/m]",
              "CoT π_s [J/m]", "CoT π_u vs π_s [%]"]
    rows = []
    for r in data["rows"]:
        t = r.get("thesis")
        rows.append([r["design"], _fmt(r["universal_reward"]), _fmt(r["specialised_reward"]),
                     _fmt(r["change_pct"], "{:+.1f}"),
                     f"{t[0]:.2f} / {t[1]:.2f} ({100 * (t[0] - t[1]) / t[1]:+.1f} %)" if t else "—",
                     _fmt(r.get("universal_cot")), _fmt(r.get("specialised_cot")),
                     _fmt(r.get("cot_change_pct"), "{:+.1f}")])
    steps = f"{data['train_steps']:,} env steps" if data.get("train_steps") else "the preset's env steps"
    return (head + f"<p>π_s trained on each design alone with the <code>{_e(data['preset'])}</code> preset "
            f"({_e(steps)}), the universal policy's hyper-parameters. Both policies on the same episode of "
            f"{_e(data['task'])} (seed {data['seed']}): its reward (the weighted reward terms summed) and CoT. Goal: "
            f"|π_u vs π_s| ≤ {data['goal_pct']:g} % on every design.</p>" + _table(header, rows))


def _section_outputs(ctx) -> str:
    rows = [[f"{t.name}*", f"export/{t.name}/print/", f"export/{t.name}/mjcf/scene.xml", f"bundle/{t.name}/"]
            for t in ctx.tasks]
    return ("<h2>Outputs</h2><p>In the study folder DIR beside this report (paths relative to it; not part "
            "of the report folder).</p>"
            + _table(["design", "print files", "model", "policy bundle"], rows)
            + "<p>Try a design with <code>dogger view DIR/export/TASK/mjcf/scene.xml --policy DIR/bundle/TASK"
              "</code>; deploy with <code>dogger deploy DIR/bundle/TASK --to HOST:/opt/dogger/bundle</code>.</p>")


def local_links(page: str) -> list[str]:
    """Every src and href of the page."""
    import re

    return re.findall(r'(?:src|href)="([^"]*)"', page)


def build_report(ctx, work: Path) -> dict[str, Any]:
    """Write index.html, its figures and provenance.json into `work` (the report stage's folder);
    returns stage info."""
    from codesign.study.runner import selected_label
    from geometry.design import Design

    spec, root = ctx.spec, ctx.root
    selected = ctx.selected()
    evals = {t.name: json.loads((root / "evaluate" / f"{t.name}.json").read_text()) for t in ctx.tasks}
    designs = {lab: Design.from_vector(v) for lab, v in spec.designs_to_compare}
    for t in ctx.tasks:
        designs[selected_label(t.name)] = Design.from_vector(selected[t.name]["best_design"])
    prov = provenance(ctx)
    renders, info = _section_renders(ctx, work)
    parts = [_section_study(ctx, selected, ctx.policy_info()), _section_designs(ctx, designs, evals, work),
             _section_cot(ctx, evals, work)]
    parts += [_section_task(ctx, t, evals[t.name], selected[t.name], work) for t in ctx.tasks]
    parts += [_section_design_space(ctx, selected), _section_consistency(ctx, work), _section_specialised(ctx), renders,
              _section_provenance(prov), _section_outputs(ctx)]
    (work / "provenance.json").write_text(json.dumps(prov, indent=1) + "\n")
    title = f"Dogger study {_e(spec.name)}"
    page = (f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>{title}</title>'
            f"<style>{_CSS}</style></head>\n<body>\n"
            f"<h1>Dogger co-design study <code>{_e(spec.name)}</code></h1>\n"
            + "\n".join(parts) + _CHECK_IMAGES + "\n</body></html>\n")
    for link in local_links(page):
        if "://" in link or link.startswith("/") or ".." in link or not (work / link).is_file():
            raise RuntimeError(f"report: the page links {link!r}, which is not a file of the report folder")
    (work / "index.html").write_text(page)
    return {**info, "images": sorted(p.name for p in work.glob("*.png")),
            "bounds": {n: [list(b) for b in at_bounds(sel["best_design"])] for n, sel in selected.items()}}


__all__ = ["at_bounds", "build_report", "commanded_axes", "history_png", "importance_png", "local_links",
           "commanded_path", "path_length", "pick_times", "provenance", "selection_wall_s", "smooth", "torso_displacement", "tracking_png",
           "walk_frames"]
