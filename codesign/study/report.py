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
  7. provenance: the files stages.json records for the stages the page shows, their sha256 now
     against the recorded one;
  8. the output files: print files, model folder, bundle (paths in the study folder, not links).

Every figure is at least 1600 px wide (`DPI`), every axis has its unit, every figure a caption, every
legend sits below its panels; the page links only files inside the report folder and prints no
absolute path. What it shows is read from the study folder's files (`StudyFiles`, names in
`codesign.study.layout`); its HTML is the Jinja2 templates in `templates/`.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from codesign.study.layout import (CONSISTENCY_FOLDER, SPECIALISED_FOLDER, SPECIALISED_RESULT, STAGES_FILE, read_json,
                                   selected_label)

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


LEGEND_PT = 9.0  # legend text: at least 18 px where the page shows a figure (1100 px for a wide one)


def _save(fig, path: Path) -> None:
    fig.savefig(path, dpi=DPI, bbox_inches="tight")


def _below(fig, ncol: int):
    """The figure's legend under its panels (never over the data), in `LEGEND_PT` text."""
    handles, labels = [], []
    for ax in fig.axes:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    return fig.legend(handles, labels, loc="outside lower center", ncol=max(1, min(ncol, len(labels))),
                      fontsize=LEGEND_PT, frameon=False)


def legend_layout(fig, legend) -> dict[str, Any]:
    """Where the legend landed: its text size in the saved PNG's pixels, the PNG's width, and whether
    it overlaps any panel (for the tests and the stage info)."""
    fig.canvas.draw()
    box = legend.get_window_extent()
    overlaps = any(box.overlaps(ax.get_window_extent()) for ax in fig.axes)
    tight = fig.get_tightbbox(fig.canvas.get_renderer())
    return {"legend_font_px": LEGEND_PT * DPI / 72.0, "png_width_px": float(tight.width * DPI),
            "overlaps_panels": bool(overlaps)}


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
    fig, (ax, zoom) = plt.subplots(2, 1, figsize=(6.0, 5.0), sharex=True, height_ratios=(3, 2), layout="constrained")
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
    ax.set_title(f"{summary['task']}: optimisation history ({summary['n_complete']} complete trials)", fontsize=10)
    if done:
        _below(fig, 3)
    _save(fig, path)
    plt.close(fig)
    return ax.get_ylim(), zoom.get_ylim()


def importance_png(db: Path, study_name: str, path: Path, title: str = "") -> str:
    """Parameter importances as bars; returns "" or why they could not be computed (no PNG then)."""
    import optuna

    from geometry.space import space_from_record

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with tempfile.TemporaryDirectory() as tmp:  # read a copy: the study's own storage stays untouched
        copy = Path(tmp) / db.name
        shutil.copy2(db, copy)
        study = optuna.load_study(study_name=study_name, storage=f"sqlite:///{copy}")
        design_space = space_from_record(study.user_attrs.get("design_space"))  # thesis for older studies
        values = {t.value for t in study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))}
        if len(values) < 2:
            return "every trial has the same value, so no parameter explains any of it"
        try:
            imp = optuna.importance.get_param_importances(study)
        except (RuntimeError, ValueError, ZeroDivisionError) as exc:
            return f"optuna could not compute them: {exc}"
        del study
    plt = _pyplot()
    names = [f for f in design_space.names if f in imp][::-1]
    title = title or study_name
    fig, ax = plt.subplots(figsize=(6.0, 2.8))
    ax.barh([design_space.symbols[f] for f in names], [imp[f] for f in names], color="#1a9641")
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


