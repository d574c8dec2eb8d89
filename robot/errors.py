"""Error types of the robot runtime.

Refusals of bad input (a malformed bundle, a bad command) derive from ValueError so the CLI turns
them into one-line messages; faults seen at run time (a motor that reports a fault or stops answering,
a CAN bus error, a lost IMU) derive from `RobotError` and make the safety layer damp the motors.
"""

from __future__ import annotations


class RobotError(Exception):
    """Base class of the faults the runtime can meet while running."""


class MotorFault(RobotError):
    """A motor reported fault bits (type-2 status or a type-21 fault report)."""

    def __init__(self, message: str, *, motor_id: int | None = None, bits: int = 0) -> None:
        super().__init__(message)
        self.motor_id = motor_id
        self.bits = bits


class MotorTimeout(RobotError):
    """A motor did not answer a request within the reply timeout."""

    def __init__(self, message: str, *, motor_id: int | None = None) -> None:
        super().__init__(message)
        self.motor_id = motor_id


class BusError(RobotError):
    """python-can raised while sending or receiving on a bus (bus off, closed bus, TX buffer full)."""


class ImuError(RobotError):
    """The orientation source failed, returned garbage or went stale."""


class PowerBoardError(RobotError):
    """The power distribution board answered with an error or not at all."""


class CommandLost(RobotError):
    """No valid velocity command arrived within the command timeout."""


class BundleError(ValueError):
    """A policy bundle is missing a file, is malformed, or does not match its manifest."""


class CommandError(ValueError):
    """A velocity command (TCP message or schedule entry) is malformed or out of bounds."""


class ChannelError(ValueError):
    """A CAN channel (or other device) named on the command line cannot be opened."""
