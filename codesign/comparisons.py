"""The thesis's comparisons on MJX: designs side by side (Tab. XIV, Fig. 9) and universal against
specialised policies (Tab. XVIII). Consistency over seeds (Tab. XVII) is `codesign.study.consistency`.
Every design of one comparison runs in one batch, with common random numbers.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from codesign.selection.reports import comparison_table
from codesign.task import Task
from geometry.design import Design


def best_design(storage: str) -> tuple[str, Design]:
    """The best COMPLETE trial of the (single) study in `storage`, as a Design."""
    import optuna

    from codesign.selection.space import design_of
    from geometry.space import space_from_record

    names = optuna.get_all_study_names(storage)
    if len(names) != 1:
        raise ValueError(f"{storage} holds {len(names)} studies; give one with exactly one study")
    study = optuna.load_study(study_name=names[0], storage=storage)
    space = space_from_record(study.user_attrs.get("design_space"))  # the thesis's for older studies
    return f"best (trial {study.best_trial.number})", design_of(study.best_trial.params, space)


def evaluate_designs(policy: Path, task: Task, designs: dict[str, Design], *, seed: int = 0):
    """Results per design label (an `EvalResult` each), run as `dogger evaluate` runs a task: with its
    disturbances only if the task's `[disturbances] in_evaluation` says so (as `robot sim` runs it)."""
    from codesign.selection.mjx_evaluator import MjxEvaluator

    evaluator = MjxEvaluator(policy, task, disturbances=task.disturbances.in_evaluation)
    spaces = {d.space for d in designs.values()}
    if len(spaces) != 1:
        raise ValueError(f"designs of {len(spaces)} design spaces: evaluate designs of the policy's space")
    vectors = spaces.pop().evaluated_vectors(np.array([d.space_vector() for d in designs.values()]))
    results = evaluator(vectors, seed)
    return dict(zip(designs, results))


def compare(policy: Path, task: Task, designs: dict[str, Design], *, seed: int = 0, baseline: str = "d1n"):
    results = evaluate_designs(policy, task, designs, seed=seed)
    return comparison_table(results, baseline, title=f"{task.name}: seed {seed}"), results


def specialised_env(universal: Path, design: Design) -> dict:
    """The [env] table of a specialised policy π_s of `design`: `fixed_design` = the design's vector over
    the universal policy's design space (all `env.design_bank_size` rows of the bank are that design),
    and that space (name and sha256) where it is not the thesis's. A design of another space than the
    universal policy's is refused (one line naming both)."""
    from codesign.bundle import check_policy_designs, training_env

    space = check_policy_designs(universal, [design])
    table: dict = {"fixed_design": design.space_vector().tolist()}
    if not space.is_default:
        env = training_env(universal)
        table = {"design_space": env.design_space, "design_space_sha256": space.sha256} | table
    return {"env": table}


def specialise(universal: Path, designs: dict[str, Design], *, preset: str, out: Path, task: Task, seed: int = 0,
               steps: int | None = None, stop_after_s: float | None = None, say=print,
               tables: dict[str, dict] | None = None) -> tuple[list[dict], bool]:
    """Tab. XVIII: a specialised policy π_s per design (same hyper-parameters, `[env] fixed_design`)
    against the universal π_u, each scored on that design by its episode reward and CoT on `task` (no
    DR, the same commands and noise for both; `score_specialised`).

    Training resumes where `out/<design>/` stopped; a finished run is marked `out/<design>.done` and not
    touched again. With `stop_after_s` the call stops after the training iteration that passes it (the first
    unfinished design trains at least one, however short the limit) and returns ([], False): the same
    call continues. Returns (rows, True) once every design is trained.
    `tables` ({"ppo": ..., "env": ...}: a study's training tables) are the universal policy's overrides of
    the preset, given to every π_s too (its [env] fixed design on top)."""
    import time

    import tomli_w

    from codesign import training

    base = tables or {}
    tables = {}
    for label, d in designs.items():  # refusals first
        fixed = specialised_env(universal, d)
        tables[label] = {k: v for k, v in base.items() if v and k != "env"} | {"env": base.get("env", {}) | fixed["env"]}
    out.mkdir(parents=True, exist_ok=True)
    deadline = None if stop_after_s is None else time.monotonic() + stop_after_s
    runs = {}
    trained = False  # a call trains at least one iteration, however short its time limit: it always gets on
    for label, design in designs.items():
        run_dir = out / label.replace(" ", "_").replace("*", "star")
        runs[label] = run_dir
        done = run_dir.with_suffix(".done")
        if done.exists():
            continue
        left = None if deadline is None else max(deadline - time.monotonic(), 0.0)
        if trained and left == 0.0:
            return [], False
        trained = True
        cfg = run_dir.with_suffix(".toml")
        cfg.write_text(tomli_w.dumps(tables[label]))
        overrides = {"num_timesteps": steps} if steps else None
        resume = (run_dir / "config.toml").exists()
        say(f"specialise {label}: {'resuming' if resume else 'training'} π_s ({preset} preset)")
        result = training.run(preset, run_dir, config_file=cfg, resume=resume, overrides=overrides,
                              stop_after_s=left)
        if not result.complete:
            return [], False
        done.write_text(f"{result.env_steps}\n")
    return score_specialised(universal, runs, designs, task=task, seed=seed), True


def score_specialised(universal: Path, runs: dict[str, Path], designs: dict[str, Design], *, task: Task,
                      seed: int = 0) -> list[dict]:
    """π_u against each design's π_s (`runs[label]`) on each design, both on the same episode of `task`
    (common random numbers, one compiled episode per policy): its reward (the weighted reward terms
    summed, Tab. XVIII's score) and its CoT."""
    from codesign.selection.mjx_evaluator import MjxEvaluator

    def score(policy: Path, rows: np.ndarray):
        evaluator = MjxEvaluator(policy, task, pad=False)
        results = evaluator(rows, seed)
        return _episode_reward(evaluator.last_episode), results

    spaces = {d.space for d in designs.values()}
    if len(spaces) != 1:
        raise ValueError(f"designs of {len(spaces)} design spaces: score designs of the policy's space")
    # the rows as the evaluators take them (the thesis's: the vectors as they are)
    vectors = spaces.pop().evaluated_vectors(np.array([d.space_vector() for d in designs.values()]))
    universal_reward, universal_cot = score(universal, vectors)
    rows = []
    for i, (label, design) in enumerate(designs.items()):
        special_reward, special_cot = score(runs[label], vectors[i:i + 1])
        u, s = float(universal_reward[i]), float(special_reward[0])
        cu, cs = universal_cot[i], special_cot[0]
        rows.append({"design": label, "vector": design.space_vector().tolist(), "universal_reward": u,
                     "specialised_reward": s, "change_pct": 100.0 * (u - s) / abs(s) if s else float("nan"),
                     "task": task.name, "universal_cot": float(cu.cot), "specialised_cot": float(cs.cot),
                     "universal_fell": bool(cu.fell), "specialised_fell": bool(cs.fell),
                     "cot_change_pct": 100.0 * (cu.cot - cs.cot) / cs.cot if np.isfinite(cs.cot) else float("nan")})
    return rows


def _episode_reward(ep) -> np.ndarray:
    """Episode reward per design: the weighted terms summed (as the env's reward, before clipping)."""
    return sum(ep.reward_terms.values())
