"""Refusals of the design-selection package; all are ValueErrors, so the CLI prints one line."""

from __future__ import annotations


class SelectionError(ValueError):
    """Bad input to a design-selection run (budget, batch plan, study settings)."""


class StorageError(SelectionError):
    """An Optuna storage URL that cannot be parsed or opened."""


class StudyMismatchError(SelectionError):
    """An existing study was started with another task, policy or seed than the one given."""


class EvaluatorError(SelectionError):
    """An unknown evaluator (policy) spec, or an evaluator that broke its contract."""


class ReportError(ValueError):
    """Inputs a comparison report cannot be built from."""