def tracking_png(npz: Path, path: Path, title: str) -> dict[str, Any]:
    """Per commanded axis (vx; vy and yaw rate when the task commands them) one panel: each design's
    velocity over the evaluation episode, a `SMOOTH_S` moving average, and the command; the legend
    below the panels. Returns the panels' axis names ("axes") and `legend_layout`. Evaluations
    recorded before the per-axis arrays show vx only."""
    from codesign.selection.charts import design_colours

    data = np.load(npz)
    cmd, dt = data["commands"], float(data["dt"])
    labels = [str(x) for x in data["labels"]]
    axes = [a for a in AXES if a[0] in data.files and a[1] in commanded_axes(cmd)]
    t = np.arange(data["forward_velocity"].shape[1]) * dt
    n = max(1, int(round(SMOOTH_S / dt)))
    plt = _pyplot()
    fig, panels = plt.subplots(len(axes), 1, figsize=(7.0, 1.8 + 1.9 * len(axes)), sharex=True, squeeze=False,
                               layout="constrained")
    colours = design_colours(labels)
    for ax, (key, k, unit) in zip(panels[:, 0], axes, strict=True):
        vel = smooth(data[key], n)
        for i, lab in enumerate(labels):
            ax.plot(t, vel[i], color=colours[lab], linewidth=1.8 if lab.endswith("*") else 0.9, label=lab,
                    alpha=0.95 if lab.endswith("*") else 0.8)
        ax.plot(t, cmd[: len(t), k], color="black", linestyle="--", linewidth=1.0, label="command")
        ax.set_ylabel(unit)
    panels[0, 0].set_title(f"{title} ({SMOOTH_S:g} s moving average)", fontsize=10)
    panels[-1, 0].set_xlabel("time [s]")
    layout = legend_layout(fig, _below(fig, 6))
    _save(fig, path)
    plt.close(fig)
    return {"axes": [a[0] for a in axes], **layout}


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


# ----- the page: data read from the study folder, HTML from the templates -----------------------

TEMPLATES = Path(__file__).with_name("templates")


def _environment():
    import jinja2

    return jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=True,
                              undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True)


def _trip(t: Any) -> str:
    if isinstance(t, dict):
        return f"{t.get('kind', '?')} at {float(t.get('time', 0.0)):.2f} s ({t.get('detail', '')})"
    return str(t)


def _display_path(path: str) -> str:
    """A path as the report may print it: from `codesign/` on for a packaged policy (of any checkout),
    else its last two parts (the page never shows the absolute paths of the machine it was made on)."""
    parts = Path(path).parts
    for i in range(len(parts) - 1, 0, -1):
        if parts[i - 1] == "codesign" and parts[i] == "policies":
            return "/".join(parts[i - 1:])
    return "/".join(parts[-2:]) if Path(path).is_absolute() else Path(path).as_posix()


def _read_only(db: Path):
    import sqlite3

    return sqlite3.connect(f"file:{db}?mode=ro", uri=True)


def selection_wall_s(db: Path) -> float | None:
    """Seconds from the first trial's start to the last trial's end in an Optuna SQLite file (all
    sessions of the selection, pauses included), or None when it holds none (read-only)."""
    import datetime as dt
    import sqlite3

    try:
        con = _read_only(db)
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


def trial_counts(db: Path, study_name: str) -> dict[str, Any]:
    """What the task's Optuna database holds (read-only, SQL): every trial by state; of the complete
    ones those that fell (user attribute `failed` set: "fell", true, ...), of the FAIL ones those a
    stopped worker left (user attribute `stale`, the worker's id)."""
    con = _read_only(db)
    try:
        sid = con.execute("SELECT study_id FROM studies WHERE study_name = ?", (study_name,)).fetchone()
        if sid is None:
            raise RuntimeError(f"report: {db.name} holds no study {study_name!r}")
        states = dict(con.execute("SELECT state, COUNT(*) FROM trials WHERE study_id = ? GROUP BY state", sid))

        def attr(key: str, state: str) -> int:
            return int(con.execute(
                "SELECT COUNT(*) FROM trials t JOIN trial_user_attributes a ON a.trial_id = t.trial_id "
                "WHERE t.study_id = ? AND t.state = ? AND a.key = ? "
                "AND a.value_json NOT IN ('false', 'null', '0', '\"\"')",
                (sid[0], state, key)).fetchone()[0])

        return {"total": int(sum(states.values())), "complete": int(states.get("COMPLETE", 0)),
                "fell": attr("failed", "COMPLETE"), "fail": int(states.get("FAIL", 0)), "stale": attr("stale", "FAIL"),
                "other": sorted((k, int(v)) for k, v in states.items() if k not in ("COMPLETE", "FAIL"))}
    finally:
        con.close()


