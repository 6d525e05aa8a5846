"""The base of companion's own errors.

Each error of the package derives from :class:`CompanionError` as well as from the built-in
class it always had (the live mode's LiveError family, SweepError a ValueError, OrcaUnavailable
a RuntimeError), so existing ``except`` clauses catch what they caught before.

The command line's usage error (exit code 2) is ``companion.cli.UsageError``, one of them.
Where an error's own ``exit_code`` counts (a LiveError: 3, or 128 + signal), do not catch
this base as a usage error.
"""

from __future__ import annotations


class CompanionError(Exception):
    """Base of the errors companion raises; ``str(exc)`` is a one-line message."""
