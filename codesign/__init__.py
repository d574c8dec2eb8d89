"""Stage 4: MJX environment, universal PPO policy, TPE design selection, studies and the CLI.

Kept import-light: the CLI runs on a robot that has neither JAX nor a CAD kernel.
"""
