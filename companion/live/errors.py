"""Errors of the live mode: one base class, each message a single line for the user."""

from __future__ import annotations

from companion.errors import CompanionError


class LiveError(CompanionError):
    """Base of every live-mode failure; ``str(exc)`` is a one-line message."""

    exit_code = 3


class ConnectionStringError(LiveError):
    """A connection string is malformed."""

    exit_code = 2


class SigningError(LiveError):
    """A signing key cannot be had (file, variable, options)."""

    exit_code = 2


class LinkError(LiveError):
    """A link could not be opened or failed."""


class HeartbeatTimeout(LiveError):
    """A vehicle sent no heartbeat within the connect time-out."""


class DuplicateSysidError(LiveError):
    """Two vehicles report the same system id."""


class CommandError(LiveError):
    """A command was refused or never acknowledged.

    vehicle: name; command: MAV_CMD name; result: MAV_RESULT name or "TIMEOUT";
    reason: the vehicle's latest STATUSTEXT, if any."""

    def __init__(self, vehicle: str, command: str, result: str, reason: str = "") -> None:
        self.vehicle, self.command, self.result, self.reason = vehicle, command, result, reason
        tail = f": {reason}" if reason else ""
        verb = "did not acknowledge" if result == "TIMEOUT" else f"refused ({result})"
        super().__init__(f"vehicle {vehicle} {verb} {command}{tail}")


class NotReadyError(LiveError):
    """A vehicle did not become ready (to arm, to reach altitude, ...) in time."""


class VehicleLostError(LiveError):
    """Telemetry of every vehicle stopped."""


class AbortRequested(LiveError):
    """Ctrl-C or SIGTERM; ``signum`` is the signal number."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(f"aborted by signal {signum}")
