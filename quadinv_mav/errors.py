"""Exceptions that the CLI turns into one clear line and a non-zero exit code (no traceback)."""


class QuadinvError(Exception):
    """Base of every error meant for the user: the message says what is wrong and what to do."""


class LinkError(QuadinvError):
    """A MAVLink connection cannot be opened, or a peer does not answer."""


class FlightError(QuadinvError):
    """The flight sequence was refused or aborted (offboard rejected, arming denied, ...)."""


class LockstepDetected(FlightError):
    """The autopilot's clock ran far from wall time while we streamed: a lockstep emulator
    flown on the wall clock (raised before arming; ``fly`` then flies again on its clock)."""

    def __init__(self, message: str, ratio: float) -> None:
        super().__init__(message)
        self.ratio = ratio


class LogFormatError(QuadinvError):
    """A log file cannot be read at all (not a tlog/ulog, unreadable)."""


class ControlInputError(QuadinvError, ValueError):
    """The state or reference given to the controller is not finite (or singular)."""
