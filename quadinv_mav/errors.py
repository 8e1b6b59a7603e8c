"""Exceptions that the CLI turns into one clear line and a non-zero exit code (no traceback)."""


class QuadinvError(Exception):
    """Base of every error meant for the user: the message says what is wrong and what to do."""


class LinkError(QuadinvError):
    """A MAVLink connection cannot be opened, or a peer does not answer."""


class FlightError(QuadinvError):
    """The flight sequence was refused or aborted (offboard rejected, arming denied, ...)."""


class LogFormatError(QuadinvError):
    """A log file cannot be read at all (not a tlog/ulog, unreadable)."""


class ControlInputError(QuadinvError, ValueError):
    """The state or reference given to the controller is not finite (or singular)."""
