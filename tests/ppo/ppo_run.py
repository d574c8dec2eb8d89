"""Subprocess runner for the PPO tests: train (or resume) a toy env in a fresh process.

Usage: ``python ppo_run.py SPEC.json`` with SPEC = {"out_dir": str, "config": {tiny_config overrides},
"resume": bool, "dump": str | null}. Writes DUMP (npz of the parameter leaves and normaliser) and
DUMP.json (history, env steps passed to progress_fn, iterations). Logs warnings to stderr.
"""

from __future__ import annotations

import json
import logging
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))

import jax  # noqa: E402

from codesign.ppo import train  # noqa: E402
from conftest import tiny_config  # noqa: E402
from ppo_toy_envs import Fast  # noqa: E402


def main() -> None:
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    with open(sys.argv[1]) as handle:
        spec = json.load(handle)
    steps: list[int] = []
    result = train(Fast(), tiny_config(**spec["config"]), out_dir=spec["out_dir"], resume=spec["resume"],
                   progress_fn=lambda env_steps, metrics: steps.append(env_steps))
    if spec.get("dump"):
        leaves = jax.tree_util.tree_leaves(result.params)
        np.savez(spec["dump"], *[np.asarray(x) for x in leaves], normalizer_mean=np.asarray(result.normalizer.mean),
                 normalizer_var=np.asarray(result.normalizer.var))
        with open(spec["dump"] + ".json", "w") as handle:
            json.dump({"history": list(result.history), "progress_steps": steps,
                       "iterations": result.iterations}, handle)


if __name__ == "__main__":
    main()
