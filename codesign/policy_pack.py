"""Ship a trained run as the package's universal policy (`codesign/policies/universal/`).

The packaged folder is itself a run folder (`config.toml` + `checkpoints/<one checkpoint>`), so
everything that takes `--policy RUN_DIR` takes it, and a study with `policy = "packaged"` uses it.
Beside them: `README.md` (source, sha256, env steps, wall time, the command that reproduces it, the
walk check if given) and `walk.json`. Written to a temporary folder, then renamed.

Run: python -m codesign.policy_pack RUN_DIR [--walk walk.json] [--dest codesign/policies/universal]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
from pathlib import Path

from codesign.evaluation import checkpoint_file
from printable.staging import staged_dir

DEST = Path(__file__).parent / "policies" / "universal"
MAX_BYTES = 5 * 2**20


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _readme(ckpt, ckpt_path: Path, walk: dict | None, note: str | None) -> str:
    hist = ckpt.history
    walls = [h["perf/wall_s"] for h in hist if "perf/wall_s" in h]
    sessions = sum(1 for a, b in zip(walls, walls[1:]) if b < a) + 1  # a resumed session restarts the clock
    wall = sum(a for a, b in zip(walls, walls[1:]) if b < a) + (walls[-1] if walls else 0.0)
    steady = sorted(h["perf/steps_per_s"] for h in hist[len(hist) // 2:] if "perf/steps_per_s" in h)
    planned = int(ckpt.ppo_config.get("num_timesteps", 0))
    done = int(ckpt.meta["env_steps"])
    # a run stopped early (--time-limit) is reproduced by asking for exactly its steps: the learning
    # rate is constant, so the first k iterations do not depend on the planned total
    steps_flag = f" --steps {done}" if done < planned else ""
    lines = [
        "# Universal policy π_u (packaged)",
        "",
        "Trained with `dogger train --preset paper` (thesis Tab. VI: 8192 envs, unroll 20, 32 minibatches,",
        "4 updates, γ 0.97, lr 3e-4, entropy 1e-2, 4 × 128 SiLU) on one GPU. `config.toml` is the run's",
        "merged config; to reproduce:",
        "",
        "```",
        f"dogger train --preset paper --config codesign/policies/universal/config.toml{steps_flag} --out runs/paper",
        "```",
        "",
        f"- checkpoint: `checkpoints/{ckpt_path.name}`, sha256 `{_sha256(ckpt_path)}`",
        f"- env steps: {done:,} ({int(ckpt.meta['iteration'])} iterations)"
        + (f" of the {planned:,} planned: the run was stopped by its time limit" if done < planned else ""),
        f"- training wall time: {wall:.0f} s in {sessions} session(s), compilation included; median steady rate "
        f"{steady[len(steady) // 2]:,.0f} env steps/s" if steady else "- no timing in the history",
        f"- last training return: {hist[-1].get('episode/return', float('nan')):.3g}" if hist else "",
    ]
    if note:
        lines += ["", note]
    if walk:
        lines += ["", f"Walk check (`bench/walk_check.py`, 0.5 m/s for 20 s, no DR): {walk['passed']}/{walk['total']} "
                  "designs track within 0.1 m/s without falling.", "",
                  "| design | vx mean | abs(vx − 0.5) | fell | CoT J/m |", "|---|---|---|---|---|"]
        lines += [f"| {r['label']} | {r['vx_mean']:.3f} | {r['tracking_error']:.3f} | {'yes' if r['fell'] else 'no'} "
                  f"| {r['cot']:.1f} |" for r in walk["rows"]]
    return "\n".join(line for line in lines if line is not None) + "\n"


def pack(run: Path, dest: Path = DEST, walk_json: Path | None = None, note: str | None = None) -> Path:
    """Copy `run`'s newest checkpoint and config into `dest` (replaced atomically)."""
    from codesign.ppo.checkpoint import load_checkpoint

    run, dest = Path(run), Path(dest)
    ckpt_path = checkpoint_file(run)
    config = run / "config.toml" if (run / "config.toml").exists() else ckpt_path.parent.parent / "config.toml"
    if not config.exists():
        raise FileNotFoundError(f"{run}: no config.toml beside the checkpoints; pack a run folder of `dogger train`")
    if ckpt_path.stat().st_size > MAX_BYTES:
        raise ValueError(f"{ckpt_path} is {ckpt_path.stat().st_size / 2**20:.1f} MB; the package takes at most 5 MB "
                         "(train with checkpoint_env_state = false)")
    ckpt = load_checkpoint(ckpt_path)
    walk = json.loads(Path(walk_json).read_text()) if walk_json else None
    with staged_dir(dest) as tmp:
        (tmp / "checkpoints").mkdir()
        shutil.copy2(ckpt_path, tmp / "checkpoints" / ckpt_path.name)
        shutil.copy2(config, tmp / "config.toml")
        if walk_json:
            shutil.copy2(walk_json, tmp / "walk.json")
        (tmp / "README.md").write_text(_readme(ckpt, ckpt_path, walk, note))
    return dest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--walk", type=Path)
    parser.add_argument("--dest", type=Path, default=DEST)
    parser.add_argument("--note", help="a paragraph for the README (the machine, how it was run)")
    args = parser.parse_args()
    print(pack(Path(args.run), args.dest, args.walk, args.note))


if __name__ == "__main__":
    main()
