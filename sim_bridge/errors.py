"""The base of sim_bridge's own errors.

Each error of the package derives from :class:`SimBridgeError` as well as from the built-in
class it always had (FaultSpecError a ValueError, SimStartError a RuntimeError), so existing
``except`` clauses catch what they caught before.
"""

from __future__ import annotations


class SimBridgeError(Exception):
    """Base of the errors sim_bridge raises; ``str(exc)`` is a one-line message."""