def _duration(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


class StudyFiles:
    """What the report shows, read from the study folder's files (`codesign.study.layout`), with the
    study's spec and tasks (`codesign.study.spec`); no stage module is imported."""

    def __init__(self, root: Path, spec, tasks) -> None:
        self.root, self.spec, self.tasks = Path(root), spec, list(tasks)
        self.record = read_json(self.root / STAGES_FILE) or {}
        self.policy = json.loads((self.root / "policy" / "policy.json").read_text())
        self.selected = {t.name: json.loads((self.root / "select" / f"{t.name}.json").read_text()) for t in self.tasks}
        self.evals = {t.name: json.loads((self.root / "evaluate" / f"{t.name}.json").read_text()) for t in self.tasks}


def _section_study(f: StudyFiles) -> dict:
    spec, record, policy = f.spec, f.record, f.policy
    stages = record.get("stages", {})
    steps = f", {policy['env_steps']:,} env steps" if "env_steps" in policy else ""
    source = policy["source"] if policy["source"] == "train" else _display_path(policy["source"])
    times = []
    for n in stages:
        if n == "select":
            walls = {t: selection_wall_s(f.root / "select" / sel["storage"]) for t, sel in f.selected.items()}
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
        ["episode steps", ", ".join(f"{t.name}: {t.episode_steps}" for t in f.tasks)],
        ["package / robot spec", f"dogger-codesign {record.get('package_version')} / "
                                 f"{str(record.get('robot_spec_sha256'))[:16]}…"],
        ["stage times", ", ".join(times)],
    ]
    return {"rows": rows, "smoke": spec.preset == "smoke",
            "all_failed": [(n, f"{sel['penalty']:g}") for n, sel in f.selected.items() if sel["best_is_penalty"]]}


