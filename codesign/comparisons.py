"""The thesis's comparisons on MJX: designs side by side (Tab. XIV, Fig. 9) and consistency over seeds
(Tab. XVII, Fig. 10). Every design of one comparison runs in one batch, with common random numbers.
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

    names = optuna.get_all_study_names(storage)
    if len(names) != 1:
        raise ValueError(f"{storage} holds {len(names)} studies; give one with exactly one study")
    study = optuna.load_study(study_name=names[0], storage=storage)
    return f"best (trial {study.best_trial.number})", design_of(study.best_trial.params)


def evaluate_designs(policy: Path, task: Task, designs: dict[str, Design], *, seed: int = 0):
    """Results per design label (an `EvalResult` each)."""
    from codesign.selection.mjx_evaluator import MjxEvaluator

    evaluator = MjxEvaluator(policy, task)
    vectors = np.array([d.as_vector() for d in designs.values()])
    results = evaluator(vectors, seed)
    return dict(zip(designs, results))


def compare(policy: Path, task: Task, designs: dict[str, Design], *, seed: int = 0, baseline: str = "d1n"):
    results = evaluate_designs(policy, task, designs, seed=seed)
    return comparison_table(results, baseline, title=f"{task.name}: seed {seed}"), results


def consistency(policy: Path, task: Task, *, seeds: int, budget: int, batch: int, startup_trials: int,
                out: Path, reference: Design | None = None):
    """Tab. XVII: one selection study per seed (`out/seed_<k>.db`), then every run's best design
    re-evaluated together under seed 0, against `reference` (default: seed 0's best)."""
    from codesign.selection import BatchPlan, SamplerConfig, select
    from codesign.selection.mjx_evaluator import MjxEvaluator
    from codesign.selection.reports import ConsistencyEntry, consistency_table

    if seeds < 1 or budget < 1 or batch < 1 or not 1 <= startup_trials <= budget:
        raise ValueError("consistency needs seeds ≥ 1, trials ≥ 1, batch ≥ 1 and 1 ≤ startup trials ≤ trials")
    evaluator = MjxEvaluator(policy, task)
    out.mkdir(parents=True, exist_ok=True)
    best: dict[str, tuple[int, Design]] = {}
    for k in range(seeds):
        result = select(evaluator, task, budget=budget, storage=f"sqlite:///{out / f'seed_{k}.db'}", seed=k,
                        plan=BatchPlan(batch_size=batch, startup_batch=min(batch, startup_trials)),
                        sampler=SamplerConfig(n_startup_trials=startup_trials), policy=str(policy))
        best[f"seed {k}"] = (k, result.best_design)
    ref_label = "reference" if reference is not None else "seed 0"
    designs = ({ref_label: reference} if reference is not None else {}) | {k: d for k, (_, d) in best.items()}
    results = evaluate_designs(policy, task, designs, seed=0)
    entries = [ConsistencyEntry(label, designs[label], results[label].cot,
                                best[label][0] if label in best else None) for label in designs]
    return consistency_table(entries, ref_label, title=f"{task.name}: {seeds} seeds")


def specialise(universal: Path, designs: dict[str, Design], *, preset: str, out: Path, seed: int = 0,
               steps: int | None = None, episode_steps: int = 1000) -> list[dict]:
    """Tab. XVIII: a specialised policy π_s per design (same hyper-parameters, `[env] fixed_design`)
    against the universal π_u, each scored by its episode reward on that design (no DR, the same
    commands and noise for both)."""
    import tomli_w

    from codesign import training
    from codesign.evaluation import checkpoint_file, eval_env
    from codesign.ppo.export import load_policy
    from codesign.rollout import run_episode

    out.mkdir(parents=True, exist_ok=True)
    env = eval_env(list(designs.values()))
    rng = np.random.default_rng(seed)
    commands = np.repeat(rng.uniform([-0.6, -0.8, -1.0], [0.6, 0.6, 1.0], size=(episode_steps // 250 + 1, 3)),
                         250, axis=0)[:episode_steps]
    scores = {"universal": _episode_reward(run_episode(env, load_policy(checkpoint_file(universal)), commands,
                                                       seed=seed))}
    rows = []
    for i, (label, design) in enumerate(designs.items()):
        run_dir = out / label.replace(" ", "_").replace("*", "star")
        cfg = run_dir.with_suffix(".toml")
        cfg.write_text(tomli_w.dumps({"env": {"fixed_design": design.as_vector().tolist()}}))
        overrides = {"num_timesteps": steps} if steps else None
        resume = (run_dir / "config.toml").exists()
        training.run(preset, run_dir, config_file=cfg, resume=resume, overrides=overrides)
        special = _episode_reward(run_episode(env, load_policy(checkpoint_file(run_dir)), commands, seed=seed))
        u, s = float(scores["universal"][i]), float(special[i])
        rows.append({"design": label, "universal_reward": u, "specialised_reward": s,
                     "change_pct": 100.0 * (u - s) / abs(s) if s else float("nan")})
    return rows


def _episode_reward(ep) -> np.ndarray:
    """Episode reward per design: the weighted terms summed (as the env's reward, before clipping)."""
    return sum(ep.reward_terms.values())
