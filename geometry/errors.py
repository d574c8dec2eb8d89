"""Error types of the geometry stage.

Every refusal names what was wrong and what would be accepted, so a CLI can print it as is.
"""

from __future__ import annotations


class GeometryError(ValueError):
    """Base class for refusals raised by `geometry`."""


class DesignError(GeometryError):
    """A design vector, name or file that is not in the design box."""

    def __init__(self, message: str, *, field: str | None = None):
        super().__init__(message)
        self.field = field


class DesignSpaceError(GeometryError):
    """A design-space file that is malformed or inconsistent, or a design of another space.

    The message is one line naming the file, the parameter (or constraint) and the rule broken."""

    def __init__(self, message: str, *, file: str | None = None, parameter: str | None = None):
        super().__init__(message)
        self.file = file
        self.parameter = parameter


class SpecError(GeometryError):
    """The robot spec data file is missing a key, has a wrong type or an implausible value."""


class SolidError(GeometryError):
    """A solid that is not watertight, not manifold or has degenerate mass properties."""
