"""`run_study`: the six stages of a co-design study, each skipped when its outputs are valid.

    policy   → DIR/policy/     trained run folder (policy = "train") or policy.json naming the policy
    select   → DIR/select/     <task>.db (Optuna SQLite), <task>.json (best design, every trial)
    evaluate → DIR/evaluate/   <task>.json/.csv/.md (comparison vs the baseline), <task>_tracking.npz
    export   → DIR/export/     <task>/print (STL, 3MF, STEP, manifest), <task>/mjcf (model folder)
    bundle   → DIR/bundle/     <task>/ (ONNX policy, deploy.toml, model/, manifest.json)
    report   → DIR/report/     index.html and its PNGs

A stage works in DIR/.partial/<stage>/ and is renamed into place when complete, then recorded in
DIR/stages.json (see `state`). The select stage keeps its partial folder across an interruption
(its Optuna storages: finished trials are not evaluated again; with `parallel_tasks` each task's
selection runs in its own process, see `selecting`); the policy stage resumes training
from its last checkpoint; the other stages start over.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from codesign.study import state
from codesign.study.layout import selected_label  # noqa: F401  (also the stages' label for importers)
from codesign.study.selecting import TimeLimitReached, finite_or_none
from codesign.study.spec import POLICY_PACKAGED, StudyError, StudySpec, load_study, packaged_policy_dir

STAGE_NAMES = ("policy", "select", "evaluate", "export", "bundle", "report")
UPSTREAM: dict[str, list[str]] = {
    "policy": [],
    "select": ["policy"],
    "evaluate": ["policy", "select"],
    "export": ["select"],
    "bundle": ["policy", "select", "export"],
    "report": ["policy", "select", "evaluate", "export", "bundle"],
}
# Files left out of a stage's digest: they embed a creation time (the rest is deterministic).
_VOLATILE = (".3mf", ".step", "manifest.json", ".db", ".npz", ".ckpt")


def _stable(rel: str) -> bool:
    return not rel.endswith(_VOLATILE) and not rel.startswith("tb/")


Hook = Callable[[str, dict[str, Any]], None]
Say = Callable[[str], None]


@dataclasses.dataclass
class StageOutcome:
    name: str
    status: str  # "ran" | "skipped" | "stopped" (at the time limit)
    seconds: float
    reason: str = ""


@dataclasses.dataclass
class StudyResult:
    root: Path
    outcomes: list[StageOutcome]
    selected: dict[str, dict[str, Any]]  # task -> select summary (best design, value, ...)
    stopped_in: str | None = None  # the stage the time limit stopped, None when the run finished

    @property
    def report(self) -> Path:
        return self.root / "report" / "index.html"


class Context:
    """What the stages share: the spec, the folder, the loaded tasks, hooks and messages."""

    def __init__(self, spec: StudySpec, folder: state.StudyFolder, say: Say, hook: Hook | None,
                 deadline: float | None = None, parallel_tasks: bool = False) -> None:
        self.spec, self.folder, self.root = spec, folder, folder.root
        self.parallel_tasks = parallel_tasks  # the select stage runs each task in its own process
        self.tasks = spec.load_tasks()
        self.evaluation_tasks = dict(zip((t.name for t in self.tasks), spec.load_evaluation_tasks(), strict=True))
        self.say = say
        self._hook = hook
        self.deadline = deadline  # time.monotonic() at which to stop, or None

    def time_left(self) -> float | None:
        """Seconds to the time limit (<= 0 once past it), or None without a limit."""
        return None if self.deadline is None else self.deadline - time.monotonic()

    def hook(self, point: str, **info: Any) -> None:
        if self._hook is not None:
            self._hook(point, info)

    # ----- the policy, once the policy stage has run ------------------------------------------
    def policy_info(self) -> dict[str, Any]:
        return json.loads((self.root / "policy" / "policy.json").read_text())

    def checkpoint(self) -> Path:
        info = self.policy_info()
        ckpt = Path(info["checkpoint"])
        return ckpt if ckpt.is_absolute() else self.root / "policy" / ckpt

    def policy_tag(self) -> str:
        return f"sha256:{self.policy_info()['sha256'][:16]}"

    def design_space(self):
        """The design space the policy was trained on (policy.json; the thesis's for studies before spaces)."""
        from geometry.space import space_from_record

        return space_from_record(self.policy_info().get("design_space"))

    def evaluator(self, task, *, evaluation: bool = False):
        """The task's evaluator: as selection runs it, or (`evaluation`) as `dogger evaluate` does."""
        from codesign.study.evaluators import evaluator_for

        on = task.disturbances.in_evaluation if evaluation else True
        return evaluator_for(self.checkpoint(), self.policy_info()["sha256"], task, self.spec.batch, disturbances=on)

    def selected(self) -> dict[str, dict[str, Any]]:
        return {t.name: json.loads((self.root / "select" / f"{t.name}.json").read_text()) for t in self.tasks}




# ----- stages -------------------------------------------------------------------------------


def stage_policy(ctx: Context, work: Path) -> dict[str, Any]:
    from codesign.evaluation import checkpoint_file

    spec = ctx.spec
    if spec.trains:
        import tomli_w

        from codesign import training

        cfg = None
        if spec.training_tables():
            cfg = work / "study_overrides.toml"
            cfg.write_bytes(tomli_w.dumps(spec.training_tables()).encode())
        resume = (work / "config.toml").exists()
        if resume:
            ctx.say("  continuing the interrupted training run")

        def progress(steps: int, metrics: dict[str, float]) -> None:
            ret = metrics.get("episode/return")
            ctx.say(f"  train {steps:,} env steps" + (f", return {ret:.4g}" if ret is not None else ""))
            ctx.hook("policy", env_steps=steps)

        left = ctx.time_left()
        result = training.run(spec.preset, work, config_file=cfg, overrides=spec.training_overrides(),
                              resume=resume, progress_fn=progress,
                              stop_after_s=None if left is None else max(left, 0.0))
        if not result.complete:
            raise TimeLimitReached(f"training checkpointed at {result.env_steps:,} env steps")
        ckpt = checkpoint_file(work)
        info = {"source": "train", "preset": spec.preset, "checkpoint": ckpt.relative_to(work).as_posix(),
                "env_steps": int(result.env_steps), "sha256": state.sha256_file(ckpt)}
    else:
        source = packaged_policy_dir(spec.source) if spec.policy == POLICY_PACKAGED else Path(spec.policy)
        ckpt = checkpoint_file(source).resolve()
        info = {"source": str(source), "checkpoint": str(ckpt), "sha256": state.sha256_file(ckpt)}
    from codesign.bundle import policy_space

    info["design_space"] = policy_space(ckpt).record()  # what the selection searches
    state.write_json(work / "policy.json", info)
    return {"checkpoint_sha256": info["sha256"]}


def _policy_still_valid(ctx: Context) -> tuple[bool, str]:
    """A referenced (not trained) policy must still be the checkpoint the study used."""
    info = ctx.policy_info()
    if info.get("source") == "train":
        return True, ""
    ckpt = Path(info["checkpoint"])
    if not ckpt.is_file():
        return False, f"the policy checkpoint {ckpt} is gone"
    if state.sha256_file(ckpt) != info["sha256"]:
        return False, f"the policy checkpoint {ckpt} changed"
    return True, ""


def stage_select(ctx: Context, work: Path) -> dict[str, Any]:
    from codesign.study import selecting

    if ctx.parallel_tasks and len(ctx.tasks) > 1:
        summaries = selecting.select_in_processes(ctx, work)
    else:
        summaries = {task.name: selecting.select_task(ctx, task, work) for task in ctx.tasks}
    return {name: {"best_value": s["best_value"], "best_design": s["best_design"]}
            for name, s in summaries.items()}


def stage_evaluate(ctx: Context, work: Path) -> dict[str, Any]:
    from codesign.selection.reports import comparison_table

    spec = ctx.spec
    selected = ctx.selected()
    out: dict[str, Any] = {}
    for selected_on in ctx.tasks:
        # a task may name another for its evaluation (task 2: selected on 300 s of random commands,
        # evaluated on the 2-minute sequence of 16 commands, as in the thesis); files stay per task
        task = ctx.evaluation_tasks[selected_on.name]
        name = selected_on.name
        # the other tasks' picks too: the cross-validation of Sec. IV-C (is each pick best at its own task?)
        picks = [name] + [t.name for t in ctx.tasks if t.name != name]
        labels = [lab for lab, _ in spec.designs_to_compare] + [selected_label(p) for p in picks]
        vectors = [list(v) for _, v in spec.designs_to_compare] + [selected[p]["best_design"] for p in picks]
        rows = ctx.design_space().evaluated_vectors(np.array(vectors))  # thesis: the vectors as they are
        results, vel = ctx.evaluator(task, evaluation=True).run(rows, spec.seed)
        by_label = dict(zip(labels, results, strict=True))
        on = "" if task.name == name else f" on {task.name}"
        title = f"{name}: simulation{on}, seed {spec.seed}, {task.episode_steps} steps"
        table = comparison_table(by_label, baseline=spec.baseline, title=title)
        rows = [{k: (finite_or_none(v) if isinstance(v, float) else v) for k, v in r.items()} for r in table.rows]
        data = {
            "task": name, "evaluation_task": task.name, "seed": spec.seed, "episode_steps": task.episode_steps,
            "baseline": spec.baseline, "title": table.title,
            "designs": {lab: {"vector": vec, **res.as_attrs(), "failed": res.failed}
                        for lab, vec, res in zip(labels, vectors, results, strict=True)},
            "rows": rows,
            "selected": {"label": selected_label(name),
                         "cot_in_select": selected[name]["best_value"]},
            "cross_validation": _cross_validation(name, picks, by_label),
        }
        state.write_json(work / f"{name}.json", data)
        (work / f"{name}_comparison.csv").write_text(table.to_csv())
        (work / f"{name}_comparison.md").write_text(f"# {table.title}\n\n" + table.to_markdown())
        np.savez(work / f"{name}_tracking.npz", forward_velocity=vel[..., 0], lateral_velocity=vel[..., 1],
                 yaw_rate=vel[..., 2], commands=task.commands(spec.seed),
                 labels=np.array(labels), dt=np.array(task.control_dt))
        out[name] = {lab: r["cot_change_pct"] for lab, r in zip(labels, rows, strict=True)}
        ctx.say(f"  evaluate {name}{on}: " + ", ".join(
            f"{r['design']} CoT {r['cot']:.2f}" if r["cot"] is not None else f"{r['design']} CoT —"
            for r in rows))
        cross = data["cross_validation"]
        if cross["best_design"] is None:
            ctx.say(f"  {name}: no design walked the whole task (every one fell or was not finite)")
        else:
            ctx.say(f"  {name}: lowest CoT {cross['best_design']}"
                    + ("" if cross["own_pick_is_best"] else f" (not this task's pick {selected_label(name)})"))
    return out


def _cross_validation(task: str, picks: list[str], by_label: dict) -> dict[str, Any]:
    """Each task's pick on `task`: its CoT, and whether `task`'s own pick has the lowest CoT of all the
    designs evaluated (the thesis's question in Sec. IV-C)."""
    cots = {lab: (None if r.failed else finite_or_none(float(r.cot))) for lab, r in by_label.items()}
    walked = {lab: c for lab, c in cots.items() if c is not None}
    best = min(walked, key=walked.__getitem__) if walked else None
    own = selected_label(task)
    return {"picks": {selected_label(p): cots[selected_label(p)] for p in picks},
            "best_design": best, "own_pick_is_best": best == own}


def _design(vector: list[float], record: dict | None = None):
    """The selected design over its selection's design space (the thesis's for older summaries)."""
    from geometry.design import Design
    from geometry.space import space_from_record

    return Design.from_vector(vector, space_from_record(record))


def stage_export(ctx: Context, work: Path) -> dict[str, Any]:
    from mjcf_builder.writer import write_model_dir
    from printable.export import export_design

    out: dict[str, Any] = {}
    for name, sel in ctx.selected().items():
        design = _design(sel["best_design"], sel.get("design_space"))
        manifest = export_design(design, work / name / "print")
        ctx.say(f"  export {name}: {design.label()} print files ({len(manifest['parts'])} parts)")
        ctx.hook("export", task=name, written="print")
        summary = write_model_dir(design, work / name / "mjcf")
        ctx.hook("export", task=name, written="mjcf")
        out[name] = {"design": design.as_vector().tolist(), "parts": len(manifest["parts"]),
                     "total_mass_kg": summary["total_mass_kg"]}
    return out


def stage_bundle(ctx: Context, work: Path) -> dict[str, Any]:
    from codesign.bundle import deploy_params_from_spec, training_env, write_bundle
    from codesign.ppo.export import policy_arrays
    from robot.bundle import load_bundle

    arrays = policy_arrays(ctx.checkpoint())
    env = training_env(ctx.checkpoint())  # the [trained] ranges of the policy's own randomisation
    out: dict[str, Any] = {}
    for name, sel in ctx.selected().items():
        design = _design(sel["best_design"], sel.get("design_space"))
        path = write_bundle(arrays, design.space_vector(), deploy_params_from_spec(design, env=env),
                            ctx.root / "export" / name / "mjcf", work / name, space=design.space)
        load_bundle(path)
        ctx.say(f"  bundle {name}: {design.label()} → bundle/{name}")
        out[name] = {"design": design.as_vector().tolist()}
    return out


def stage_report(ctx: Context, work: Path) -> dict[str, Any]:
    from codesign.study.report import build_report

    return build_report(ctx, work)


STAGES: dict[str, Callable[[Context, Path], dict[str, Any]]] = {
    "policy": stage_policy, "select": stage_select, "evaluate": stage_evaluate,
    "export": stage_export, "bundle": stage_bundle, "report": stage_report,
}


# ----- the study ----------------------------------------------------------------------------


def _task_files(spec: StudySpec) -> tuple[list[str], dict[str, str]]:
    """Task references for the folder's study.toml and the task files to copy into DIR/tasks/."""
    from codesign.task import BUILTIN_TASKS

    refs, files = [], {}
    for ref, name in zip(spec.tasks, spec.task_names, strict=True):
        if ref in BUILTIN_TASKS:
            refs.append(ref)
        else:
            files[name] = Path(ref).read_text()
            refs.append(f"tasks/{name}.toml")
    return refs, files


def run_study(spec: StudySpec, out: str | Path, *, say: Say = print, hook: Hook | None = None,
              until: str | None = None, redo: tuple[str, ...] = (),
              time_limit_s: float | None = None, parallel_tasks: bool = False) -> StudyResult:
    """Run (or continue) the study `spec` in the folder `out`.

    Args:
      spec: a validated study (`load_study`).
      out: the study folder; created, or continued if it holds this study.
      say: where progress lines go.
      hook: `hook(point, info)` called inside the stages (tests use it to interrupt a study).
      until: stop after this stage.
      redo: stages to run again even if valid (later stages follow when their inputs change).
      time_limit_s: wall seconds for this call. Past them the study stops at the next safe point
        (a training iteration, a selection round, or before the next stage; the first stage to run
        always makes some progress) and `StudyResult.stopped_in` names the stage; rerunning continues.
      parallel_tasks: run each task's selection in its own process, all at once (`selecting`; for a
        GPU, where a round is latency-bound). The outputs are the same as without.

    Raises:
      StudyError: the folder holds another study, version or robot spec; or it is in use.
    """
    for name in (*redo, *([until] if until else [])):
        if name not in STAGE_NAMES:
            raise StudyError(f"unknown stage {name!r}; stages: {', '.join(STAGE_NAMES)}")
    folder = state.StudyFolder(Path(out).resolve(), spec)
    new = folder.check()
    with folder.lock():
        if new:
            refs, files = _task_files(spec)
            folder.create(spec.to_toml(refs), files)
        deadline = None if time_limit_s is None else time.monotonic() + time_limit_s
        ctx = Context(spec, folder, say, hook, deadline, parallel_tasks)
        outcomes: list[StageOutcome] = []
        last = STAGE_NAMES.index(until) if until else len(STAGE_NAMES) - 1
        for i, name in enumerate(STAGE_NAMES[: last + 1]):
            inputs = folder.inputs_hash(name, UPSTREAM[name])
            ok, why = folder.is_valid(name, inputs, _stable)
            if ok and name == "policy":
                ok, why = _policy_still_valid(ctx)
            if ok and name in redo:
                ok, why = False, "--redo"
            if ok:
                say(f"[{i + 1}/{len(STAGE_NAMES)}] {name}: skipped (done, inputs unchanged)")
                outcomes.append(StageOutcome(name, "skipped", 0.0))
                continue
            left = ctx.time_left()
            if left is not None and left <= 0 and any(o.status == "ran" for o in outcomes):
                say(f"[{i + 1}/{len(STAGE_NAMES)}] {name}: not started (time limit)")
                outcomes.append(StageOutcome(name, "stopped", 0.0, "time limit"))
                return StudyResult(folder.root, outcomes, {}, stopped_in=name)
            say(f"[{i + 1}/{len(STAGE_NAMES)}] {name}: running ({why})")
            if folder.entry(name) is not None:
                folder.forget(name)
            work = folder.fresh_partial(name, inputs, keep_matching=name in ("policy", "select"))
            tic = time.perf_counter()
            try:
                info = STAGES[name](ctx, work)
            except TimeLimitReached as stop:
                seconds = time.perf_counter() - tic
                say(f"[{i + 1}/{len(STAGE_NAMES)}] {name}: stopped at the time limit after {seconds:.1f} s ({stop})")
                outcomes.append(StageOutcome(name, "stopped", seconds, str(stop)))
                return StudyResult(folder.root, outcomes, {}, stopped_in=name)
            seconds = time.perf_counter() - tic
            folder.commit(name, inputs, work, keep=_stable, seconds=seconds, info=info)
            say(f"[{i + 1}/{len(STAGE_NAMES)}] {name}: done in {seconds:.1f} s")
            outcomes.append(StageOutcome(name, "ran", seconds, why))
        selected = ctx.selected() if folder.entry("select") else {}
    return StudyResult(folder.root, outcomes, selected)


def open_study(root: str | Path, needs: tuple[str, ...]) -> tuple[Path, StudySpec, state.StudyFolder]:
    """(root, spec, folder) of an existing study folder whose stages `needs` are done, for the commands
    that work on a study after it ran (consistency, specialise); StudyError naming what to run first."""
    root = Path(root).resolve()
    if not (root / state.STAGES_FILE).exists():
        raise StudyError(f"{root} is not a study folder (no {state.STAGES_FILE}); run `dogger study run` first")
    spec = load_study(root / state.SPEC_FILE)
    folder = state.StudyFolder(root, spec)
    folder.check()
    missing = [n for n in needs if folder.entry(n) is None]
    if missing:
        raise StudyError(f"{root}: the study's {' and '.join(missing)} stage is not finished; "
                         f"run `dogger study resume {root}` first")
    return root, spec, folder


def resume_study(root: str | Path, **kwargs: Any) -> StudyResult:
    """Continue the study in `root` from its own study.toml (same checks as `run_study`)."""
    root = Path(root)
    if state.StudyFolder.read_record(root) is None:
        raise StudyError(f"{root} is not a study folder (no {state.STAGES_FILE}); "
                         "start one with `dogger study run STUDY.toml --out DIR`")
    spec = load_study(root / state.SPEC_FILE)
    return run_study(spec, root, **kwargs)


def status(root: str | Path) -> list[dict[str, Any]]:
    """The recorded stages of a study folder (for `dogger study status`)."""
    record = state.StudyFolder.read_record(Path(root))
    if record is None:
        raise StudyError(f"{root} is not a study folder (no {state.STAGES_FILE})")
    stages = record.get("stages", {})
    return [{"stage": n, "done": n in stages, "finished": stages.get(n, {}).get("finished"),
             "seconds": stages.get(n, {}).get("seconds")} for n in STAGE_NAMES]
