"""Design selection: TPE settings, the loop on analytic objectives, storages, resume, workers, CLI."""

from __future__ import annotations

import functools
import json
import math
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

import numpy as np
import optuna
import pytest
import typer
from optuna.trial import TrialState
from typer.testing import CliRunner

from codesign.selection import (
    BatchPlan,
    EvalResult,
    EvaluatorError,
    SamplerConfig,
    SelectionError,
    StorageError,
    StudyMismatchError,
    analytic,
    evaluators,
    loop,
    make_evaluator,
    open_storage,
    register_evaluator,
    select,
    workers,
)
from codesign.task import load_task
from geometry.design import BOX_HIGH, BOX_LOW, Design, snap_wheel_diameter

REPO = Path(__file__).resolve().parents[2]
TASK = load_task("task1")
SMALL = SamplerConfig(n_startup_trials=20)
optuna.logging.set_verbosity(optuna.logging.WARNING)

# A worker process: runs `select` on a shared storage until the budget is reached.
WORKER = r"""
import json, sys
import optuna
optuna.logging.set_verbosity(optuna.logging.WARNING)
from codesign.task import load_task
from codesign.selection import BatchPlan, SamplerConfig, make_evaluator, select
a = json.loads(sys.argv[1])
task = load_task("task1")
if a["barrier"]:  # start together: wait until every worker has imported everything
    import os, pathlib, time
    pathlib.Path(a["barrier"], str(os.getpid())).touch()
    while len(os.listdir(a["barrier"])) < a["workers"]:
        time.sleep(0.01)
r = select(make_evaluator(a["policy"], task), task, budget=a["budget"], storage=a["storage"],
           study_name=a["study"], plan=BatchPlan(batch_size=a["batch"]),
           sampler=SamplerConfig(n_startup_trials=a["startup"]), policy=a["policy"], poll_s=0.05)
print(json.dumps({"complete": r.n_complete, "session": r.session_trials}))
"""


