"""Ctrl-C and SIGTERM as data: a :class:`SignalTrap` records the first signal instead of
raising, so every phase (even the bundled simulator's start) ends through the safe stop.
The runtime turns ``signum`` into :class:`~companion.live.errors.AbortRequested`."""

from __future__ import annotations

import signal

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class SignalTrap:
    """``install()`` catches SIGINT/SIGTERM (main thread only; elsewhere a no-op),
    ``signum`` is the first one caught, ``restore()`` puts the previous handlers back."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def _handler(self, signum, frame) -> None:  # noqa: ARG002
        if self.signum is None:
            self.signum = signum

    def install(self) -> SignalTrap:
        for sig in SIGNALS:
            try:
                self._previous[sig] = signal.signal(sig, self._handler)
            except ValueError:  # not the main thread (tests)
                pass
        return self

    def restore(self) -> None:
        for sig, old in self._previous.items():
            signal.signal(sig, old)
        self._previous.clear()
