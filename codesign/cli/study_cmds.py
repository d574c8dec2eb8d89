"""`dogger study run|resume|check|status`: a whole co-design study in one folder (docs/study.md)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from codesign.cli._common import console, err_console, fail, quiet_mjx_import, refusals

UNTIL_HELP = "stop after this stage: policy, select, evaluate, export, bundle or report"
TIME_LIMIT_HELP = ("wall seconds for this run; then stop at the next training checkpoint, selection round "
                   "or stage, keep the work and exit 3 (resume continues)")
TIME_LIMIT_EXIT = 3
PARALLEL_HELP = ("select every task at once, each in its own process: a selection round is latency-bound "
                 "(one process keeps neither a GPU nor 2 CPU cores busy), so the tasks' rounds overlap; "
                 "on a CPU each splits its rounds over every core (the same results as without, to float "
                 "rounding)")


def _time_limit(seconds: Optional[float]) -> Optional[float]:
    if seconds is not None and not seconds > 0:
        fail(f"--time-limit = {seconds} is out of range; allowed: > 0 seconds")
    return seconds


study_app = typer.Typer(help="Co-design studies: policy → selection → print files, bundle and report.",
                        no_args_is_help=True)


def _stage_list(text: Optional[str], flag: str) -> tuple[str, ...]:
    from codesign.study import STAGE_NAMES

    if not text:
        return ()
    names = tuple(s.strip() for s in text.split(",") if s.strip())
    for n in names:
        if n not in STAGE_NAMES:
            fail(f"{flag} {n!r}: unknown stage; stages: {', '.join(STAGE_NAMES)}")
    return names


def _say(quiet: bool):
    def say(line: str) -> None:
        if not quiet or not line.startswith("  "):
            err_console.print(line, markup=False, highlight=False, soft_wrap=True)

    return say


def _summary(result) -> None:
    from rich.table import Table

    root = result.root
    ran = [o.name for o in result.outcomes if o.status == "ran"]
    skipped = [o.name for o in result.outcomes if o.status == "skipped"]
    console.print(f"study folder {root}: ran {', '.join(ran) or 'nothing'}"
                  + (f"; skipped {', '.join(skipped)}" if skipped else ""), soft_wrap=True)
    if result.stopped_in:
        err_console.print(f"stopped at the time limit in the {result.stopped_in} stage, its work kept; "
                          f"`dogger study resume {root}` continues", markup=False, soft_wrap=True)
        raise typer.Exit(TIME_LIMIT_EXIT)
    if not result.selected or not (root / "evaluate").is_dir():
        return
    from geometry.space import space_from_record

    spaces = {space_from_record(sel.get("design_space")).vector_text() for sel in result.selected.values()}
    table = Table(title="selected designs")
    table.add_column("task")
    table.add_column("design " + " | ".join(sorted(spaces)), no_wrap=True)
    for col in ("trial", "CoT J/m", "vs baseline"):
        table.add_column(col, justify="right", overflow="fold")
    for task, sel in result.selected.items():
        ev = root / "evaluate" / f"{task}.json"
        change = "—"
        if ev.is_file():
            data = json.loads(ev.read_text())
            row = next((r for r in data["rows"] if r["design"] == f"{task}*"), None)
            if row and row["cot_change_pct"] is not None:
                change = f"{row['cot_change_pct']:+.1f} % vs {data['baseline']}"
        table.add_row(task, ",".join(f"{x:.3g}" for x in sel["best_design"]), f"#{sel['best_trial']}",
                      f"{sel['best_value']:.2f}" + (" (penalty)" if sel["best_is_penalty"] else ""), change)
    console.print(table)
    for task in result.selected:
        if (root / "bundle" / task).is_dir():
            console.print(f"{task}: print files {root / 'export' / task / 'print'}, "
                          f"bundle {root / 'bundle' / task}", soft_wrap=True)
    if result.report.is_file():
        console.print(f"report: {result.report}", soft_wrap=True)


@study_app.command("run")
def run_command(
    study: Annotated[Path, typer.Argument(help="the study file (TOML, see docs/study.md)")],
    out: Annotated[Optional[Path],
                   typer.Option("--out", "-o", help="study folder (default runs/<name>)")] = None,
    until: Annotated[Optional[str], typer.Option("--until", help=UNTIL_HELP)] = None,
    redo: Annotated[Optional[str],
                    typer.Option("--redo", help="stages to run again, comma-separated")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="stage lines only, no progress")] = False,
    time_limit: Annotated[Optional[float], typer.Option("--time-limit", help=TIME_LIMIT_HELP)] = None,
    parallel_tasks: Annotated[bool, typer.Option("--parallel-tasks", help=PARALLEL_HELP)] = False,
) -> None:
    """Run a co-design study: train (or reuse) the policy, select a design per task, compare, export
    print files and the model, bundle the policy, write the report. Rerun to continue it."""
    with refusals():
        from codesign.study import load_study, run_study

        spec = load_study(study)
        until_stage = (_stage_list(until, "--until") or (None,))[0]
        quiet_mjx_import()
        folder = out or Path("runs") / spec.name
        try:
            result = run_study(spec, folder, say=_say(quiet), until=until_stage,
                               redo=_stage_list(redo, "--redo"), time_limit_s=_time_limit(time_limit),
                               parallel_tasks=parallel_tasks)
        except KeyboardInterrupt:
            fail(f"interrupted; `dogger study resume {folder}` continues where it stopped", 130)
    _summary(result)


@study_app.command("resume")
def resume_command(
    folder: Annotated[Path, typer.Argument(help="a study folder made by `dogger study run`")],
    until: Annotated[Optional[str], typer.Option("--until", help=UNTIL_HELP)] = None,
    redo: Annotated[Optional[str],
                    typer.Option("--redo", help="stages to run again, comma-separated")] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="stage lines only, no progress")] = False,
    time_limit: Annotated[Optional[float], typer.Option("--time-limit", help=TIME_LIMIT_HELP)] = None,
    parallel_tasks: Annotated[bool, typer.Option("--parallel-tasks", help=PARALLEL_HELP)] = False,
) -> None:
    """Continue a study where it stopped (from the folder's own study.toml)."""
    with refusals():
        from codesign.study import resume_study

        until_stage = (_stage_list(until, "--until") or (None,))[0]
        quiet_mjx_import()
        try:
            result = resume_study(folder, say=_say(quiet), until=until_stage,
                                  redo=_stage_list(redo, "--redo"), time_limit_s=_time_limit(time_limit),
                                  parallel_tasks=parallel_tasks)
        except KeyboardInterrupt:
            fail(f"interrupted; `dogger study resume {folder}` continues where it stopped", 130)
    _summary(result)


@study_app.command("check")
def check_command(study: Annotated[Path, typer.Argument(help="the study file")]) -> None:
    """Validate a study file and print what it would run; writes nothing."""
    with refusals():
        from codesign.study import load_study

        spec = load_study(study)
    console.print(f"{study}: valid study {spec.name!r} (digest {spec.digest()[:16]})", soft_wrap=True)
    console.print(spec.to_toml(), markup=False, highlight=False)


@study_app.command("status")
def status_command(folder: Annotated[Path, typer.Argument(help="a study folder")]) -> None:
    """The stages a study folder has finished."""
    from rich.table import Table

    with refusals():
        from codesign.study import status

        rows = status(folder)
    table = Table(title=str(folder))
    for col in ("stage", "done", "finished", "seconds"):
        table.add_column(col)
    for r in rows:
        table.add_row(r["stage"], "yes" if r["done"] else "no", r["finished"] or "",
                      "" if r["seconds"] is None else f"{r['seconds']:.1f}")
    console.print(table)


def register(app: typer.Typer) -> None:
    app.add_typer(study_app, name="study")
