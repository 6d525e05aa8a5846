"""events.log: one line per event (UTC wall time, mission time, phase, text), flushed per line.

Why a small class of its own and not a ``logging.Logger`` with a FileHandler: every line
carries the run's mission time and phase, which belong to one run (one EventLog, passed
to the parts of that run as its ``log`` callable), not to a process-wide logger name;
tests and the sweep hold many runs in one process, each with its own log and none
leaking handlers into the others; every line is on disk when ``log`` returns, so a
SIGKILLed companion leaves a complete log; the last lines stay in memory (``lines``)
for the tests. The standard ``logging`` module is still where the libraries speak
(pymavlink's dialect logs there, matplotlib too) and where Python warnings go: with
``capture_logging`` the log takes their records of WARNING and above as events
(``logger.name: message``) until it is closed, so nothing prints raw over the status
display and everything is in events.log.
"""

from __future__ import annotations

import datetime as _dt
import logging
import os
from collections.abc import Callable, Iterable
from typing import TextIO

LISTED = 12  # names a log line lists before it counts the rest
LIBRARY_LEVEL = logging.WARNING  # below it, pymavlink logs per packet (e.g. each badly signed one)


class EventLog:
    """Append-only event log; ``echo`` (e.g. the status display) also gets each line;
    ``capture_logging``: the standard logging module's records and Python warnings become
    events until :meth:`close` (the live run's log; a process has one at a time)."""

    def __init__(
        self,
        path: str | os.PathLike | None,
        mission_time: Callable[[], float] = lambda: 0.0,
        echo: Callable[[str], None] | None = None,
        capture_logging: bool = False,
    ) -> None:
        self._fh: TextIO | None = open(path, "w", encoding="utf-8") if path is not None else None
        self.mission_time = mission_time
        self.echo = echo
        self.phase = "start"
        self.lines: list[str] = []
        self._bridge: _LoggingBridge | None = None
        if capture_logging:
            self._bridge = _LoggingBridge(self)
            logging.getLogger().addHandler(self._bridge)
            logging.captureWarnings(True)

    def log(self, text: str) -> None:
        stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"
        line = f"{stamp} t={self.mission_time():9.3f}s [{self.phase}] {text}"
        self.lines.append(line)
        if len(self.lines) > 2000:
            del self.lines[:1000]
        if self._fh is not None:
            self._fh.write(line + "\n")
            self._fh.flush()
        if self.echo is not None:
            self.echo(f"[{self.phase}] {text}")

    def close(self) -> None:
        if self._bridge is not None:
            logging.captureWarnings(False)
            logging.getLogger().removeHandler(self._bridge)
            self._bridge = None
        if self._fh is not None:
            self._fh.close()
            self._fh = None


class _LoggingBridge(logging.Handler):
    """A handler on the root logger that writes each record as one event line."""

    def __init__(self, events: EventLog) -> None:
        super().__init__(LIBRARY_LEVEL)
        self.events = events

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = " ".join(record.getMessage().split())  # a warning's source line too, on one line
            if record.exc_info and record.exc_info[1] is not None:
                text += f" ({type(record.exc_info[1]).__name__}: {record.exc_info[1]})"
            self.events.log(f"{record.name}: {text}")
        except Exception:  # noqa: BLE001 - logging's rule: a failing handler never raises into the caller
            self.handleError(record)


def short_list(items: Iterable[str], limit: int = LISTED) -> str:
    """ "a, b, c" for a few items; the first ``limit`` and "and K more" for a fleet."""
    items = list(items)
    if len(items) <= limit:
        return ", ".join(items)
    return ", ".join(items[:limit]) + f" and {len(items) - limit} more"
