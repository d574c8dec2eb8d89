"""`dogger select`: TPE design selection for a task under a policy (docs/selection.md).

Every argument is checked before any work: budgets, the task, the policy spec and the storage.
Optuna and the evaluators are imported inside the command.
"""

from __future__ import annotations

from pathlib import Path

from collections.abc import Callable
from typing import TYPE_CHECKING, Annotated, Optional

import typer

from codesign.cli._common import console, err_console, fail, quiet_mjx_import, refusals

if TYPE_CHECKING:  # heavy imports stay inside the command
    from codesign.selection import BatchPlan, SamplerConfig, SelectionResult, StorageHandle
    from codesign.selection import Progress as SelectionProgress
    from codesign.task import Task

DEFAULT_STORAGE = "sqlite:///runs/select/study.db"


def _positive(flag: str, value: int) -> None:
    if value < 1:
        fail(f"{flag} = {value} is out of range; allowed: an integer >= 1")


def dashboard_command(storage_url: str) -> str:
    """The optuna-dashboard command that opens a study's storage."""
    if storage_url.startswith("journal://"):
        return f"optuna-dashboard {storage_url[len('journal://') :]}"
    return f"optuna-dashboard {storage_url}"


def select_command(
    policy: Annotated[
        str,
        typer.Option(
            "--policy",
            help="policy directory (MJX evaluator), or analytic:NAME[:DELAY_S], a test/demo objective "
            "(bowl, coupled, hazard)",
        ),
    ],
    task: Annotated[str, typer.Option("--task", help="task1, task2 or the path of a task .toml")],
    trials: Annotated[
        int, typer.Option("--trials", help="COMPLETE trials wanted in the study in all")
    ] = 1000,
    batch: Annotated[int, typer.Option("--batch", help="designs per round after the start-up trials")] = 20,
    storage: Annotated[
        str,
        typer.Option(
            "--storage",
            help="Optuna storage URL: sqlite:///f.db, postgresql+psycopg2://..., journal:///f.log",
        ),
    ] = DEFAULT_STORAGE,
    seed: Annotated[int, typer.Option("--seed", help="study seed: evaluation noise/commands and TPE")] = 0,
    study_name: Annotated[
        Optional[str], typer.Option("--study-name", help="default: dogger-<task>-<policy>-seed<seed>")
    ] = None,
    startup_trials: Annotated[
        int, typer.Option("--startup-trials", help="random designs before TPE models (Tab. IX: 100)")
    ] = 100,
    startup_batch: Annotated[
        Optional[int],
        typer.Option(
            "--startup-batch", help="designs per start-up round (default: all start-up trials at once)"
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bar")] = False,
    backend: Annotated[
        str, typer.Option("--backend", help="physics of the MJX evaluator: jax (default) or warp (MuJoCo Warp, GPU)")
    ] = "jax",
) -> None:
    """Select the design with the lowest cost of transport for a task (Optuna TPE, Tab. IX).

    Rerun with a larger --trials to continue a study; run several at once on one storage to share it.
    """
    _positive("--trials", trials)
    _positive("--batch", batch)
    _positive("--startup-trials", startup_trials)
    if startup_batch is not None:
        _positive("--startup-batch", startup_batch)
    if seed < 0:
        fail(f"--seed = {seed} is out of range; allowed: an integer >= 0")
    with refusals():
        from codesign.task import load_task

        loaded = load_task(task)
        from codesign.selection import BatchPlan, SamplerConfig, make_evaluator, open_storage, workers

        design_space = None  # the analytic objectives are over the thesis's space
        if Path(policy).is_dir():  # a trained run: the MJX evaluator (imports JAX/MJX only then)
            from codesign.bundle import policy_space
            from codesign.cli._common import require_backend
            from codesign.selection.mjx_evaluator import install

            design_space = policy_space(policy)  # TPE searches the space the policy was trained on
            require_backend(backend)
            install(backend)
        elif backend != "jax":
            from codesign.env.backend import check_name

            check_name(backend)
        evaluator = make_evaluator(policy, loaded)
        handle = open_storage(storage, stale_callback=workers.retry_callback(1))
        plan = BatchPlan(batch_size=batch, startup_batch=startup_batch)
        sampler = SamplerConfig(n_startup_trials=startup_trials)
        result = _run(evaluator, loaded, handle, trials, plan, sampler, seed, study_name, policy, quiet,
                      design_space)
    _report(result)


def _run(
    evaluator: Callable,
    task: Task,
    handle: StorageHandle,
    budget: int,
    plan: BatchPlan,
    sampler: SamplerConfig,
    seed: int,
    study_name: str | None,
    policy: str,
    quiet: bool,
    design_space=None,
) -> SelectionResult:
    """Run `select` under a rich progress bar on stderr (started once the study is checked)."""
    import optuna
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from codesign.selection import select

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    kwargs = dict(
        budget=budget,
        storage=handle,
        study_name=study_name,
        seed=seed,
        plan=plan,
        sampler=sampler,
        policy=policy,
        design_space=design_space,
    )
    if quiet:
        return select(evaluator, task, **kwargs)
    columns = (
        TextColumn("[bold]select[/] {task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[rate]:.1f} trials/s"),
        TextColumn("best CoT {task.fields[best]}"),
        TimeElapsedColumn(),
    )
    bar = Progress(*columns, console=err_console, transient=False)
    tid = bar.add_task(task.name, total=budget, rate=0.0, best="—")

    def on_round(p: SelectionProgress) -> None:  # the first call comes once the study is open and checked
        best = f"{p.best_value:.2f} J/m (#{p.best_trial})" if p.best_trial is not None else "—"
        bar.update(tid, completed=min(p.n_complete, budget), rate=p.trials_per_s, best=best)
        bar.start()

    try:
        return select(evaluator, task, progress=on_round, **kwargs)
    finally:
        bar.stop()


def _report(result: SelectionResult) -> None:
    d = result.best_design
    lines = [
        f"study {result.study_name} in {result.storage_url}: {result.n_complete} complete trials "
        f"({result.session_trials} in this run, {result.n_failed_designs} failed designs)",
        f"best trial #{result.best_trial}: CoT {result.best_value:.2f} J/m"
        + ("  [red](every design failed: this is the penalty)[/]" if result.best_is_penalty else ""),
        "best design: "
        + ",".join(f"{v:g}" for v in d.as_vector())
        + f"  (ø sampled {result.best_params['wheel_diameter_mm']:.2f} mm)",
        f"inspect: {dashboard_command(result.storage_url)}",
    ]
    for line in lines:
        console.print(line, soft_wrap=True)


def register(app: typer.Typer) -> None:
    app.command("select")(select_command)
    app.command("evaluate")(evaluate_cmd)
    app.command("consistency")(consistency_cmd)
    app.command("specialise")(specialise_cmd)


def _chosen_designs(text: str, storage: Optional[str], space=None) -> dict:
    """Label -> Design for `--designs`: names and 'best' separated by ',' or any specs by ';', of the
    design `space` (default: the thesis's)."""
    from geometry import Design
    from geometry.space import load_space

    space = load_space(space)
    items = [t.strip() for t in (text.split(";") if ";" in text else text.split(","))]
    if ";" not in text and not all(t.lower() in space.named or t.lower() in ("best", "d1*", "d2*") for t in items):
        items = [text]  # one design given as its numbers
    chosen: dict = {"d1n": Design.named("d1n", space)}
    for item in items:
        if item.lower() == "best":
            if storage is None:
                raise ValueError("--designs best needs --storage URL of a selection study")
            from codesign.comparisons import best_design

            label, design = best_design(storage)
        else:
            design = Design.parse(item, space)
            label = design.label()
        chosen[label] = design
    return chosen


def evaluate_cmd(
    policy: Path = typer.Option(..., "--policy", help="A trained run folder."),
    task: str = typer.Option(..., "--task", help="task1, task2 or a task TOML."),
    designs: str = typer.Option("d1n,d2n,d1star,d2star", "--designs",
                                help="Names, 'best' (needs --storage) or λ1,λ2,λ3,ø,o separated by ';'."),
    storage: Optional[str] = typer.Option(None, "--storage", help="Study storage for 'best'."),
    seed: int = typer.Option(0, "--seed"),
    out: Optional[Path] = typer.Option(None, "--out", help="Write table.md, table.csv and cot.png here."),
) -> None:
    """Designs side by side on a task: Δs, E, CoT, CoT_mech and the change vs d1n (Tab. XIV)."""
    with refusals():
        from codesign.task import load_task

        loaded = load_task(task)
        if not Path(policy).is_dir():
            raise FileNotFoundError(f"--policy {policy}: not a run folder")
        from codesign.bundle import check_policy_designs, policy_space
        from codesign.comparisons import compare

        chosen = _chosen_designs(designs, storage, policy_space(policy))  # over the policy's design space
        check_policy_designs(policy, chosen.values())  # a design of another space: one line naming both

        table, results = compare(policy, loaded, chosen, seed=seed)
    console.print(table.to_rich())
    _flag_implausible(results, loaded, seed)
    if out is not None:
        from codesign.selection.charts import bar_chart_png

        out.mkdir(parents=True, exist_ok=True)
        (out / "table.md").write_text(table.to_markdown())
        (out / "table.csv").write_text(table.to_csv())
        bar_chart_png({loaded.name: table}, out / "cot.png", title=f"CoT change vs d1n, {loaded.name}")
        console.print(f"wrote {out}/table.md, table.csv, cot.png")


def _flag_implausible(results: dict, task: "Task", seed: int) -> int:
    """Print a red line per design whose result is not believable (robot.plausibility); returns how many."""
    from robot.plausibility import commanded_distance, implausible

    commanded = commanded_distance(task.commands(seed), task.control_dt)
    bad = 0
    for label, r in results.items():
        for reason in implausible(distance_m=r.distance, commanded_m=commanded, cot=r.cot,
                                  mech_energy_j=r.energy_mech_wh * 3600.0, fell=r.fell):
            err_console.print(f"[bold red]implausible:[/] {label}: {reason}")
            bad += 1
    return bad


def consistency_cmd(
    study: Optional[Path] = typer.Option(
        None, "--study", help="A study folder (dogger study run): repeat each of its tasks' selection with "
        "--seeds other seeds (its policy, budget and batch), evaluate the picks together and add Tab. XVII "
        "to its report. Resumable; --time-limit stops between rounds (exit 3)."),
    policy: Optional[Path] = typer.Option(None, "--policy", help="Without --study: a trained run folder; "
                                          "--out becomes a study of --task with this policy (seed 0)."),
    task: Optional[str] = typer.Option(None, "--task", help="Without --study: task1, task2 or a task TOML."),
    seeds: int = typer.Option(5, "--seeds", help="Selection runs besides the seed-0 one (the study's own): seeds "
                              "+1 ... +N (thesis: 5)."),
    trials: int = typer.Option(1000, "--trials", help="Without --study: trials per run (thesis: 1000)."),
    batch: int = typer.Option(20, "--batch", help="Without --study: designs per round."),
    startup_trials: int = typer.Option(100, "--startup-trials", help="Without --study: random start-up trials."),
    out: Path = typer.Option(Path("runs/consistency"), "--out", help="Without --study: the study folder made "
                             "for --policy and --task (rerun the same command to continue it)."),
    time_limit: Optional[float] = typer.Option(None, "--time-limit", help="Wall seconds, then stop at the next "
                                               "selection round, keep the work and exit 3."),
) -> None:
    """Consistency of the selection over seeds (thesis Fig. 10, Tab. XVII)."""
    if study is not None:
        return _consistency_of_study(study, seeds, time_limit, given=[n for n, v in (
            ("--policy", policy), ("--task", task)) if v is not None])
    _consistency_of_policy(policy, task, seeds=seeds, trials=trials, batch=batch, startup_trials=startup_trials,
                           out=out, time_limit=time_limit)


def _consistency_of_policy(policy: Optional[Path], task: Optional[str], *, seeds: int, trials: int, batch: int,
                           startup_trials: int, out: Path, time_limit: Optional[float]) -> None:
    """`--policy RUN --task T`: the same path as `--study`, on a study of one task that this writes in
    `out` (seed 0's selection, the reference) and selects only, so the numbers of the two modes agree."""
    from codesign.cli.study_cmds import TIME_LIMIT_EXIT, _say, _time_limit

    with refusals():
        import time

        import tomli_w

        from codesign.study.spec import parse_study

        if policy is None or task is None:
            raise ValueError("give --study DIR, or --policy RUN_DIR and --task TASK")
        _time_limit(time_limit)
        for flag, value, low in (("--trials", trials, 1), ("--batch", batch, 1), ("--startup-trials", startup_trials, 1)):
            if value < low:
                raise ValueError(f"{flag} = {value} is out of range; allowed: an integer >= {low}")
        if not startup_trials <= trials or not batch <= trials:
            raise ValueError(f"--startup-trials = {startup_trials} and --batch = {batch} must not exceed "
                             f"--trials = {trials}")
        if not 1 <= seeds <= 20:
            raise ValueError(f"--seeds = {seeds} is out of range; allowed: an integer from 1 to 20 (thesis: 5)")
        if not Path(policy).is_dir():
            raise FileNotFoundError(f"--policy {policy}: not a run folder")
        text = tomli_w.dumps({"study": {"name": "consistency", "preset": "paper",
                                        "policy": str(Path(policy).resolve()), "seed": 0, "tasks": [task],
                                        "trials": trials, "batch": batch, "startup_trials": startup_trials}})
        spec = parse_study(text, source="--policy/--task", base=Path.cwd())
        quiet_mjx_import()
        from codesign.study import consistency, run_study
        from codesign.study.selecting import TimeLimitReached

        say = _say(False)
        t0 = time.monotonic()
        result = run_study(spec, out, say=say, until="select", time_limit_s=time_limit)
        if result.stopped_in is not None:
            err_console.print("stopped at the time limit, the finished rounds kept; the same command continues",
                              markup=False, soft_wrap=True)
            raise typer.Exit(TIME_LIMIT_EXIT)
        try:
            left = None if time_limit is None else max(time_limit - (time.monotonic() - t0), 1e-3)
            tables = consistency.run_consistency(out, seeds=seeds, say=say, time_limit_s=left)
        except TimeLimitReached as stop:
            err_console.print(f"stopped at the time limit ({stop}), the finished rounds kept; the same command "
                              "continues", markup=False, soft_wrap=True)
            raise typer.Exit(TIME_LIMIT_EXIT) from None
    _print_consistency(tables, seeds, Path(out))


def _print_consistency(tables: dict, seeds: int, root: Path) -> None:
    for name, data in tables.items():
        spread = data["change_pct_range"]
        thesis = data["thesis_change_pct_range"]
        console.print(f"{name}: the picks of {seeds} other seeds against {data['reference']}: "
                      + (f"{spread[0]:+.2f} … {spread[1]:+.2f} %" if spread else "none walked")
                      + (f" (thesis {thesis[0]:+.2f} … {thesis[1]:+.2f} %)" if thesis else "")
                      + f"; table {root / 'consistency' / (name + '.md')}", soft_wrap=True)


def _consistency_of_study(root: Path, seeds: int, time_limit: Optional[float], given: list[str]) -> None:
    from codesign.cli.study_cmds import TIME_LIMIT_EXIT, _say, _time_limit

    with refusals():
        if given:
            raise ValueError(f"{', '.join(given)}: not with --study (the study folder fixes them)")
        _time_limit(time_limit)
        quiet_mjx_import()
        from codesign.study import consistency, resume_study
        from codesign.study.selecting import TimeLimitReached

        say = _say(False)
        try:
            tables = consistency.run_consistency(root, seeds=seeds, say=say, time_limit_s=time_limit)
        except TimeLimitReached as stop:
            err_console.print(f"stopped at the time limit ({stop}), the finished rounds kept; the same command "
                              "continues", markup=False, soft_wrap=True)
            raise typer.Exit(TIME_LIMIT_EXIT) from None
        resume_study(root, say=say, redo=("report",))
    _print_consistency(tables, seeds, root)
    console.print(f"report: {root / 'report' / 'index.html'}", soft_wrap=True)


def specialise_cmd(
    study: Optional[Path] = typer.Option(
        None, "--study", help="A study folder: train π_s for its compared designs with its preset, score them "
        "against its universal policy and add Tab. XVIII to its report. Resumable in --time-limit pieces."),
    policy: Optional[Path] = typer.Option(None, "--policy", help="Without --study: the universal policy's run "
                                          "folder."),
    designs: Optional[str] = typer.Option(None, "--designs", help="Designs (default d1n,d2n,d1star,d2star; with "
                                          "--study: its designs_to_compare)."),
    preset: str = typer.Option("paper", "--preset", help="Without --study: hyper-parameters of the specialised "
                               "runs."),
    steps: Optional[int] = typer.Option(None, "--steps", help="Override the preset's env steps."),
    out: Path = typer.Option(Path("runs/specialised"), "--out", help="Without --study: the runs' folder."),
    seed: int = typer.Option(0, "--seed", help="Without --study: the scoring episode's seed."),
    task: Optional[str] = typer.Option(None, "--task", help="Without --study: the task whose episode scores both "
                                       "policies (reward and CoT; default task1)."),
    time_limit: Optional[float] = typer.Option(None, "--time-limit", help="Wall seconds; then checkpoint, exit 3; "
                                               "the same command continues."),
) -> None:
    """Universal vs specialised policies (thesis Fig. 11, Tab. XVIII): trains one policy per design."""
    from codesign.cli.study_cmds import TIME_LIMIT_EXIT, _say, _time_limit

    with refusals():
        _time_limit(time_limit)
        if seed < 0:
            raise ValueError(f"--seed = {seed} is out of range; allowed: an integer >= 0")
        if steps is not None and steps < 1:
            raise ValueError(f"--steps = {steps} is out of range; allowed: an integer >= 1")
        if study is not None:
            given = [n for n, v in (("--policy", policy), ("--task", task)) if v is not None]
            if given:
                raise ValueError(f"{', '.join(given)}: not with --study (the study folder fixes them)")
            return _specialised_of_study(study, designs, steps, time_limit)
        from codesign.comparisons import specialise
        from codesign.task import load_task
        from codesign.training import resolve
        from geometry import parse_designs

        from codesign.bundle import policy_space

        if policy is None:
            raise ValueError("give --study DIR, or --policy RUN_DIR")
        # designs over the policy's design space (its named designs, or vectors of its dimension)
        chosen = {d.label(): d for d in parse_designs(designs or "d1n,d2n,d1star,d2star", policy_space(policy))}
        resolve(preset, None, {"num_timesteps": steps} if steps else None)  # refuse before training
        if not Path(policy).is_dir():
            raise FileNotFoundError(f"--policy {policy}: not a run folder")
        rows, complete = specialise(policy, chosen, preset=preset, out=out, task=load_task(task or "task1"),
                                    seed=seed, steps=steps, stop_after_s=time_limit, say=_say(False))
    if not complete:
        err_console.print("stopped at the time limit, the checkpoint kept; the same command continues",
                          markup=False, soft_wrap=True)
        raise typer.Exit(TIME_LIMIT_EXIT)
    _print_specialised(rows)


def _print_specialised(rows: list[dict]) -> None:
    from rich.table import Table

    table = Table(title=f"π_u vs π_s: episode reward and CoT on {rows[0]['task']}, each design" if rows else "π_u vs π_s")
    for col in ("design", "π_u reward", "π_s reward", "π_u vs π_s", "CoT π_u J/m", "CoT π_s J/m"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r["design"], f"{r['universal_reward']:.2f}", f"{r['specialised_reward']:.2f}",
                      f"{r['change_pct']:+.1f} %",
                      *(f"{r[k]:.1f}" if r.get(k) is not None else "—" for k in ("universal_cot", "specialised_cot")))
    console.print(table)


def _specialised_of_study(root: Path, designs: Optional[str], steps: Optional[int], time_limit: Optional[float]):
    from codesign.cli.study_cmds import TIME_LIMIT_EXIT, _say

    quiet_mjx_import()
    from codesign.study import resume_study, specialised
    from codesign.study.selecting import TimeLimitReached

    say = _say(False)
    chosen = [d.strip() for d in designs.split(",")] if designs else None
    try:
        data = specialised.run_specialised(root, designs=chosen, steps=steps, say=say, time_limit_s=time_limit)
    except TimeLimitReached as stop:
        err_console.print(f"stopped at the time limit ({stop}); the same command continues", markup=False,
                          soft_wrap=True)
        raise typer.Exit(TIME_LIMIT_EXIT) from None
    resume_study(root, say=say, redo=("report",))
    _print_specialised(data["rows"])
    console.print(f"table: {root / 'specialised' / 'specialised.md'}; report: {root / 'report' / 'index.html'}",
                  soft_wrap=True)