def _section_designs(f: StudyFiles, designs: dict, work: Path) -> dict:
    from codesign.selection.charts import radar_chart_png, space_of

    base = f.spec.baseline
    radar_chart_png(designs, work / "designs_radar.png", dpi=DPI * 4 // 3)
    params = space_of(designs).parameters
    header = (["design"] + [p.symbol for p in params]
              + [f"{t.name} CoT [J/m] (vs {base})" for t in f.tasks])
    rows = []
    for lab, d in designs.items():  # scales to 2 decimals, lengths (mm) to 1
        cells = [lab] + [f"{x:.2f}" if p.unit == "" else f"{x:.1f}" for p, x in zip(params, d.space_vector())]
        for t in f.tasks:
            r = next((r for r in f.evals[t.name]["rows"] if r["design"] == lab), None)
            cells.append("" if r is None else f"{_fmt(r['cot'])} ({_fmt(r['cot_change_pct'], '{:+.1f}')} %)")
        rows.append(cells)
    return {"header": header, "rows": rows, "baseline": base}


def _section_cot(f: StudyFiles, work: Path) -> dict:
    from codesign.selection.charts import bar_chart_png
    from codesign.selection.reports import ComparisonTable
    from robot.energy import P_SYSTEM_W

    base = f.spec.baseline
    tables = {t.name: ComparisonTable(title=f.evals[t.name]["title"], baseline=base,
                                      rows=tuple({k: _nan(v) for k, v in r.items()}
                                                 for r in f.evals[t.name]["rows"]))
              for t in f.tasks}
    bar_chart_png(tables, work / "cot_change.png", metric="cot", dpi=DPI, omit_baseline=True)
    bar_chart_png(tables, work / "cot_mech_change.png", metric="cot_mech", dpi=DPI, omit_baseline=True)
    return {"baseline": base, "p_system": f"{P_SYSTEM_W:g}",
            "steps": ", ".join(f"{t.name} {t.episode_steps * t.control_dt:g} s" for t in f.tasks)}


def _section_task(f: StudyFiles, task, work: Path) -> dict:
    from codesign.selection.reports import METRICS

    name, ev, sel = task.name, f.evals[task.name], f.selected[task.name]
    rows = [[label.format(base=f.spec.baseline)] + [_fmt(r[key], fmt) for r in ev["rows"]]
            for key, label, fmt in METRICS]
    rows.append(["failed"] + ["yes" if r["failed"] else "no" for r in ev["rows"]])
    db = f.root / "select" / sel["storage"]
    history_png(sel, work / f"history_{name}.png")
    why = importance_png(db, sel["study_name"], work / f"importance_{name}.png", title=name)
    npz = f.root / "evaluate" / f"{name}_tracking.npz"
    shown = (tracking_png(npz, work / f"tracking_{name}.png",
                          f"{name}: velocity tracking over the evaluation episode (seed {f.spec.seed})")["axes"]
             if npz.is_file() else [])
    return {"name": name, "description": task.description, "vector": ", ".join(f"{x:g}" for x in sel["best_design"]),
            "best_trial": sel["best_trial"], "best_value": sel["best_value"], "storage": sel["storage"],
            "penalty": f"{sel['penalty']:g}", "counts": trial_counts(db, sel["study_name"]),
            "header": ["metric"] + [r["design"] for r in ev["rows"]], "rows": rows, "importance_note": why,
            "tracking": shown, "smooth_s": f"{SMOOTH_S:g}"}


def at_bounds(vector, margin: float = BOUND_MARGIN, design_space=None) -> list[tuple[str, str, float, float]]:
    """(field, "lower"/"upper", value, bound) for each parameter within `margin` of its range from
    a bound of the design space's sampling box (default: the thesis's)."""
    from geometry.space import load_space

    s = load_space(design_space)
    out = []
    for f, x, lo, hi in zip(s.names, vector, s.box_low, s.box_high, strict=True):
        span = hi - lo
        if x - lo <= margin * span:
            out.append((f, "lower", float(x), float(lo)))
        elif hi - x <= margin * span:
            out.append((f, "upper", float(x), float(hi)))
    return out


def study_space(f: StudyFiles):
    """The design space the study's selections searched (their summaries record it; the thesis's for
    studies run before design spaces existed). Selections over two spaces are refused."""
    from geometry.errors import DesignSpaceError
    from geometry.space import default_space, space_from_record

    spaces = {space_from_record(sel.get("design_space")) for sel in f.selected.values()}
    if len(spaces) > 1:
        raise DesignSpaceError(f"the study's selections searched {len(spaces)} design spaces: "
                               f"{', '.join(sorted(s.name for s in spaces))}")
    return spaces.pop() if spaces else default_space()


def _section_design_space(f: StudyFiles) -> dict:
    s = study_space(f)
    fields, symbols = s.names, s.symbols
    rows, notes = [], []
    for name, sel in f.selected.items():
        flags = {x: side for x, side, _, _ in at_bounds(sel["best_design"], design_space=s)}
        rows.append([selected_label(name)] + [f"{x:.3g}" + (f" ({flags[k]} bound)" if k in flags else "")
                                              for k, x in zip(fields, sel["best_design"], strict=True)])
        notes += [{"task": name, "symbol": symbols[k], "value": f"{x:.3g}", "side": side, "bound": f"{b:g}"}
                  for k, side, x, b in at_bounds(sel["best_design"], design_space=s)]
    box = ["range"] + [f"[{lo:g}, {hi:g}]" for lo, hi in zip(s.box_low, s.box_high, strict=True)]
    return {"header": ["design"] + [symbols[k] for k in fields], "rows": [box] + rows, "notes": notes,
            "margin": f"{BOUND_MARGIN:.0%}", "space": s.record()}


def _section_consistency(f: StudyFiles, work: Path) -> dict:
    """Tab. XVII and Fig. 10 from DIR/consistency/, when `dogger consistency --study DIR` has been run."""
    out = []
    for t in f.tasks:
        data = read_json(f.root / CONSISTENCY_FOLDER / f"{t.name}.json")
        if data is None:
            continue
        header = ["design", "seed", "λ1", "λ2", "λ3", "ø [mm]", "o [mm]", "CoT [J/m]",
                  f"vs {data['reference']} [%]", "CoT in its selection [J/m]"]
        rows = [[r["label"], str(r["seed"]), f"{r['thigh_scale']:.2f}", f"{r['shank_scale']:.2f}",
                 f"{r['foot_scale']:.2f}", f"{r['wheel_diameter_mm']:.0f}", f"{r['spring_offset_mm']:.0f}",
                 _fmt(r["cot"]), _fmt(r["change_pct"], "{:+.2f}"), _fmt(r.get("cot_in_select"))]
                for r in data["rows"]]
        spread, thesis, goal = data.get("change_pct_range"), data.get("thesis_change_pct_range"), data.get("goal_pct")
        line = (f"Against the study's pick: {spread[0]:+.2f} … {spread[1]:+.2f} %" if spread
                else "No run's pick walked")
        if thesis:
            line += f" (thesis: {thesis[0]:+.2f} … {thesis[1]:+.2f} %"
            line += f"; goal ≤ {goal:g} %)" if goal is not None else ")"
        figures = []
        for suffix, alt, caption in (("cot", "CoT change per seed", "CoT of each seed's pick against the study's "
                                      "pick, all evaluated in one batch on the same episode."),
                                     ("designs", "parameters per seed", "The picks' parameters, normalised to "
                                      "the sampling box: different designs can reach near-equal CoT.")):
            src = f.root / CONSISTENCY_FOLDER / f"{t.name}_{suffix}.png"
            if src.is_file():
                shutil.copyfile(src, work / f"consistency_{t.name}_{suffix}.png")
                figures.append({"src": f"consistency_{t.name}_{suffix}.png", "alt": f"{t.name} {alt}",
                                "caption": caption})
        out.append({"name": t.name, "title": data["title"], "line": line, "trials": data["trials"],
                    "batch": data["batch"], "startup": data["startup_trials"], "header": header, "rows": rows,
                    "figures": figures})
    return {"tasks": out}


def _section_specialised(f: StudyFiles) -> dict | None:
    """Tab. XVIII from DIR/specialised/, when `dogger specialise --study DIR` has been run."""
    data = read_json(f.root / SPECIALISED_FOLDER / SPECIALISED_RESULT)
    if data is None:
        return None
    rows = []
    for r in data["rows"]:
        t = r.get("thesis")
        rows.append([r["design"], _fmt(r["universal_reward"]), _fmt(r["specialised_reward"]),
                     _fmt(r["change_pct"], "{:+.1f}"),
                     f"{t[0]:.2f} / {t[1]:.2f} ({100 * (t[0] - t[1]) / t[1]:+.1f} %)" if t else "—",
                     _fmt(r.get("universal_cot")), _fmt(r.get("specialised_cot")),
                     _fmt(r.get("cot_change_pct"), "{:+.1f}")])
    return {"header": ["design", "π_u reward", "π_s reward", "π_u vs π_s [%]", "thesis π_u / π_s",
                       "CoT π_u [J/m]", "CoT π_s [J/m]", "CoT π_u vs π_s [%]"], "rows": rows,
            "preset": data["preset"], "task": data["task"], "seed": data["seed"], "goal": f"{data['goal_pct']:g}",
            "steps": f"{data['train_steps']:,} env steps" if data.get("train_steps") else "the preset's env steps"}


def _section_renders(f: StudyFiles, work: Path) -> tuple[dict, dict[str, Any]]:
    from codesign.study.render import gif_durations_ms, render_all
    from robot.bundle import load_bundle

    items, sims, meta = [], {}, {}
    for t in f.tasks:
        scene = str(f.root / "export" / t.name / "mjcf" / "scene.xml")
        seconds = min(RENDER_SECONDS, t.episode_steps * t.control_dt)
        cmds = t.commands(f.spec.seed)
        for attempt in range(1, EMULATION_ATTEMPTS + 1):
            standing, frames, times, sim, err = walk_frames(f.root / "bundle" / t.name, cmds, t.control_dt,
                                                            seconds)
            if not missed_replies(sim):
                break
        ramp = float(load_bundle(f.root / "bundle" / t.name).config.control.stand_up_s)
        picks = pick_times(times, ramp, WALK_FRAMES)
        # GIF frames on a 1/GIF_FPS grid, each lasting until the next: the GIF plays in real time.
        end = float(times[-1])
        gif = sorted({int(np.argmin(np.abs(times - x))) for x in np.arange(0.0, end - 1e-9, 1.0 / GIF_FPS)})
        gif_ms = gif_durations_ms([float(times[i]) for i in gif], end)
        # the runtime plays the schedule from the end of its stand-up ramp (robot.runtime)
        commanded = commanded_path(cmds, t.control_dt, 0.0, seconds)
        walked = path_length(frames, [i for i in gif if times[i] >= ramp - 1e-9] or picks)
        sims[t.name] = (sim, err)
        meta[t.name] = {"frame_times_s": [round(float(times[i]), 3) for i in picks], "stand_up_s": ramp,
                        "walked_m": walked, "commanded_m": commanded, "attempts": attempt,
                        "gif_frames": len(gif), "gif_ms": sum(gif_ms)}
        items.append({"scene": scene, "frames": [standing.tolist()], "width": STILL_SIZE[0],
                      "height": STILL_SIZE[1], "out": str(work / f"render_{t.name}_standing.png")})
        items.append({"scene": scene, "frames": [frames[i].tolist() for i in picks],
                      "labels": [f"t = {times[i]:.1f} s" for i in picks],
                      "width": FRAME_SIZE[0], "height": FRAME_SIZE[1],
                      "out": str(work / f"render_{t.name}_walking.png"),
                      "gif": str(work / f"render_{t.name}_walking.gif"),
                      "gif_frames": [frames[i].tolist() for i in gif],
                      "gif_labels": [f"t = {times[i]:.1f} s" for i in gif], "gif_fps": GIF_FPS,
                      "gif_durations_ms": gif_ms,
                      "gif_width": GIF_SIZE[0], "gif_height": GIF_SIZE[1]})
    with tempfile.TemporaryDirectory() as tmp:
        backend, errors = render_all({"items": items}, Path(tmp) / "job.json")
    shown = []
    for t in f.tasks:
        sim, err = sims[t.name]
        m = meta[t.name]
        run = ""
        if sim is not None:
            trips = ", ".join(_trip(x) for x in sim["run"].get("trips", [])) or "none"
            run = (f" Emulated run: {sim['seconds']:.1f} s, {sim['distance_m']:.2f} m, "
                   f"CoT {_fmt(sim['cot_j_per_m'])} J/m, safety trips: {trips}.")
        if err:
            run += f" The emulated run stopped: {err}."
        if m["attempts"] > 1:
            run += (f" Run {m['attempts']} of up to {EMULATION_ATTEMPTS}: the earlier ones tripped on CAN replies "
                    "the emulated motors sent too late (reply timeouts are wall-clock time, a loaded machine).")
        shown.append({"name": t.name, "label": selected_label(t.name), "run": run,
                      "seconds": f"{min(RENDER_SECONDS, t.episode_steps * t.control_dt):g}",
                      "stand_up": f"{m['stand_up_s']:g}", "walked": m["walked_m"], "commanded": m["commanded_m"],
                      "every": f"{1 / GIF_FPS:g}", "stalled": m["commanded_m"] > 0
                      and m["walked_m"] < STALL_FRACTION * m["commanded_m"],
                      "times": ", ".join(f"{x:.1f}" for x in m["frame_times_s"]), "gif_frames": m["gif_frames"],
                      "gif_s": m["gif_ms"] / 1000.0})
    info = {"render_backend": backend, "render_errors": errors,
            "emulated": {k: v[0] for k, v in sims.items()}, "renders": meta}
    return {"backend": backend, "errors": "; ".join(errors), "tasks": shown}, info


PROVENANCE_STAGES = ("policy", "select", "evaluate", CONSISTENCY_FOLDER, SPECIALISED_FOLDER)
REBUILT_STAGES = ("export", "bundle")


def provenance(f: StudyFiles) -> list[dict[str, Any]]:
    """Every file that `stages.json` records for the stages whose results the report shows (their
    committed outputs, nothing else in their folders): path in the study folder, its sha256 now (None
    when it is gone), and whether that is still the recorded one."""
    from codesign.study.state import sha256_file

    stages = f.record.get("stages", {})
    rows = []
    for stage in PROVENANCE_STAGES:
        for rel, recorded in sorted(stages.get(stage, {}).get("files", {}).items()):
            path = f.root / stage / rel
            sha = sha256_file(path) if path.is_file() else None
            rows.append({"file": f"{stage}/{rel}", "sha256": sha, "matches_stages_json": sha == recorded})
    return rows


def _section_provenance(f: StudyFiles, rows: list[dict[str, Any]]) -> dict:
    stages = f.record.get("stages", {})
    rebuilt = ", ".join(f"{s} {stages[s]['digest'][:16]}…" for s in REBUILT_STAGES if stages.get(s, {}).get("digest"))
    return {"rows": [[r["file"], (r["sha256"] or "missing")[:16] + "…",
                      "yes" if r["matches_stages_json"] else "NO: changed since its stage ran"] for r in rows],
            "bad": [r["file"] for r in rows if not r["matches_stages_json"]], "rebuilt": rebuilt or "not recorded"}


def _section_outputs(f: StudyFiles) -> dict:
    return {"rows": [[selected_label(t.name), f"export/{t.name}/print/", f"export/{t.name}/mjcf/scene.xml",
                      f"bundle/{t.name}/"] for t in f.tasks]}


def local_links(page: str) -> list[str]:
    """Every src and href of the page."""
    import re

    return re.findall(r'(?:src|href)="([^"]*)"', page)


def build_report(ctx, work: Path) -> dict[str, Any]:
    """Write index.html (the templates in `templates/`), its figures and provenance.json into `work`
    (the report stage's folder) from the study folder `ctx.root` (with the study's spec and tasks,
    `ctx.spec` and `ctx.tasks`); returns stage info."""
    from geometry.design import Design

    f = StudyFiles(ctx.root, ctx.spec, ctx.tasks)
    space = study_space(f)
    designs = {lab: Design.from_vector(v, space) for lab, v in f.spec.designs_to_compare}
    for t in f.tasks:
        designs[selected_label(t.name)] = Design.from_vector(f.selected[t.name]["best_design"], space)
    prov = provenance(f)
    renders, info = _section_renders(f, work)
    sections = [("study", _section_study(f)), ("designs", _section_designs(f, designs, work)),
                ("cot", _section_cot(f, work))]
    sections += [("task", _section_task(f, t, work)) for t in f.tasks]
    sections += [("design_space", _section_design_space(f)), ("consistency", _section_consistency(f, work)),
                 ("specialised", _section_specialised(f)), ("renders", renders),
                 ("provenance", _section_provenance(f, prov)), ("outputs", _section_outputs(f))]
    page = _environment().get_template("report.html.j2").render(
        name=f.spec.name, sections=[{"template": f"{n}.html.j2", "data": d} for n, d in sections])
    (work / "provenance.json").write_text(json.dumps(prov, indent=1) + "\n")
    for link in local_links(page):
        if "://" in link or link.startswith("/") or ".." in link or not (work / link).is_file():
            raise RuntimeError(f"report: the page links {link!r}, which is not a file of the report folder")
    (work / "index.html").write_text(page)
    return {**info, "images": sorted(p.name for p in work.glob("*.png")),
            "bounds": {n: [list(b) for b in at_bounds(sel["best_design"], design_space=space)]
                       for n, sel in f.selected.items()}}


__all__ = ["StudyFiles", "at_bounds", "build_report", "commanded_axes", "commanded_path", "history_png",
           "importance_png", "local_links", "path_length", "pick_times", "provenance", "selection_wall_s", "smooth",
           "torso_displacement", "tracking_png", "trial_counts", "walk_frames"]