def _worker(
    storage: str, study: str, policy: str, budget: int, barrier: Path | None = None, workers: int = 1
) -> subprocess.Popen:
    args = {
        "storage": storage,
        "study": study,
        "policy": policy,
        "budget": budget,
        "batch": 10,
        "startup": 20,
        "barrier": str(barrier) if barrier else "",
        "workers": workers,
    }
    return subprocess.Popen(
        [sys.executable, "-c", WORKER, json.dumps(args)],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


@functools.cache
def _storage(url: str) -> optuna.storages.BaseStorage:
    return open_storage(url).storage


def _trials(url: str, study: str, states=None) -> list:
    return optuna.load_study(study_name=study, storage=_storage(url)).get_trials(states=states)


def _url(kind: str, tmp_path: Path, need_tool) -> str:
    if kind == "postgres":
        return need_tool("postgres", os.environ.get("DOGGER_TEST_POSTGRES_URL"),
                         "DOGGER_TEST_POSTGRES_URL is not set (start a server with .ci/postgres.sh)")
    return {"sqlite": f"sqlite:///{tmp_path}/study.db", "journal": f"journal://{tmp_path}/study.log"}[kind]


STORAGES = ["sqlite", "journal", pytest.param("postgres", marks=pytest.mark.postgres)]


# ----- settings --------------------------------------------------------------------------------


def test_sampler_sets_every_tab_ix_value():
    cfg = SamplerConfig()
    assert (cfg.n_startup_trials, cfg.n_ei_candidates, cfg.multivariate, cfg.group, cfg.constant_liar) == (
        100,
        192,
        True,
        True,
        True,
    )
    tpe = cfg.tpe(seed=3)
    assert (
        tpe._n_startup_trials,
        tpe._n_ei_candidates,
        tpe._multivariate,
        tpe._group,
        tpe._constant_liar,
    ) == (100, 192, True, True, True)
    with pytest.raises(SelectionError, match="n_ei_candidates = 0"):
        SamplerConfig(n_ei_candidates=0)
    with pytest.raises(SelectionError, match="group = True needs multivariate"):
        SamplerConfig(multivariate=False)


def test_batch_plans():
    thesis = BatchPlan.thesis()
    sizes, claimed = [], 0
    while (n := thesis.next_size(claimed, 1000, 100)) > 0:
        sizes.append(n)
        claimed += n
    assert sizes == [100] + [20] * 45  # Sec. III-D2: 100 warm-up designs, 45 iterations of 20
    assert BatchPlan.large(200).next_size(100, 1000, 100) == 200
    assert BatchPlan(batch_size=20, startup_batch=30).next_size(90, 1000, 100) == 10
    assert thesis.next_size(990, 1000, 100) == 10
    assert thesis.largest_round(1000, 100) == 100 and BatchPlan.large(300).largest_round(1000, 100) == 300
    assert thesis.largest_round(60, 100) == 60 and BatchPlan.large(300).largest_round(250, 100) == 150
    with pytest.raises(SelectionError, match="batch_size = 0"):
        BatchPlan(batch_size=0)


# ----- the loop ----------------------------------------------------------------------------------


def test_tpe_finds_the_optimum_of_the_bowl():
    """Tab. IX TPE, batches of 20, 300 trials (a third of the thesis's budget).

    Tolerance: within 2 % of the optimal CoT, the spread the thesis itself found between
    optimisation runs of one task (Tab. XVII: -0.03 % to 1.97 %), and every parameter within a
    quarter of its range of the optimum (the bowl is flattest in o, its lightest weight).
    """
    seed = 0
    result = select(make_evaluator("analytic:bowl", TASK), TASK, budget=300, storage="memory://", seed=seed)
    optimum = analytic.OPTIMA["bowl"]
    floor = analytic.analytic_cot("bowl", optimum[None], seed)[0]
    assert result.n_complete == 300
    assert result.best_value - floor <= 0.02 * floor
    distance = np.abs(result.best_design.as_vector() - optimum) / (BOX_HIGH - BOX_LOW)
    assert np.all(distance <= 0.25), distance


def test_same_seed_same_study_on_every_storage(tmp_path):
    ev = make_evaluator("analytic:coupled", TASK)
    runs = []
    for url in (
        optuna.storages.InMemoryStorage(),
        f"sqlite:///{tmp_path}/a.db",
        f"journal://{tmp_path}/a.log",
    ):
        select(ev, TASK, budget=40, storage=url, seed=5, sampler=SMALL, plan=BatchPlan(10), study_name="s")
        storage = url if isinstance(url, optuna.storages.BaseStorage) else _storage(url)
        runs.append([(t.params, t.value) for t in optuna.load_study(study_name="s", storage=storage).trials])
    assert runs[0] == runs[1] == runs[2]
    assert len({tuple(p.values()) for p, _ in runs[0]}) == 40  # no repeated design


def test_two_tasks_under_one_seed_search_apart_but_evaluate_alike():
    """Each task's TPE draws its own designs; every design is still evaluated under the study's seed."""
    task2 = load_task("task2")
    seen: dict[str, list] = {}

    def recorder(name):
        def evaluator(designs: np.ndarray, seed: int) -> list[EvalResult]:
            seen.setdefault(name, []).append((designs.copy(), seed))
            return analytic.AnalyticEvaluator("bowl", TASK)(designs, seed)
        return evaluator

    for name, task in (("task1", TASK), ("task2", task2), ("task1 again", TASK)):
        select(recorder(name), task, budget=20, storage=optuna.storages.InMemoryStorage(), seed=3,
               sampler=SMALL, plan=BatchPlan(10), study_name="s")
    first = {k: np.concatenate([d for d, _ in v]) for k, v in seen.items()}
    assert np.array_equal(first["task1"], first["task1 again"])  # reproducible per task
    assert not np.any(np.all(first["task1"] == first["task2"], axis=1))  # no trial drew the same design
    assert {s for v in seen.values() for _, s in v} == {3}
    assert loop.sampler_seed(3, "task1") != loop.sampler_seed(3, "task2") != loop.sampler_seed(4, "task2")


def test_wheel_diameter_is_sampled_raw_and_snapped():
    seen = []

    def evaluator(designs: np.ndarray, seed: int) -> list[EvalResult]:
        seen.append(designs.copy())
        return analytic.AnalyticEvaluator("bowl", TASK)(designs, seed)

    storage = optuna.storages.InMemoryStorage()
    select(
        evaluator, TASK, budget=60, storage=storage, seed=1, sampler=SMALL, plan=BatchPlan(20), study_name="w"
    )
    designs = np.concatenate(seen)
    wheel = designs[:, 3]
    assert np.all((wheel == 0.0) | ((wheel >= 5.0) & (wheel <= 50.0)))
    for t in optuna.load_study(study_name="w", storage=storage).trials:
        raw = t.params["wheel_diameter_mm"]
        assert t.user_attrs["eval"]["design"][3] == snap_wheel_diameter(raw)
        assert 0.0 <= raw <= 50.0


def test_failed_designs_get_the_penalty_and_the_study_goes_on():
    def evaluator(designs: np.ndarray, seed: int) -> list[EvalResult]:
        out = analytic.AnalyticEvaluator("bowl", TASK)(designs, seed)
        for i in range(0, len(out), 3):
            out[i] = EvalResult(math.nan, math.nan, 0.0, math.nan, nan=True)
        if len(out) > 1:
            out[1] = EvalResult(50.0, 1.0, 0.3, 0.01, fell=True, flags=("flipped",))
        return out

    storage = optuna.storages.InMemoryStorage()
    result = select(
        evaluator, TASK, budget=40, storage=storage, seed=2, sampler=SMALL, plan=BatchPlan(10), study_name="p"
    )
    trials = optuna.load_study(study_name="p", storage=storage).trials
    assert result.n_complete == 40 and all(t.state == TrialState.COMPLETE for t in trials)
    failed = [t for t in trials if t.user_attrs["failed"]]
    assert {t.user_attrs["failed"] for t in failed} == {"nan", "fell"}
    assert all(t.value == TASK.penalty for t in failed)
    assert result.n_failed_designs == len(failed) and not result.best_is_penalty
    assert result.best_value < 150.0  # the fallen design's low CoT did not win
    assert failed[1].user_attrs["eval"]["flags"] == ["flipped"]


def test_evaluator_breaking_the_contract_fails_its_trials():
    storage = optuna.storages.InMemoryStorage()
    with pytest.raises(EvaluatorError, match="returned 1 results for 20 designs"):
        select(
            lambda d, s: [EvalResult(1.0, 1.0, 1.0, 1.0)],
            TASK,
            budget=30,
            storage=storage,
            sampler=SMALL,
            study_name="c",
        )
    trials = optuna.load_study(study_name="c", storage=storage).trials
    assert trials and all(t.state == TrialState.FAIL for t in trials)


def test_argument_refusals():
    ev = make_evaluator("analytic:bowl", TASK)
    with pytest.raises(SelectionError, match="budget = 0 is out of range"):
        select(ev, TASK, budget=0, storage="memory://")
    with pytest.raises(SelectionError, match="seed = -1"):
        select(ev, TASK, budget=5, storage="memory://", seed=-1)


# ----- resume --------------------------------------------------------------------------------


def test_sqlite_study_resumes_exactly(tmp_path):
    url = f"sqlite:///{tmp_path}/resume.db"
    ev = make_evaluator("analytic:bowl", TASK)
    kwargs = dict(storage=url, seed=4, sampler=SMALL, plan=BatchPlan(10), policy="analytic:bowl")
    first = select(ev, TASK, budget=30, **kwargs)
    before = {t.number: (t.params, t.value) for t in _trials(url, first.study_name)}
    second = select(ev, TASK, budget=50, **kwargs)
    trials = _trials(url, second.study_name)
    assert second.session_trials == 20 and second.n_complete == 50
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 50
    assert {t.number: (t.params, t.value) for t in trials if t.number < 30} == before
    assert select(ev, TASK, budget=50, **kwargs).session_trials == 0  # budget already reached
    with pytest.raises(StudyMismatchError, match="task = 'task1', not 'task2'"):
        select(ev, load_task("task2"), budget=60, study_name=first.study_name, **kwargs)


def test_a_time_limited_call_stops_after_a_round_and_the_next_continues(tmp_path):
    url = f"sqlite:///{tmp_path}/limit.db"
    ev = make_evaluator("analytic:bowl", TASK)
    kwargs = dict(storage=url, seed=4, sampler=SMALL, plan=BatchPlan(10), policy="analytic:bowl")
    first = select(ev, TASK, budget=50, stop_after_s=0.0, **kwargs)
    assert first.n_complete == first.session_trials == 20  # one round (the 20 start-up trials), then the limit
    rest = select(ev, TASK, budget=50, **kwargs)
    assert rest.session_trials == 30 and rest.n_complete == 50
    whole = select(ev, TASK, budget=50, **(kwargs | {"storage": f"sqlite:///{tmp_path}/whole.db"}))
    assert [(t.params, t.value) for t in _trials(url, rest.study_name)] == [
        (t.params, t.value) for t in _trials(f"sqlite:///{tmp_path}/whole.db", whole.study_name)]


@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_killed_worker_loses_nothing_and_counts_nothing_twice(tmp_path, kind, need_tool):
    url, study, policy = _url(kind, tmp_path, need_tool), "kill", "analytic:bowl:0.4"
    proc = _worker(url, study, policy, budget=60)
    deadline = time.monotonic() + 60
    while True:
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "the worker made no progress"
        try:
            trials = _trials(url, study)
        except KeyError:  # study not created yet
            trials = []
        running = [t for t in trials if t.state == TrialState.RUNNING]
        # Kill mid-batch, once the batch is asked: a kill while the worker writes would leave
        # the journal's file lock behind, which Optuna breaks only after its 30 s grace period.
        if (
            sum(t.state == TrialState.COMPLETE for t in trials) >= 20
            and len(running) == 10
            and all(t.params for t in running)
        ):
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed = _trials(url, study)
    done = {t.number: (t.params, t.value) for t in killed if t.state == TrialState.COMPLETE}
    running = {t.number: t.params for t in killed if t.state == TrialState.RUNNING}
    assert any(running.values())

    result = select(
        make_evaluator("analytic:bowl", TASK),
        TASK,
        budget=60,
        storage=url,
        study_name=study,
        sampler=SMALL,
        plan=BatchPlan(10),
        policy=policy,
    )
    trials = _trials(url, study)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert result.n_complete == len(complete) == 60
    assert {t.number: (t.params, t.value) for t in complete if t.number in done} == done
    for number in running:  # the dead worker's trials were failed, and retried once each
        assert trials[number].state == TrialState.FAIL
        assert trials[number].user_attrs["stale"].startswith("dead_worker")
    retries = [t for t in complete if "retry_of" in t.user_attrs]
    assert sorted(t.user_attrs["retry_of"] for t in retries) == sorted(n for n, p in running.items() if p)
    assert all(t.params == running[t.user_attrs["retry_of"]] for t in retries)


@pytest.mark.parametrize("kind", STORAGES)
def test_two_workers_share_one_budget(tmp_path, kind, need_tool):
    url, study = _url(kind, tmp_path, need_tool), f"two-{uuid.uuid4().hex[:8]}"
    barrier = tmp_path / "barrier"
    barrier.mkdir()
    procs = [_worker(url, study, "analytic:coupled:0.15", 50, barrier, workers=2) for _ in range(2)]
    outs = [p.communicate(timeout=120) for p in procs]
    for p, (out, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err
        assert json.loads(out)["complete"] == 50
    trials = _trials(url, study)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    assert len(complete) == 50
    numbers = [t.number for t in trials]
    assert len(numbers) == len(set(numbers))
    assert len({tuple(t.params.values()) for t in complete}) == 50  # no design proposed twice
    assert len({t.user_attrs["worker"]["pid"] for t in complete}) == 2  # both took part
    assert sum(json.loads(o)["session"] for o, _ in outs) == 50
    assert all(t.user_attrs.get("over_budget") for t in trials if t.state == TrialState.FAIL)
    if kind == "postgres":
        optuna.delete_study(study_name=study, storage=url)


@pytest.mark.filterwarnings("ignore:Heartbeat of storage is supposed")
@pytest.mark.parametrize("kind", ["sqlite", pytest.param("postgres", marks=pytest.mark.postgres)])
def test_stale_heartbeat_of_another_machine_is_failed_and_retried(tmp_path, kind, need_tool):
    url = _url(kind, tmp_path, need_tool)
    handle = open_storage(url, heartbeat_interval=1, grace_period=1, stale_callback=workers.retry_callback(1))
    name = f"hb-{uuid.uuid4().hex[:8]}"
    study = optuna.create_study(storage=handle.storage, study_name=name)
    other = workers.WorkerIdentity("elsewhere", "boot", 1, "1")
    trial = study.ask({"x": optuna.distributions.FloatDistribution(0, 1)})
    trial.set_user_attr("worker", other.as_attr())
    handle.storage.record_heartbeat(trial._trial_id)
    me = workers.WorkerIdentity.current()
    assert workers.reclaim_stale(study, me, heartbeat=True) == []  # fresh beat, other host: alive
    time.sleep(2.5)
    workers.reclaim_stale(study, me, heartbeat=True)
    trials = study.get_trials()
    assert trials[0].state == TrialState.FAIL
    assert trials[1].state == TrialState.WAITING and trials[1].user_attrs["retry_of"] == 0
    assert trials[1].params == {} and trials[1].system_attrs["fixed_params"] == trials[0].params
    if kind == "postgres":
        optuna.delete_study(study_name=name, storage=url)


@pytest.mark.parametrize("kind", ["sqlite", "journal"])
def test_a_study_file_copied_mid_round_from_another_machine_is_continued(tmp_path, kind, caplog, need_tool):
    """A SQLite study copied here while another machine's worker had a round RUNNING (a study moved
    between a laptop and a GPU machine): those trials are failed as copied and their designs asked
    again, and the budget is met. A journal file may be shared by machines (NFS), so there another
    machine's RUNNING trial is left to its worker."""
    url, name, policy = _url(kind, tmp_path, need_tool), f"copied-{uuid.uuid4().hex[:8]}", "sha256:copied"
    select(make_evaluator("analytic:bowl", TASK), TASK, budget=20, storage=url, study_name=name,
           sampler=SMALL, plan=BatchPlan(10), policy=policy)
    handle = open_storage(url)
    study = optuna.load_study(study_name=name, storage=handle.storage)
    elsewhere = workers.WorkerIdentity("gpu-box", "other-boot", 4242, "99")
    for _ in range(3):  # the other machine's round, asked and not told when the file was copied
        trial = study.ask(fixed_distributions=study.trials[0].distributions)
        trial.set_user_attr("worker", elsewhere.as_attr())
    running = {t.number: t.params for t in study.get_trials(states=(TrialState.RUNNING,))}
    assert len(running) == 3
    me = workers.WorkerIdentity.current()
    if kind == "journal":
        assert not handle.one_machine
        assert workers.reclaim_stale(study, me, one_machine=handle.one_machine) == []
        return
    assert handle.one_machine
    with caplog.at_level("WARNING", logger="codesign.selection.workers"):
        result = select(make_evaluator("analytic:bowl", TASK), TASK, budget=30, storage=url, study_name=name,
                        sampler=SMALL, plan=BatchPlan(10), policy=policy, wait_for_others=False)
    stale_lines = [r.getMessage() for r in caplog.records if "stale" in r.getMessage()]
    assert stale_lines == [f"3 stale trials (copied_from {elsewhere.id}) failed, 3 re-enqueued: "
                           + ", ".join(str(n) for n in sorted(running))]  # one line, not one per trial
    trials = _trials(url, name)
    assert result.n_complete == 30 == sum(t.state == TrialState.COMPLETE for t in trials)
    for number in running:
        assert trials[number].state == TrialState.FAIL
        assert trials[number].user_attrs["stale"] == f"copied_from {elsewhere.id}"
    retried = {t.user_attrs["retry_of"]: t.params for t in trials
               if t.state == TrialState.COMPLETE and "retry_of" in t.user_attrs}
    assert retried == running  # the copied round's designs were evaluated here, once each


def test_over_budget_trials_are_dropped_unevaluated():
    study = optuna.create_study()
    me = workers.WorkerIdentity.current()
    first = loop._ask_batch(study, 10, me, budget=10, config=SMALL, seed=0)
    second = loop._ask_batch(study, 10, me, budget=10, config=SMALL, seed=0)  # a racing worker's ask
    assert len(first) == 10 and second == []
    failed = study.get_trials(states=(TrialState.FAIL,))
    assert len(failed) == 10 and all(t.user_attrs["over_budget"] for t in failed)


def test_worker_identity_liveness():
    me = workers.WorkerIdentity.current()
    assert me.is_alive() and me.same_machine(me)
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    while workers._proc_stat(proc.pid) and workers._proc_stat(proc.pid)[0] != "Z":
        time.sleep(0.01)
    ghost = workers.WorkerIdentity(me.host, me.boot_id, proc.pid, "")
    assert not ghost.is_alive()  # a zombie is dead
    proc.wait()
    assert not ghost.is_alive()
    assert not workers.WorkerIdentity(me.host, me.boot_id, me.pid, "1").is_alive()  # pid reused


# ----- storages and evaluators ----------------------------------------------------------------


@pytest.mark.parametrize(
    "url, match",
    [
        ("foo.db", "unknown scheme.*did you mean sqlite:///foo.db"),
        ("redis://localhost", "unknown scheme 'redis'"),
        ("journal://", "names no file"),
        ("sqlite:////proc/nope/study.db", "cannot open storage"),
        (
            "postgresql+psycopg2://user:hunter2@127.0.0.1:1/db",
            r"cannot open storage .*user:\*\*\*@127\.0\.0\.1",
        ),
        # no driver named: the shipped psycopg2 tries to connect (SQLAlchemy's own default,
        # psycopg 3, is not installed and would fail on import)
        ("postgresql://user:hunter2@127.0.0.1:1/db", r"OperationalError.*127\.0\.0\.1.*refused"),
    ],
)
def test_bad_storage_urls_are_refused(url, match):
    with pytest.raises(StorageError, match=match) as info:
        open_storage(url)
    assert "hunter2" not in str(info.value)


def test_evaluator_specs(tmp_path):
    ev = make_evaluator("analytic:hazard:0.01", TASK)
    assert ev.delay_s == 0.01
    r = ev(np.array([[1.25, 0.75, 1.0, 20.0, 5.0], [1.0, 1.0, 1.0, 48.0, 9.5]]), 0)
    assert r[0].fell and not r[0].nan and r[1].nan
    for spec, match in [
        ("analytic:nope", "unknown analytic objective"),
        ("analytic:bowl:x", "not a number"),
        ("grpc:foo", "unknown policy scheme"),
        (str(tmp_path / "none"), "does not exist"),
        (str(tmp_path), "no MJX evaluator is installed"),
    ]:
        with pytest.raises(EvaluatorError, match=match):
            make_evaluator(spec, TASK)
    register_evaluator(evaluators.DIRECTORY_SCHEME, lambda path, task: ("built", path))
    try:
        assert make_evaluator(str(tmp_path), TASK) == ("built", str(tmp_path))
    finally:
        evaluators._FACTORIES.pop(evaluators.DIRECTORY_SCHEME)


# ----- CLI -----------------------------------------------------------------------------------


def _cli() -> typer.Typer:
    from codesign.cli import select_cmds

    app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)

    @app.callback()
    def main() -> None:
        """dogger"""

    select_cmds.register(app)
    return app


@pytest.mark.parametrize(
    "args, match",
    [
        (["--trials", "0"], "--trials = 0 is out of range"),
        (["--batch", "-3"], "--batch = -3 is out of range"),
        (["--seed", "-1"], "--seed = -1 is out of range"),
        (["--task", "task9"], "unknown task 'task9'"),
        (["--policy", "analytic:nope"], "unknown analytic objective 'nope'"),
        (["--storage", "mysql+nodriver://x/y"], "cannot open storage"),
        (["--storage", "study.db"], "unknown scheme"),
    ],
)
def test_cli_refusals(tmp_path, args, match):
    options = {"--policy": "analytic:bowl", "--task": "task1", "--storage": f"sqlite:///{tmp_path}/c.db"}
    options.update(zip(args[::2], args[1::2], strict=True))
    result = CliRunner().invoke(_cli(), ["select"] + [x for pair in options.items() for x in pair])
    assert result.exit_code == 2, result.output
    assert match in " ".join(result.output.split())
    assert not (tmp_path / "c.db").exists()  # refused before any work


def test_cli_runs_and_resumes(tmp_path):
    url = f"sqlite:///{tmp_path}/cli.db"
    argv = [
        "select",
        "--policy",
        "analytic:bowl",
        "--task",
        "task1",
        "--trials",
        "30",
        "--batch",
        "10",
        "--startup-trials",
        "10",
        "--storage",
        url,
        "--seed",
        "2",
        "-q",
    ]
    first = CliRunner().invoke(_cli(), argv)
    assert first.exit_code == 0, first.output
    assert "30 complete trials" in first.output and f"optuna-dashboard {url}" in first.output
    again = CliRunner().invoke(_cli(), argv[:6] + ["40"] + argv[7:])
    assert again.exit_code == 0 and "40 complete trials (10 in this run" in " ".join(again.output.split())


# ----- reports -------------------------------------------------------------------------------

# Thesis Tab. XIV (task 1, simulation) and Tab. XVI (task 2): Δs [m], E [Wh], CoT [J/m].
TAB_XIV = {
    "d1n": (32.75, 1.06, 116.68),
    "d2n": (32.28, 0.97, 107.76),
    "d1star": (33.57, 0.96, 102.68),
    "d2star": (29.66, 0.89, 108.56),
}
TAB_XVI = {
    "d1n": (23.47, 1.27, 194.57),
    "d2n": (23.92, 1.14, 171.24),
    "d1star": (23.72, 1.09, 166.18),
    "d2star": (27.08, 0.97, 128.73),
}


def _results(table: dict) -> dict:
    return {
        name: EvalResult(cot=cot, cot_mech=cot - 16.2 * 120 / ds, distance=ds, energy_wh=e)
        for name, (ds, e, cot) in table.items()
    }


def test_comparison_table_reproduces_the_thesis_changes():
    from codesign.selection.reports import comparison_table

    t1 = comparison_table(_results(TAB_XIV), title="Task 1, simulation")
    changes = {k: round(v, 1) for k, v in t1.changes().items()}
    assert changes == {"d1n": 0.0, "d2n": -7.6, "d1star": -12.0, "d2star": -7.0}  # Sec. IV-A, IV-C
    t2 = comparison_table(_results(TAB_XVI))
    assert round(t2.changes()["d2star"], 1) == -33.8 and round(t2.changes()["d1star"], 1) == -14.6
    row = t1.rows[2]
    assert row["design"] == "d1star" and row["distance_m"] == 33.57 and row["energy_wh"] == 0.96
    md = t1.to_markdown()
    assert md.splitlines()[0] == "| Metric | d1n | d2n | d1star | d2star |"
    assert "| CoT vs d1n [%] | +0.0 | -7.6 | -12.0 | -7.0 |" in md
    csv_lines = t1.to_csv().splitlines()
    assert csv_lines[0].startswith("design,distance_m,energy_wh,energy_mech_wh,cot,cot_mech,cot_change_pct")
    assert csv_lines[3].startswith("d1star,33.57,0.96,,102.68,")
    import io

    from rich.console import Console

    out = io.StringIO()
    Console(file=out, width=120).print(t1.to_rich())
    assert "Task 1, simulation" in out.getvalue() and "Δs [m]" in out.getvalue() and "-12.0" in out.getvalue()


def test_comparison_table_refusals():
    from codesign.selection import ReportError
    from codesign.selection.reports import comparison_table

    with pytest.raises(ReportError, match="baseline 'd1n' is not among the designs: d2n"):
        comparison_table({"d2n": _results(TAB_XIV)["d2n"]})
    with pytest.raises(ReportError, match="at least one"):
        comparison_table({})


def test_consistency_table_reproduces_tab_xvii():
    from codesign.selection.reports import ConsistencyEntry, consistency_table
    from geometry.design import Design

    rows = [
        ("d1star", (0.86, 1.02, 1.28, 33, 6), 107.64, None),
        ("d*_1", (0.79, 1.02, 1.30, 40, 2), 109.02, 1),
        ("d*_2", (0.90, 1.07, 1.29, 41, 4), 107.61, 2),
        ("d*_3", (0.90, 0.97, 1.30, 33, 7), 109.76, 3),
    ]
    entries = [ConsistencyEntry(label, Design(*d), cot, seed) for label, d, cot, seed in rows]
    table = consistency_table(entries, "d1star", title="Task 1")
    changes = [round(r["change_pct"], 2) for r in table.rows]
    assert changes == [0.0, 1.28, -0.03, 1.97]  # Sec. IV-D1: between -0.03 % and 1.97 %
    md = table.to_markdown()
    assert "| d*_2 | 2 | 0.90 | 1.07 | 1.29 | 41 | 4 | 107.61 | -0.03 |" in md
    assert table.to_csv().splitlines()[1].startswith("d1star,,0.86,1.02,1.28,33.0,6.0,107.64,0.0")


def test_charts_are_pngs_with_the_fig9_colours(tmp_path):
    from matplotlib.image import imread

    from codesign.selection.charts import DESIGN_COLOURS, bar_chart_png, radar_chart_png
    from codesign.selection.reports import comparison_table
    from geometry.design import Design

    series = {
        "Task 1 sim": comparison_table(_results(TAB_XIV)),
        "Task 2 sim": comparison_table(_results(TAB_XVI)),
    }
    bars = bar_chart_png(series, tmp_path / "bars.png")
    radar = radar_chart_png(
        {n: Design.named(n) for n in ("d1n", "d2n", "d1star", "d2star")}, tmp_path / "r.png"
    )
    for path in (bars, radar):
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        pixels = (imread(path)[..., :3] * 255).round().reshape(-1, 3)
        for name in ("d2n", "d1star", "d2star"):  # purple d1n draws no bar: its change is 0
            rgb = np.array([int(DESIGN_COLOURS[name][i : i + 2], 16) for i in (1, 3, 5)])
            assert np.any(np.all(np.abs(pixels - rgb) <= 2, axis=1)), (path.name, name)


def test_the_mjx_evaluator_pads_a_smaller_round_to_the_size_it_compiled():
    """The thesis scheme's rounds of 20 after 100 start-up designs run in the start-up's compiled
    episode on a GPU: padded rows change nothing for the real ones (float32 rounding) and no
    second compile happens."""
    pytest.importorskip("jax")
    import dataclasses

    from codesign.selection.mjx_evaluator import MjxEvaluator
    from codesign.study.spec import packaged_policy_dir

    task = dataclasses.replace(load_task("task1"), episode_steps=25)
    evaluator = MjxEvaluator(packaged_policy_dir(), task, pad=True)
    rng = np.random.default_rng(3)
    designs = np.array([Design.from_box(rng.uniform(BOX_LOW, BOX_HIGH)).as_vector() for _ in range(4)])
    evaluator.reserve(4)
    full = evaluator(designs, seed=0)
    part = evaluator(designs[:2], seed=0)
    assert evaluator.compiled_sizes == [4] and len(part) == 2
    for a, b in zip(full[:2], part):
        assert a.distance > 0.01 and math.isclose(a.cot, b.cot, rel_tol=1e-4) and a.fell == b.fell


def test_an_evaluation_without_the_task_s_disturbances_runs_the_selection_s_compiled_episode():
    """Pushes and noise sizes are data of the episode (codesign.env.quadruped.disturbances): `dogger
    evaluate`'s unpushed episode of a task is the selection's program, no second compile (after the test
    above, none at all: the same task, batch and policy), and the sizes do reach the physics."""
    pytest.importorskip("jax")
    import dataclasses

    from jax import monitoring

    from codesign.selection.mjx_evaluator import MjxEvaluator
    from codesign.study.spec import packaged_policy_dir

    task = dataclasses.replace(load_task("task1"), episode_steps=25)
    rng = np.random.default_rng(3)
    designs = np.array([Design.from_box(rng.uniform(BOX_LOW, BOX_HIGH)).as_vector() for _ in range(4)])
    pushed = MjxEvaluator(packaged_policy_dir(), task)
    with_them = pushed(designs, seed=0)
    compiles: list[float] = []
    monitoring.register_event_duration_secs_listener(
        lambda event, seconds, **_: compiles.append(seconds) if event.endswith("backend_compile_duration") else None)
    calm = MjxEvaluator(packaged_policy_dir(), task, disturbances=False)
    without = calm(designs, seed=0)
    assert calm._env is pushed._env and sum(compiles) < 1.0, compiles  # small host-side programs only
    assert pushed.config.kick_velocity == pytest.approx(0.12) and calm.config.kick_velocity == 0.0
    rows = [(a.cot, a.distance) for a in with_them], [(b.cot, b.distance) for b in without]
    assert all(np.isfinite(x).all() for x in rows)
    assert all(a != b for a, b in zip(*rows))  # every design's episode changed by the pushes and noise


def _short_feet_fall(designs: np.ndarray, seed: int) -> list[EvalResult]:
    out = analytic.AnalyticEvaluator("bowl", TASK)(designs, seed)
    for i, d in enumerate(designs):
        if d[2] < 1.0:  # λ3 below 1.0: the design fell
            out[i] = EvalResult(40.0, 1.0, 0.3, 0.01, fell=True)
    return out


def test_dashboard_metric_name_flat_attrs_and_falls_infeasible():
    storage = optuna.storages.InMemoryStorage()
    select(_short_feet_fall, TASK, budget=20, storage=storage, seed=3, sampler=SMALL, plan=BatchPlan(10),
           study_name="d")
    study = optuna.load_study(study_name="d", storage=storage)
    assert study.metric_names == ["CoT [J/m]"]
    fell = [t for t in study.trials if t.user_attrs["fell"]]
    walked = [t for t in study.trials if not t.user_attrs["fell"]]
    assert fell and walked
    for t in walked:
        assert t.constraints == {"0": 0.0}
        assert t.user_attrs["cot"] == pytest.approx(t.value)
        ev = t.user_attrs["eval"]
        assert (t.user_attrs["cot_mech"], t.user_attrs["distance"], t.user_attrs["energy"]) == (
            ev["cot_mech"], ev["distance"], ev["energy_wh"])
        assert t.user_attrs["distance"] > 0
    for t in fell:
        assert t.constraints == {"0": 1.0} and t.value == TASK.penalty
        assert t.user_attrs["cot"] is None and t.user_attrs["cot_mech"] is None  # off the history's `cot` axis
        assert t.user_attrs["eval"]["cot"] == 40.0 and t.user_attrs["distance"] == 0.3  # what the design did


def test_marking_falls_infeasible_leaves_the_designs_tpe_asks_unchanged(monkeypatch):
    """Optuna 5's TPE reads trial constraints without a constraints_func: measured here, the designs
    asked with falls marked infeasible are those asked without (falls keep the penalty value)."""

    def asked(attr: str) -> list[tuple[float, ...]]:
        monkeypatch.setattr(loop, "CONSTRAINTS_ATTR", attr)
        storage = optuna.storages.InMemoryStorage()
        select(_short_feet_fall, TASK, budget=40, storage=storage, seed=3, sampler=SMALL,
               plan=BatchPlan(10), study_name="c")
        trials = optuna.load_study(study_name="c", storage=storage).trials
        assert attr == "" or 8 <= sum(t.constraints["0"] > 0 for t in trials) <= 32, sum(t.constraints["0"] > 0 for t in trials)
        return [tuple(t.params.values()) for t in trials]

    marked, plain = asked("constraints"), asked("")
    assert len(marked) == 40 and marked == plain
