"""The base of formation's own errors.

Each error of the package is a :class:`FormationError`, and so a ValueError (a bad
mission, plan, family, ...: a value the caller gave): ``except ValueError`` keeps catching them.
"""

from __future__ import annotations


class FormationError(ValueError):
    """Base of the errors formation raises; ``str(exc)`` is a one-line message."""
