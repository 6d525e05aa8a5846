"""The base of mavlink_wire's own errors."""

from __future__ import annotations


class WireError(ValueError):
    """Base of the errors mavlink_wire raises (a bad key file, a bad frame layout: a value the
    caller gave); ``str(exc)`` is a one-line message."""
