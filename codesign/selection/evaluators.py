"""From a `--policy` spec to a `BatchEvaluator`: a small registry the MJX evaluator plugs into.

A spec is `SCHEME:REST` (e.g. `analytic:bowl`) or a policy directory. The built-in scheme is
`analytic` (test/demo objectives, `codesign.selection.analytic`). The MJX evaluator registers
itself under `DIRECTORY_SCHEME` and receives the directory:

    register_evaluator(DIRECTORY_SCHEME, lambda path, task: MjxEvaluator(path, task))
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from codesign.selection.analytic import make_analytic_evaluator
from codesign.selection.errors import EvaluatorError
from codesign.selection.evaluator import BatchEvaluator
from codesign.task import Task

EvaluatorFactory = Callable[[str, Task], BatchEvaluator]
DIRECTORY_SCHEME = "dir"
_FACTORIES: dict[str, EvaluatorFactory] = {"analytic": make_analytic_evaluator}


def register_evaluator(scheme: str, factory: EvaluatorFactory) -> None:
    """Make `--policy SCHEME:REST` (or a directory, for DIRECTORY_SCHEME) build `factory(REST, task)`."""
    if not scheme.isidentifier():
        raise EvaluatorError(f"evaluator scheme {scheme!r} must be an identifier")
    _FACTORIES[scheme] = factory


def known_schemes() -> tuple[str, ...]:
    return tuple(sorted(_FACTORIES))


def make_evaluator(spec: str, task: Task) -> BatchEvaluator:
    """The evaluator a `--policy` spec names, built for `task`.

    Raises:
      EvaluatorError: unknown scheme or objective, a directory that does not exist, or a directory
        when no directory evaluator is installed.
    """
    spec = spec.strip()
    scheme, sep, rest = spec.partition(":")
    if sep and scheme in _FACTORIES and scheme != DIRECTORY_SCHEME:
        return _FACTORIES[scheme](rest, task)
    path = Path(spec)
    if sep and not path.exists():
        raise EvaluatorError(
            f"unknown policy scheme {scheme!r} in {spec!r}; known: "
            f"{', '.join(s + ':' for s in known_schemes() if s != DIRECTORY_SCHEME)} or a policy directory"
        )
    if not path.is_dir():
        raise EvaluatorError(
            f"policy directory {spec!r} does not exist; or use analytic:NAME for a test objective"
        )
    if DIRECTORY_SCHEME not in _FACTORIES:
        raise EvaluatorError(
            f"{spec!r} is a policy directory, but no MJX evaluator is installed in this build; "
            "use --policy analytic:NAME (a test objective) for now"
        )
    return _FACTORIES[DIRECTORY_SCHEME](str(path), task)
